"""Newton steps on system (1): the refinement of every candidate and, next to a repeated root,
the polish against the inputs as given in double-double (:mod:`track.solvers.precise`).

Distances (..., 3) are in the normalised units of :class:`track.solvers.problem.Problem`.
"""

from __future__ import annotations

import numpy as np

from .precise import (dd_cosine, dd_residual, dd_squared_distance, half_jacobian,
                      newton_correction, singularity)
from .problem import Problem
from .tolerances import TOLERANCES as TOL


def _absmax3(u, v, w):
    return np.maximum(np.maximum(np.abs(u), np.abs(v)), np.abs(w))


def refine_distances(dist, prob: Problem, iterations: int = TOL.refine_steps):
    """Newton steps on system (1) for candidate distances (N, k, 3).

    The Jacobian has a zero diagonal (each law of cosines misses one distance), so the step is
    Cramer's rule written out. Near a repeated root (the danger cylinder) the Jacobian is
    singular; a step is kept only where it lowers the residual (halving it up to twice), so
    refinement never makes a candidate worse. Candidates already at round-off level are left
    alone, so each step works only on those that still move.
    """
    shape = dist.shape[:-1]
    P = {k: np.broadcast_to(getattr(prob, k)[:, None], shape).ravel()
         for k in ("p", "q", "r", "a2", "b2", "c2")}
    x, y, z = (dist[..., i].ravel().copy() for i in range(3))

    def residual(i, x, y, z):
        p, q, r = P["p"][i], P["q"][i], P["r"][i]
        return (y * y + z * z - 2 * y * z * p - P["a2"][i],
                z * z + x * x - 2 * z * x * q - P["b2"][i],
                x * x + y * y - 2 * x * y * r - P["c2"][i])

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        idx = np.arange(x.size)
        F = residual(idx, x, y, z)
        for _ in range(iterations):
            F0 = _absmax3(*F)
            act = np.nonzero(F0 > TOL.roundoff * (x[idx] ** 2 + y[idx] ** 2 + z[idx] ** 2))[0]
            if not len(act):
                break
            idx, F = idx[act], tuple(f[act] for f in F)
            F0 = F0[act]
            xi, yi, zi = x[idx], y[idx], z[idx]
            p, q, r = P["p"][idx], P["q"][idx], P["r"][idx]
            # J / 2 = [[0, j01, j02], [j10, 0, j12], [j20, j21, 0]]
            j01, j02 = yi - zi * p, zi - yi * p
            j10, j12 = xi - zi * q, zi - xi * q
            j20, j21 = xi - yi * r, yi - xi * r
            det = j01 * j12 * j20 + j02 * j10 * j21
            f0, f1, f2 = (0.5 * f for f in F)
            dx = (-f0 * j12 * j21 + j01 * j12 * f2 + j02 * f1 * j21) / det
            dy = (f0 * j12 * j20 + j02 * (j10 * f2 - f1 * j20)) / det
            dz = (-j01 * (j10 * f2 - f1 * j20) + f0 * j10 * j21) / det
            for alpha in TOL.backtrack:  # backtracking: a full step can overshoot there
                nx, ny, nz = xi - alpha * dx, yi - alpha * dy, zi - alpha * dz
                Fn = residual(idx, nx, ny, nz)
                better = _absmax3(*Fn) < F0
                xi, yi, zi = (np.where(better, u, v) for u, v in ((nx, xi), (ny, yi), (nz, zi)))
                F = tuple(np.where(better, u, v) for u, v in zip(Fn, F))
                F0 = np.where(better, -1.0, F0)  # taken: no smaller step for this one
                if not np.any(F0 >= 0):
                    break
            x[idx], y[idx], z[idx] = xi, yi, zi
    return np.stack([x.reshape(shape), y.reshape(shape), z.reshape(shape)], axis=-1)


