"""Section 5.3's set-up (Rieck): the trial region, the moves, the figures' bins, the paper's
reported numbers and the two tracker configurations. Distances in units of R, the control
points' circumradius; CLOSE, COSTOL and JCLIP come from :mod:`track.tracker.paper`."""

from __future__ import annotations

import numpy as np

from track import TrackerConfig
from track.cylinder import CanonicalPoints
from track.testing import PAPER_T
from track.tracker.paper import CLOSE, COSTOL, JCLIP

#: Section 5.3's set-up, in units of R.
BAND = 0.04              # previous estimates and new cameras lie within this of the cylinder
MOVE = 0.1               # the camera moves at most this far from the previous estimate
GRUNERT_MOVE = 0.5       # ... in the Grunert comparison of section 5.4
HEIGHTS = (1.0, 4.0)     # distance to the control points' plane
AWAY = (0.04, 0.1)       # Figure 9: the moved camera's distance to the cylinder (our choice)
COSTOL_LOOSE = 5e-4      # section 5.4's larger tolerance

#: Bin edges of the figures: the camera's distance (0.01 wide) and the previous estimate's.
CAMERA_EDGES = np.linspace(0.0, BAND, 5)
PREVIOUS_EDGES = np.linspace(0.0, BAND, 9)
AWAY_EDGES = np.linspace(AWAY[0], AWAY[1], 4)

#: What the paper reports (section 5.4).
PAPER_LOOSE_LOCK_NEAR_PCT = 88.0     # COSTOL = 5e-4, camera within 0.01
PAPER_LOOSE_ERROR_NEAR = 0.014
PAPER_LOOSE_LOCK_FAR_PCT = 57.0      # COSTOL = 5e-4, camera 0.03-0.04
PAPER_LOOSE_ERROR_FAR = 0.075
PAPER_GRUNERT_ERROR = 0.04           # previous within 0.01, camera within 0.02, moves <= 0.5
PAPER_GRUNERT_LOCK_ERROR = 0.01

#: COSTOL values of Figure 5's curves (Appendix A's lock decision, for the paper's algorithm).
COSTOL_SWEEP = (COSTOL, 1e-5, 1e-4, COSTOL_LOOSE)


def paper_config(**changes) -> TrackerConfig:
    """The tracker as printed in the paper (Appendix A, section 5.3's parameters)."""
    cfg = dict(close=CLOSE, costol=COSTOL, jclip=JCLIP, exit_selection="oracle")
    cfg.update(changes)
    return TrackerConfig.as_printed(**cfg)


def default_config() -> TrackerConfig:
    """This project's default tracker, with the paper's oracle exit choice for Figure 9, and
    ``exit_frames=1``: the study moves the camera away once, so a track has one frame to leave
    the cylinder in (the default waits for a second frame)."""
    return TrackerConfig(exit_selection="oracle", exit_frames=1)


def paper_frame_constants(t=PAPER_T) -> CanonicalPoints:
    """The canonical constants in the paper's own frame: control points at t_j = tan(phi_j / 2)
    with t = (4.3, -4.0, -0.3), the world frame of :func:`track.testing.points_on_circle`.

    :class:`track.cylinder.DangerCylinder` picks another rotation with t1 + t2 + t3 = 0 (the best
    conditioned, here t = (-0.83, -0.22, 1.06)). Appendix C's point is exact on the cylinder in
    either frame, but off it the closed form depends on the frame, and so do the lock decisions.
    """
    t = np.asarray(t, dtype=float)
    phi = 2.0 * np.arctan(t)
    x, y = np.cos(phi), np.sin(phi)
    D = [(x[a] - x[b]) ** 2 + (y[a] - y[b]) ** 2 for a, b in ((1, 2), (2, 0), (0, 1))]
    iota = (x[0] - x[2]) * (y[1] - y[2]) - (x[1] - x[2]) * (y[0] - y[2])
    return CanonicalPoints(*map(float, (*x, *y, *t, *D)), t_pi=float(np.prod(t)),
                           t_sigma=float(t @ t), iota=float(iota))
