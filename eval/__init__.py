"""eval/: metrics, reports, plots, rerun recordings and the ``p3p`` command line.

``eval.Dataset(DIR)`` reads a dataset folder for your own code (see :mod:`eval.dataset`).
"""


def __getattr__(name):
    if name in ("Dataset", "Frame", "Trajectory"):
        from . import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'eval' has no attribute {name!r}")
