"""The trackers of the study on a batch of trials: Rieck's tracker (track's own
:class:`track.RieckTracker`), Appendix C's lock kernel, and section 5.4's Grunert with and
without locking. Positions (N, 3) canonical (radius 1) or world, as each function says;
errors in R."""

from __future__ import annotations

import numpy as np

from track import DangerCylinder, Estimate, RieckTracker, TrackerConfig
from track.baselines import SolverTracker, select_nearest
from track.cosines import position_from_distances
from track.estimate import LOCKED
from track.solvers.grunert import grunert_distances
from track.solvers.problem import Problem
from track.tracker.lock import lock_onto_cylinder
from track.tracker.paper import CLOSE, COSTOL

from .sampling import cylinder_distance


def two_iterations(points_world, config: TrackerConfig, P0_w, C1_w, C2_w, B1, B2) -> dict:
    """Two tracker iterations from P0 (world (N, 3)), unlocked: first on C1's bearings B1, then
    on B1 again (camera stopped) where the first did not lock and on C2's B2 where it did.

    Returns per-trial arrays (N,): err1, locked1, event1, err2, locked2, event2 (errors in R,
    against C1 after the first iteration and the second's camera after the second).
    """
    cyl = DangerCylinder(points_world)
    trk = RieckTracker(points_world, config)
    trk.reset(P0_w)
    e1 = trk.step(B1, C_true_world=C1_w)
    locked1 = e1.state == LOCKED
    B = np.where(locked1[:, None, None], B2, B1)
    truth2 = np.where(locked1[:, None], C2_w, C1_w)
    e2 = trk.step(B, C_true_world=truth2)
    return dict(err1=np.linalg.norm(e1.C_world - C1_w, axis=1) / cyl.radius, locked1=locked1,
                event1=e1.event,
                err2=np.linalg.norm(e2.C_world - truth2, axis=1) / cyl.radius,
                locked2=e2.state == LOCKED, event2=e2.event)


def lock_points(cosines, side, k, refine_steps=0):
    """Appendix C's point on the cylinder for each trial and its cosine mismatch
    sum_j (c'_j - c^_j)^2, the quantity Appendix A compares with COSTOL.

    This is the kernel the tracker calls on an unlocked track within CLOSE of the cylinder
    (:func:`track.tracker.lock.lock_onto_cylinder`), so ``mismatch <= costol`` is its decision to
    lock; one call gives the decision for every COSTOL (the tracker makes it for one). Returns
    (points (N, 3) canonical, mismatch (N,)).
    """
    cos = np.asarray(cosines, dtype=float)
    c1, c2, c3 = cos[:, 0], cos[:, 1], cos[:, 2]
    (x, y, z), _, (l1, l2, l3), _ = lock_onto_cylinder(c1, c2, c3, k, side, refine_steps)
    return np.stack([x, y, z], axis=1), (l1 - c1) ** 2 + (l2 - c2) ** 2 + (l3 - c3) ** 2


def grunert_positions(cosines, k):
    """Grunert's solutions as canonical positions: (N, 4, 3) and a validity mask (N, 4).

    The quartic of :func:`track.solvers.grunert.grunert_distances` gives the distances r_j;
    system (2) (:func:`track.cosines.position_from_distances`) gives the point, above the
    control points' plane. No Newton refinement, as in the paper's Grunert (so not
    :func:`track.solve_p3p`, which polishes); a candidate whose distances admit no real point
    (Z < 0) is dropped.
    """
    cos = np.asarray(cosines, dtype=float)
    sides = np.sqrt([k.D1, k.D2, k.D3])
    prob = Problem.from_cosines_and_sides(cos, np.broadcast_to(sides, cos.shape))
    dist, ok, _ = grunert_distances(prob)
    r = dist * prob.scale[:, None, None]
    with np.errstate(invalid="ignore"):
        x, y, Z = position_from_distances(r[..., 0] ** 2, r[..., 1] ** 2, r[..., 2] ** 2, k)
        pos = np.stack([x, y, np.sqrt(np.maximum(Z, 0.0))], axis=-1)
        ok = ok & (Z >= 0.0) & np.all(np.isfinite(pos), axis=-1)
    return pos, ok


def grunert_nearest(cosines, prev_can, k):
    """Section 5.4's Grunert: the solution nearest the previous estimate, (N, 3) canonical.

    Returns (estimates, found) where ``found`` is False for trials with no solution (those keep
    the previous estimate).
    """
    pos, ok = grunert_positions(cosines, k)
    best = select_nearest(pos, ok, prev_can)  # track.baselines' rule, on unpolished solutions
    found = best >= 0
    est = np.where(found[:, None], pos[np.arange(len(pos)), np.maximum(best, 0)], prev_can)
    return est, found


# Not track.baselines.SolverTracker(lock=True): the paper's Grunert is unpolished and its lock
# point unrefined (Appendix C alone); SolverTracker polishes both (see grunert_tracker).
def grunert_with_lock(cosines, prev_can, k, close=CLOSE, costol=COSTOL, grunert=None,
                      lock=None):
    """Section 5.4's Grunert with locking: where the previous estimate is within ``close`` of
    the cylinder and the lock point's cosines match within ``costol``, the point on the cylinder
    (Appendix C); otherwise Grunert's solution nearest the previous estimate.

    ``grunert``: the result of :func:`grunert_nearest`, if already computed; ``lock``: (indices,
    points, mismatch) of :func:`lock_points` for the trials within ``close``, if already
    computed.
    Returns (estimates (N, 3) canonical, locked (N,) bool).
    """
    cos = np.asarray(cosines, dtype=float)
    est = (grunert if grunert is not None else grunert_nearest(cos, prev_can, k))[0].copy()
    if lock is None:
        j = np.nonzero(np.abs(cylinder_distance(prev_can)) <= close)[0]
        side = np.where(prev_can[j, 2] >= 0.0, 1.0, -1.0)
        pts, mismatch = lock_points(cos[j], side, k) if j.size else (np.zeros((0, 3)),
                                                                     np.zeros(0))
    else:
        j, pts, mismatch = lock
    ok = mismatch <= costol
    est[j[ok]] = pts[ok]
    locked = np.zeros(len(cos), bool)
    locked[j[ok]] = True
    return est, locked


def grunert_tracker(points_world, P0_w, B) -> Estimate:
    """One step of section 5.4's Grunert with locking as track runs it,
    :class:`track.baselines.SolverTracker` with ``lock=True`` and ``exit_distance=None`` (the
    paper's COSTOL test alone): Grunert's solutions Newton-polished, the lock point refined one
    step. From previous estimates P0_w (N, 3) world on bearings B (N, 3, 3); a batch Estimate."""
    trk = SolverTracker(points_world, "grunert", lock=True, exit_distance=None)
    trk.reset(P0_w)
    return trk.step(B)
