"""track/: P3P camera tracking from three bearings, above all near the danger cylinder.

- the geometry at the top: :mod:`track.conventions` (frames, pose convention, point order,
  stated once), :mod:`track.cylinder`, :mod:`track.cosines`, :mod:`track.theorem`, the
  results (:mod:`track.pose`, :mod:`track.estimate`) and :mod:`track.protocol`;
- :mod:`track.tracker`: the filter tracker (:class:`FilterTracker`, method ``rieck``: Rieck's
  geometry inside a multi-hypothesis iterated Kalman filter), Rieck's rule-based state machine
  (:class:`RieckTracker`) and their parts (basic-iteration, lock-onto-cylinder, exit-cylinder);
- :mod:`track.solvers`: algebraic P3P (Grunert, Gao & Chen) and peers behind
  :func:`solve_p3p`;
- :mod:`track.baselines`: trackers that run a solver every frame and keep one solution;
- :mod:`track.testing`: synthetic problems with known answers, for tests and benchmarks.

``track/`` knows nothing of images: it takes unit bearings and control points.
"""

from .cylinder import DangerCylinder
from .errors import TrackError
from .estimate import Estimate, Hypotheses
from .pose import Pose
from .solvers import BatchSolutions, solve_p3p
from .tracker.filter import FilterConfig, FilterTracker
from .tracker.rieck import RieckTracker, TrackerConfig

__all__ = ["BatchSolutions", "DangerCylinder", "Estimate", "FilterConfig", "FilterTracker",
           "Hypotheses", "Pose", "RieckTracker", "TrackError", "TrackerConfig", "solve_p3p"]
