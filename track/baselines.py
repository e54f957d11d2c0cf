"""Trackers built on the algebraic solvers: choose one of a frame's solutions.

Rieck's section 5.4 runs Grunert's method as a tracker that keeps "the one closest to the
previously estimated position", and an altered version with "locking onto the danger cylinder
under the same nearness conditions" as the iterative tracker. :class:`SolverTracker` does both,
for any method of :func:`track.solvers.solve_p3p`:

* ``selection="nearest-previous"`` (the paper's) or ``"constant-velocity"`` (nearest
  C_prev + (C_prev - C_prev2));
* ``max_jump`` (off, as in the paper): a frame whose nearest solution lies farther than this
  from the reference keeps the previous position (event ``"coast"``, a lost frame);
* ``lock=True`` (section 5.4's altered version): within CLOSE of the cylinder, run
  lock-onto-cylinder (Appendix C) and take its point (state "locked") if its cosines match to
  COSTOL, else the solver's selection (event "lock-rejected"); ``exit_distance`` (as
  :class:`track.TrackerConfig`; None: COSTOL alone) also refuses the lock when the selected
  solution lies farther than that from the cylinder, or the point farther than twice that
  from the solution.

Events: ``"solve"``, ``"lock"``, ``"lock-rejected"``, ``"coast"``. The step API is
:class:`track.RieckTracker`'s (:mod:`track.protocol`); the scalar step is the batch of one.
"""

from __future__ import annotations

import numpy as np

from .conventions import check_control_points, cosines_from_bearings, screen_bearings
from .cylinder import DangerCylinder
from .errors import TrackError
from .estimate import BAD_BEARINGS, LOCKED, UNLOCKED, Estimate
from .solvers import METHODS, solve_p3p
from .tracker.lock import lock_onto_cylinder
from .tracker.orientation import rotation_from_bearings
from .tracker.paper import CLOSE, COSTOL

SELECTIONS = ("nearest-previous", "constant-velocity")
# CLOSE and COSTOL, section 5.3's values, come from track.tracker.paper.
#: A lock is refused when the selected solution is farther than this (in R) from the cylinder.
EXIT_DISTANCE = 0.045
#: The guard of the ``+hold`` methods: a solution farther than this (in R) from the reference
#: is not taken (see max_jump).
MAX_JUMP = 0.25


def select_nearest(C_solutions, valid, C_ref):
    """Index (N,) of the valid solution (N, 4, 3) nearest C_ref (N, 3); -1 where none is valid."""
    d = np.linalg.norm(C_solutions - C_ref[:, None], axis=-1)
    d = np.where(valid, d, np.inf)
    k = np.argmin(d, axis=1)
    return np.where(valid.any(axis=1), k, -1)


