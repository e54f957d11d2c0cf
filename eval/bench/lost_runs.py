"""The lost runs of :mod:`eval.bench.motions` (``--lost``): where each run first went off,
and whether that frame's cosines separate the camera's P3P solution from its mirror's."""

from __future__ import annotations

import numpy as np

from track import DangerCylinder
from track.testing import bearings

from .motion_metrics import FRAME_OFF_R


def mirror_barrier(points_world, C_world, R_world_cam, sigma_rad: float,
                   points: int = 41) -> tuple[float, float]:
    """Whether one frame's cosines separate the camera's solution from its mirror's:
    (barrier, distance R).

    The frame's P3P solutions from its exact bearings (:func:`track.solvers.solve_p3p`); the
    true one is the nearest the camera, the mirror the next. Each of ``points`` points of the
    segment between them is moved to the cosine cost's minimum in the plane across the
    segment (Gauss-Newton), which follows the valley that joins the two; the barrier is the
    highest cost |c^ - c(p)|^2_W along it, W the inverse of the cosines' covariance under
    bearing noise ``sigma_rad`` (chi-square units). Both solutions explain the frame exactly;
    below a barrier of about 1 so does every point between them, within the noise, and an
    estimate can slide from one to the other without a frame objecting: only the motion holds
    it. Well above 1 they are two distinct solutions, which a tracker keeps apart by its
    continuity. (nan, nan) where the frame has a single solution.
    """
    from track.conventions import cosines_from_bearings
    from track.solvers import solve_p3p
    from track.tracker.update import cosine_covariance, cosines_and_jacobian, cosines_at

    cyl = DangerCylinder(points_world)
    B = bearings(points_world, np.asarray(C_world, float), np.asarray(R_world_cam, float))
    C_sol = np.array([s.C_world for s in solve_p3p(B, points_world)]).reshape(-1, 3)
    if len(C_sol) < 2:
        return float("nan"), float("nan")
    order = np.argsort(np.linalg.norm(C_sol - C_world, axis=1))
    true, mirror = cyl.to_canonical(C_sol[order[:2]])
    c = cosines_from_bearings(B[None])[0]
    W = np.linalg.inv(cosine_covariance(c, sigma_rad))
    k = cyl.canonical
    u = (mirror - true) / np.linalg.norm(mirror - true)
    E = np.linalg.svd(np.eye(3) - np.outer(u, u))[0][:, :2].T     # the plane across u
    p = true + np.linspace(0.0, 1.0, points)[:, None] * (mirror - true)
    for _ in range(20):
        cp, H = cosines_and_jacobian(p, k)
        J = H @ E.T                                                # (points, 3, 2)
        r = c - cp
        JtW = np.swapaxes(J, 1, 2) @ W
        step = np.linalg.solve(JtW @ J, (JtW @ r[..., None]))[..., 0]
        p = p + step @ E
    r = c - cosines_at(p, k)
    cost = np.einsum("pi,ij,pj->p", r, W, r)
    return float(cost.max()), float(np.linalg.norm(mirror - true))


def lost_run(points_world, C_true_world, R_world_cam, errors_R, sigma_rad: float) -> dict:
    """One lost run (frames, ...): the first frame more than FRAME_OFF_R off (``first_off``),
    the largest error (``max_R``), and at that first frame :func:`mirror_barrier`
    (``barrier``, ``mirror_R``)."""
    f0 = int(np.argmax(errors_R > FRAME_OFF_R))
    barrier, mirror_R = mirror_barrier(points_world, C_true_world[f0], R_world_cam[f0], sigma_rad)
    return dict(first_off=f0, max_R=float(np.max(errors_R)), barrier=barrier, mirror_R=mirror_R)


def format_lost(lost) -> str:
    """The lost runs of :func:`eval.bench.motions.benchmark_rows` as a fixed-width text table."""
    head = (f"{'noise':>7}  {'motion':<13} {'method':<18} {'layout':>6} {'run':>4} "
            f"{'first >0.1R':>11} {'max R':>7} {'mirror R':>8} {'barrier':>8}")
    lines = [head, "-" * len(head)]
    for r in lost:
        lines.append(f"{r['noise_rad']:7.0e}  {r['motion']:<13} {r['method']:<18} "
                     f"{r['layout']:>6} {r['run']:>4} {r['first_off']:>11} {r['max_R']:>7.3f} "
                     f"{r['mirror_R']:>8.3f} {r['barrier']:>8.2f}")
    return "\n".join(lines)
