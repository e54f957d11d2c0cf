"""What a solver returns: poses from distances, their bearing errors, and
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


def poses_from_distances(dist, bearings, points):
    """Camera-to-world poses from distances along the bearings.

    Parameters
    ----------
    dist : (N, k, 3) distances x, y, z to P1, P2, P3 (world units).
    bearings : (N, 3, 3) unit bearings (rows), camera frame.
    points : (N, 3, 3) control points (rows), world frame.

    Returns
    -------
    R_world_cam : (N, k, 3, 3), C_world : (N, k, 3). The rotation maps the triangle built by
    the distances along the bearings onto the control points (orthonormal frames of the two
    triangles, exact when the distances solve system (1)).
    """
    Xc = dist[..., :, None] * bearings[:, None, :, :]  # (N, k, 3, 3) camera-frame points

    def frame(X):
        e1 = _unit(X[..., 1, :] - X[..., 0, :])
        e3 = _unit(_cross(e1, X[..., 2, :] - X[..., 0, :]))
        return np.stack([e1, _cross(e3, e1), e3], axis=-1)  # columns

    with np.errstate(invalid="ignore", divide="ignore"):
        Fc = frame(Xc)
        Fw = frame(points)[:, None]
    R = Fw @ np.swapaxes(Fc, -1, -2)
    C = points[:, None, 0, :] - np.einsum("...ij,...j->...i", R, Xc[..., 0, :])
    return R, C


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