def precise_parameters(bearings, points, scale):
    """p, q, r, a^2, b^2, c^2 of M problems as pairs hi + lo to about 32 digits
    (:mod:`track.solvers.precise`): the cosines of the angles between the given bearings (M, 3, 3)
    and the squared distances between the given points (M, 3, 3) over scale^2 (M,), the scale of
    :class:`Problem`. Returns 12 arrays (M,): ph, pl, qh, ql, rh, rl, a2h, a2l, b2h, b2l, c2h,
    c2l."""
    b, P = bearings, points
    out = []
    for i, j in ((1, 2), (2, 0), (0, 1)):
        out += dd_cosine(b[:, i, 0], b[:, i, 1], b[:, i, 2], b[:, j, 0], b[:, j, 1], b[:, j, 2])
    for i, j in ((1, 2), (2, 0), (0, 1)):
        out += dd_squared_distance(P[:, i, 0], P[:, i, 1], P[:, i, 2], P[:, j, 0], P[:, j, 1],
                                   P[:, j, 2], scale)
    return tuple(out)


def near_singular(dist, prob: Problem):
    """(N, k) bool: candidates (N, k, 3) where system (1)'s Jacobian is nearly singular (next
    to a repeated root): sigma_min(J) / |(x, y, z)| <= TOL.near_singular, with sigma_min(J)
    estimated as |det J| / ||adj J||_F (within a factor sqrt(3))."""
    p, q, r = (v[:, None] for v in (prob.p, prob.q, prob.r))
    return singularity(dist[..., 0], dist[..., 1], dist[..., 2], p, q, r) <= TOL.near_singular


def polish_distances(dist, prm, steps: int = TOL.polish_steps):
    """Newton steps on system (1) for candidates (M, 3) next to a repeated root, against the
    precise parameters ``prm`` of :func:`precise_parameters` (one problem per candidate).

    Two things differ from :func:`refine_distances`, both because the Jacobian is nearly
    singular there. The residuals are computed in double-double (:mod:`track.solvers.precise`), so
    the steps converge to the solution of the inputs as given, not of their rounded parameters.
    A step is kept by Deuflhard's natural monotonicity test, ||J^-1 F(x - a s)|| <=
    (1 - a / 4) ||s|| for the Newton correction s = J^-1 F(x) with the Jacobian J at x, not
    where it lowers the residual: next to a near-double root the Newton step is long along the
    weak direction and lands with a residual (quadratic in the step) that can be far larger
    than the one it started from, though the point is much closer to the root; the residual
    test then rejects every step length and Newton stops 1e-4 away. Steps stop when the
    correction is below TOL.polish_tol of the distances, when no step length passes, or after
    ``steps``. Returns the distances (M, 3) and (M,) bool, which candidates stopped on the
    correction (a root to about TOL.polish_tol; the others stalled, e.g. on a complex pair that
    round-off made of a repeated root, or ran out of steps).
    """
    x, y, z = (dist[:, i].copy() for i in range(3))
    idx = np.arange(len(x))
    converged = np.zeros(len(x), bool)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        F = dd_residual(x, y, z, *prm)
        for _ in range(steps):
            xi, yi, zi = x[idx], y[idx], z[idx]
            J = half_jacobian(xi, yi, zi, prm[0][idx], prm[2][idx], prm[4][idx])
            s = newton_correction(*J, *F)
            ns = _absmax3(*s)
            small = ns <= TOL.polish_tol * _absmax3(xi, yi, zi)
            converged[idx[small]] = True
            act = np.nonzero(~small)[0]
            if not len(act):
                break
            idx, ns = idx[act], ns[act]
            xi, yi, zi = xi[act], yi[act], zi[act]
            J = tuple(j[act] for j in J)
            s = tuple(v[act] for v in s)
            sub = tuple(v[idx] for v in prm)
            moved = np.zeros(len(idx), bool)
            Fk = tuple(f[act] for f in F)
            for alpha in TOL.backtrack:
                nx, ny, nz = xi - alpha * s[0], yi - alpha * s[1], zi - alpha * s[2]
                Fn = dd_residual(nx, ny, nz, *sub)
                ok = ~moved & (_absmax3(*newton_correction(*J, *Fn)) <= (1 - alpha / 4) * ns)
                xi, yi, zi = (np.where(ok, u, v) for u, v in ((nx, xi), (ny, yi), (nz, zi)))
                Fk = tuple(np.where(ok, u, v) for u, v in zip(Fn, Fk))
                moved |= ok
                if moved.all():
                    break
            x[idx], y[idx], z[idx] = xi, yi, zi
            idx, F = idx[moved], tuple(f[moved] for f in Fk)
            if not len(idx):
                break
    return np.stack([x, y, z], axis=-1), converged
