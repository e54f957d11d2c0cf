"""track/: P3P camera tracking from three bearings, above all near the danger cylinder.

The filter tracker (:class:`FilterTracker`, method ``rieck``: Rieck's geometry inside a
multi-hypothesis iterated Kalman filter) and Rieck's rule-based state machine
(:class:`RieckTracker`: basic-iteration, lock-onto-cylinder, exit-cylinder and Appendix A) live
here beside algebraic solvers and peers for comparison.
``track/`` knows nothing of images: it takes unit bearings and control points. The frames, pose
convention and point order are stated once in :mod:`track.conventions`.
"""

from .cylinder import DangerCylinder
from .errors import TrackError
from .estimate import Estimate, Hypotheses
from .filter import FilterConfig, FilterTracker
from .pose import Pose
from .rieck import RieckTracker, TrackerConfig

__all__ = ["DangerCylinder", "Estimate", "FilterConfig", "FilterTracker", "Hypotheses", "Pose",
           "RieckTracker", "TrackError", "TrackerConfig"]

# Algebraic P3P solvers (Grunert, Gao & Chen) and peers behind one entry point.
from .solvers import BatchSolutions, solve_p3p  # noqa: E402

__all__ += ["BatchSolutions", "solve_p3p"]
