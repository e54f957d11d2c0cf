"""Tracking methods by name: the built-in trackers, the solver-based ones, and plugins.

A method name is one of :func:`builtin_methods`, or ``module:Class`` for a class importable from
the user's environment that follows :class:`track.protocol.Tracker` (constructed with the
control points, then ``reset``/``step``).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
from typing import Callable

from track import RieckTracker, TrackerConfig
from track.tracker.filter import FilterConfig, FilterTracker, MeasurementModel

from .errors import EvalError

#: The default methods of ``p3p run`` / ``p3p track``.
DEFAULT_METHODS = ("rieck", "rieck-rules", "rieck-basic", "grunert", "grunert+cv", "grunert-lock",
                   "gao-chen+cv",
                   "gao-chen+cv+hold", "poselib")


def _rieck(config):
    return lambda points, camera=None, bearing_noise_rad=None: RieckTracker(points, config)


def _filter(points, camera=None, bearing_noise_rad=None):
    """The filter tracker; its bearing noise from the camera's focal length and the detector's
    pixel noise, or as given."""
    config = FilterConfig(measurement=MeasurementModel(bearing_noise_rad=bearing_noise_rad))
    return FilterTracker(points, config, camera=camera)


def _registry() -> dict[str, Callable]:
    reg = {
        "rieck": _filter,
        "rieck-rules": _rieck(TrackerConfig()),
        "rieck-basic": _rieck(TrackerConfig(lock=False)),
        "rieck-paper": _rieck(TrackerConfig.as_printed()),
        "rieck-oracle": _rieck(TrackerConfig(exit_selection="oracle")),
    }
    reg.update(_solver_methods())
    return reg


def _solver_methods() -> dict[str, Callable]:
    """Every algebraic solver in four flavours: ``<solver>`` keeps the solution nearest the
    previous estimate (the paper's rule: the nearest is always taken), ``<solver>+cv`` the one
    nearest a constant-velocity prediction; each also with ``+hold``, which keeps the previous
    position for a frame whose nearest solution is farther than
    :data:`track.baselines.MAX_JUMP` (0.25 R) from the reference instead of jumping to it (such a
    frame counts as lost). And ``grunert-lock``, Grunert with section 5.4's locking onto the
    cylinder."""
    from track.baselines import MAX_JUMP, SolverTracker
    from track.solvers import METHODS

    def factory(method, selection="nearest-previous", lock=False, max_jump=None):
        return lambda points, camera=None, bearing_noise_rad=None: SolverTracker(
            points, method, selection, lock=lock, max_jump=max_jump)

    out = {}
    for method in METHODS:
        if method == "poselib" and importlib.util.find_spec("poselib") is None:
            continue  # an optional peer
        for suffix, selection in (("", "nearest-previous"), ("+cv", "constant-velocity")):
            out[method + suffix] = factory(method, selection)
            out[method + suffix + "+hold"] = factory(method, selection, max_jump=MAX_JUMP)
    out["grunert-lock"] = factory("grunert", lock=True)
    return out


def builtin_methods() -> list[str]:
    return sorted(_registry())


def uses_truth(tracker) -> bool:
    """Whether a tracker wants ``C_true_world`` (oracle studies)."""
    cfg = getattr(tracker, "config", None)
    return bool(getattr(tracker, "uses_truth", False)
                or getattr(cfg, "exit_selection", None) == "oracle")


def make_tracker(name: str, points_world, camera=None, bearing_noise_rad=None):
    """A fresh tracker for method ``name`` over the (3, 3) control points.

    ``camera`` (a :class:`detect.Camera`: size, K, distortion) is passed to plugin classes whose
    constructor has a ``camera`` parameter, and gives the filter (``rieck``) its bearing noise
    through the focal length; ``bearing_noise_rad`` sets that noise directly (simulations). The
    other built-in trackers work on bearings alone.
    """
    reg = _registry()
    if name in reg:
        return reg[name](points_world, camera, bearing_noise_rad)
    if ":" in name:
        return _plugin(name, points_world, camera)
    raise EvalError(f"unknown method {name!r}: use one of {', '.join(sorted(reg))}, or "
                    "module:Class for your own tracker")


def check_methods(names) -> list[str]:
    """Validate method names (and plugins) before any frame is processed."""
    import numpy as np

    probe = np.array([[1.0, 0, 0], [-0.5, 0.8660254, 0], [-0.5, -0.8660254, 0]])
    out = []
    for name in names:
        make_tracker(name, probe)
        if name in out:
            raise EvalError(f"method {name!r} is named twice")
        out.append(name)
    if not out:
        raise EvalError("no methods given")
    return out


def _plugin(name: str, points_world, camera=None):
    module_name, _, cls_name = name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - any import failure is the user's to see
        raise EvalError(f"method {name!r}: cannot import module {module_name!r} "
                        f"({type(exc).__name__}: {exc})") from None
    cls = getattr(module, cls_name, None)
    if cls is None or not inspect.isclass(cls):
        raise EvalError(f"method {name!r}: {module_name} has no class {cls_name!r}")
    for meth in ("reset", "step"):
        if not callable(getattr(cls, meth, None)):
            raise EvalError(f"method {name!r}: {cls_name} has no {meth}() method; a tracker "
                            "needs reset(C_world) and step(bearings_cam, C_true_world=None)")
    try:
        inspect.signature(cls.step).bind(None, None)
        inspect.signature(cls.reset).bind(None, None)
    except TypeError:
        raise EvalError(f"method {name!r}: {cls_name}.step must take (bearings_cam) and reset "
                        "must take (C_world)") from None
    try:
        params = inspect.signature(cls).parameters
        if "camera" in params:
            return cls(points_world, camera=camera)
        return cls(points_world)
    except Exception as exc:  # noqa: BLE001
        raise EvalError(f"method {name!r}: {cls_name}(points_world) failed "
                        f"({type(exc).__name__}: {exc})") from None
