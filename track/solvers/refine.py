"""Newton steps on system (1) for Grunert's candidates (:func:`refine_distances`); distances
(..., 3) in the normalised units of :class:`track.solvers.problem.Problem`.
"""

from __future__ import annotations

import numpy as np

from .precise import half_jacobian, newton_correction
from .problem import Problem, law_of_cosines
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
        return law_of_cosines(x, y, z, *(P[k][i] for k in ("p", "q", "r", "a2", "b2", "c2")))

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
            dx, dy, dz = newton_correction(*half_jacobian(xi, yi, zi, p, q, r), *F)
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
