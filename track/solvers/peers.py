"""Peer P3P solvers behind ``solve_p3p``'s interface: OpenCV's P3P and AP3P, PoseLib's p3p.

Each adapter calls its library once per problem (they take one problem per call) and returns a
:class:`track.solvers.solutions.BatchSolutions`, so callers swap methods by name. Conventions
converted here: OpenCV takes pixel coordinates, so bearings are passed as normalised image points
(x/z, y/z) with an identity camera matrix (bearings must then have z > 0); PoseLib takes unit
bearings. Both return world-to-camera poses x_cam = R X + t; solutions with a control point
behind the camera are dropped, as our solvers do.
"""

from __future__ import annotations

import numpy as np

from ..errors import TrackError
from .solutions import MAX_SOLUTIONS, BatchSolutions, bearing_errors

_CV_FLAGS = {"opencv-p3p": "SOLVEPNP_P3P", "opencv-ap3p": "SOLVEPNP_AP3P"}


def _opencv(method):
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - opencv is a core dependency
        raise TrackError("method %r needs OpenCV (opencv-contrib-python-headless)" % method) from exc
    flag = getattr(cv2, _CV_FLAGS[method])
    K = np.eye(3)

    def solve(b, X):
        if np.any(b[:, 2] <= 1e-12):
            return []  # OpenCV needs image points: a bearing at or behind 90 degrees has none
        img = (b[:, :2] / b[:, 2:]).astype(np.float64).reshape(3, 1, 2)
        n, rvecs, tvecs = cv2.solveP3P(X.reshape(3, 1, 3).astype(np.float64), img, K, None, flag)
        out = []
        for rv, tv in zip(rvecs[:n], tvecs[:n]):
            Rm, _ = cv2.Rodrigues(rv)
            out.append((Rm, np.asarray(tv, float).reshape(3)))
        return out

    return solve


def _poselib():
    try:
        import poselib
    except ImportError as exc:
        raise TrackError("method 'poselib' needs the optional PoseLib package: "
                         "pip install 'p3p-danger[peers]'") from exc

    def solve(b, X):
        return [(np.asarray(ps.R), np.asarray(ps.t)) for ps in poselib.p3p(b, X)]

    return solve


def peer_solver(method: str):
    """A function (bearings (3, 3), points (3, 3)) -> list of (R_cam_world, t_cam)."""
    if method in _CV_FLAGS:
        return _opencv(method)
    if method == "poselib":
        return _poselib()
    raise TrackError(f"unknown peer method {method!r}; use one of opencv-p3p, opencv-ap3p, "
                     "poselib")


def solve_peer(method: str, bearings, points) -> BatchSolutions:
    """Run a peer on N problems ((N, 3, 3) each); padded like the algebraic solvers' output."""
    solve = peer_solver(method)
    N = len(bearings)
    R = np.full((N, MAX_SOLUTIONS, 3, 3), np.nan)
    C = np.full((N, MAX_SOLUTIONS, 3), np.nan)
    valid = np.zeros((N, MAX_SOLUTIONS), bool)
    for i in range(N):
        k = 0
        for Rcw, t in solve(bearings[i], points[i]):
            Xc = points[i] @ Rcw.T + t  # camera-frame points: in front along their bearings
            if k == MAX_SOLUTIONS or not np.all(np.einsum("ij,ij->i", Xc, bearings[i]) > 0):
                continue
            R[i, k] = Rcw.T
            C[i, k] = -Rcw.T @ t
            valid[i, k] = True
            k += 1
    Rs = np.where(valid[..., None, None], R, np.eye(3))
    Cs = np.where(valid[..., None], C, 0.0)
    err = np.where(valid, bearing_errors(Rs, Cs, bearings, points), np.nan)
    dist = np.linalg.norm(points[:, None] - C[:, :, None], axis=-1)
    return BatchSolutions(R, C, dist, valid, np.zeros_like(valid), err)
