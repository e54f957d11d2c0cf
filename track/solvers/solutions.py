"""What a solver returns: the bearing errors of poses (the peers' check) and
:class:`BatchSolutions`, padded to ``MAX_SOLUTIONS = 4`` per problem.

Batched results have a leading (N, 4) and a boolean ``valid`` mask; the scalar call of
:func:`track.solve_p3p` is the batch of one, unpadded into a list of :class:`track.Pose`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..pose import Pose

MAX_SOLUTIONS = 4


def _cross(u, v):
    return np.stack([u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
                     u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
                     u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]], axis=-1)


def _unit(u):
    return u / np.sqrt(np.einsum("...i,...i->...", u, u))[..., None]


def bearing_errors(R, C, bearings, points):
    """Largest angle (radians) between measured bearings and those of poses (N, k, ...)."""
    v = np.einsum("nkji,nkmj->nkmi", R, points[:, None] - C[..., None, :])
    v = _unit(v)
    b = np.broadcast_to(bearings[:, None], v.shape)
    cross = np.sqrt(np.einsum("...i,...i->...", *(2 * [_cross(v, b)])))
    cosang = np.einsum("...i,...i->...", v, b)
    return np.arctan2(cross, cosang).max(axis=-1)


@dataclass
class BatchSolutions:
    """Solutions of N problems, padded to 4: what ``solve_p3p`` returns for (N, 3, 3) input.

    Attributes
    ----------
    R_world_cam : (N, 4, 3, 3); C_world : (N, 4, 3); distances : (N, 4, 3) to P1, P2, P3.
    valid : (N, 4) bool, which slots hold a solution (valid ones come first).
    double_root : (N, 4) bool, a solution found twice (repeated root, on the danger cylinder).
    error : (N, 4) largest bearing error (radians) of each solution; NaN in empty slots.
    """

    R_world_cam: np.ndarray
    C_world: np.ndarray
    distances: np.ndarray
    valid: np.ndarray
    double_root: np.ndarray
    error: np.ndarray

    @property
    def count(self) -> np.ndarray:
        """(N,) number of distinct solutions."""
        return self.valid.sum(axis=1)

    def poses(self, i: int) -> list[Pose]:
        """Problem i's solutions as a list of :class:`Pose`."""
        out = []
        for k in np.nonzero(self.valid[i])[0]:
            flags = ("double_root",) if self.double_root[i, k] else ()
            out.append(Pose(self.R_world_cam[i, k].copy(), self.C_world[i, k].copy(), flags))
        return out


#: Fields of :class:`BatchSolutions`, all (N, 4, ...) arrays.
_FIELDS = ("R_world_cam", "C_world", "distances", "valid", "double_root", "error")
