"""eval/: metrics, reports, plots, rerun recordings and the ``p3p`` command line."""