class SolverTracker:
    """A tracker that solves P3P algebraically every frame and keeps one solution.

    Parameters
    ----------
    points_world : (3, 3) control points P1, P2, P3 (rows), world frame.
    method : a :func:`track.solvers.solve_p3p` method (default ``"grunert"``, the paper's).
    selection : ``"nearest-previous"`` or ``"constant-velocity"``.
    lock : lock onto the danger cylinder near it (section 5.4's altered Grunert).
    close, costol : CLOSE (in circumradii) and COSTOL for the lock.
    exit_distance : in circumradii, or None (see the module docstring).
    max_jump : None (the default) for the paper's rule (the nearest solution is "always
        selected"), or a distance in circumradii (:data:`MAX_JUMP` for the ``+hold`` methods).
        When the solution nearest the reference is farther than this, the frame has no
        acceptable solution and the tracker coasts (keeps its position, event "coast"). This
        is what happens near the danger cylinder with noisy bearings: the true double root
        turns complex and the solver returns only far solutions; jumping to one of them makes
        the paper's tracker follow that branch, often for many frames.
    """

    uses_truth = False

    def __init__(self, points_world, method: str = "grunert",
                 selection: str = "nearest-previous", lock: bool = False,
                 close: float = CLOSE, costol: float = COSTOL,
                 exit_distance: float | None = EXIT_DISTANCE,
                 max_jump: float | None = None):
        if method not in METHODS:
            raise TrackError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
        if selection not in SELECTIONS:
            raise TrackError(f"selection must be one of {', '.join(SELECTIONS)}; "
                             f"got {selection!r}")
        if not (close >= 0 and costol >= 0):
            raise TrackError(f"close and costol must be >= 0, got {close}, {costol}")
        self.points_world = check_control_points(points_world)
        self.method, self.selection, self.lock = method, selection, lock
        self.close, self.costol = float(close), float(costol)
        self.exit_distance = None if exit_distance is None else float(exit_distance)
        if max_jump is not None and not max_jump > 0:
            raise TrackError(f"max_jump must be a positive number of circumradii or None, "
                             f"got {max_jump}")
        self.max_jump = None if max_jump is None else float(max_jump)
        self.cylinder = DangerCylinder(self.points_world)
        self._C = None  # (N, 3) previous estimates
        self._C_prev = None  # (N, 3) the ones before (constant velocity)
        self._locked = None
        self._batch = False

    def reset(self, C_world) -> None:
        """Start from optical centre(s) C_world, (3,) for one track or (N, 3) for N tracks."""
        C = np.asarray(C_world, dtype=float)
        if C.shape == (3,):
            self._batch = False
            C = C[None]
        elif C.ndim == 2 and C.shape[1] == 3 and len(C):
            self._batch = True
        else:
            raise TrackError(f"C_world must have shape (3,) or (N, 3), got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise TrackError("C_world contains NaN or infinite values")
        self._C = C.copy()
        self._C_prev = None
        self._locked = np.zeros(len(C), bool)

    def step(self, bearings_cam, C_true_world=None) -> Estimate:
        """One frame: (3, 3) bearings after a (3,) reset, (N, 3, 3) after an (N, 3) reset."""
        if self._C is None:
            raise TrackError("call reset(C_world) before step()")
        B, bad = screen_bearings(bearings_cam, batch=self._batch)
        n = len(self._C)
        if len(B) != n:
            raise TrackError(f"bearings_cam has {len(B)} frames but the tracker was reset with "
                             f"{n} tracks")
        sol = solve_p3p(B, self.points_world, method=self.method)
        if self.selection == "constant-velocity" and self._C_prev is not None:
            ref = 2 * self._C - self._C_prev
        else:
            ref = self._C
        k = select_nearest(sol.C_world, sol.valid & ~bad[:, None], ref)  # bad frames: no solution
        rows = np.arange(n)
        if self.max_jump is not None:
            far = np.linalg.norm(sol.C_world[rows, np.maximum(k, 0)] - ref, axis=1) \
                > self.max_jump * self.cylinder.radius
            k = np.where(far, -1, k)
        have = k >= 0
        C_new = np.where(have[:, None], sol.C_world[rows, np.maximum(k, 0)], self._C)
        R_new = sol.R_world_cam[rows, np.maximum(k, 0)]
        event = np.where(have, "solve", "coast").astype(object)
        locked = np.zeros(n, bool)
        if self.lock:
            C_new, R_new, event, locked = self._try_lock(B, C_new, R_new, event, bad)
        if not np.all(have):  # keep the previous pose's position; orientation from the bearings
            R_keep = self._rotation(B, self._C)
            R_new = np.where(have[:, None, None] | locked[:, None, None], R_new, R_keep)
        self._C_prev, self._C, self._locked = self._C, C_new, locked
        state = np.where(locked, LOCKED, UNLOCKED)
        event = event.astype(str)
        R_new = np.where(bad[:, None, None], np.nan, R_new)
        flags = np.where(bad, BAD_BEARINGS, 0).astype(np.int64)
        if self._batch:
            return Estimate(C_new.copy(), R_new.copy(), state, None, event, flags)
        return Estimate(C_new[0].copy(), R_new[0].copy(), str(state[0]), None, str(event[0]),
                        int(flags[0]))

    # -- section 5.4's locking -----------------------------------------------------------------
    def _try_lock(self, B, C_new, R_new, event, bad):
        can = self.cylinder.to_canonical(self._C)
        near = (np.abs(1.0 - np.hypot(can[:, 0], can[:, 1])) <= self.close) & ~bad
        locked = np.zeros(len(B), bool)
        if not np.any(near):
            return C_new, R_new, event, locked
        i = np.nonzero(near)[0]
        c = cosines_from_bearings(B[i])
        c1h, c2h, c3h = c[:, 0], c[:, 1], c[:, 2]
        side = np.where(can[i, 2] >= 0, 1.0, -1.0)
        (x, y, z), _, (l1, l2, l3), _ = lock_onto_cylinder(c1h, c2h, c3h,
                                                           self.cylinder.canonical, side)
        match = (l1 - c1h) ** 2 + (l2 - c2h) ** 2 + (l3 - c3h) ** 2 <= self.costol
        match &= np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        if self.exit_distance is not None:
            off = np.abs(self.cylinder.signed_distance(C_new[i])) / self.cylinder.radius
            match &= ~(off > self.exit_distance)  # a frame without solution (NaN) may lock
            # ... and when the point on the cylinder is not the selected solution's: the
            # cosines can match at another place on the cylinder (another repeated root)
            C_cyl = self.cylinder.to_world(np.stack([x, y, z], axis=-1))
            jump = np.linalg.norm(C_cyl - C_new[i], axis=-1) / self.cylinder.radius
            match &= ~(jump > 2 * self.exit_distance)
        j = i[match]
        C_lock = self.cylinder.to_world(np.stack([x, y, z], axis=-1)[match])
        C_new, R_new, event = C_new.copy(), R_new.copy(), event.copy()
        C_new[j] = C_lock
        if len(j):
            R_new[j] = self._rotation(B[j], C_lock)
        event[j] = "lock"
        event[i[~match]] = "lock-rejected"
        locked[j] = True
        return C_new, R_new, event, locked

    def _rotation(self, B, C):
        return rotation_from_bearings(B, C, self.points_world)
