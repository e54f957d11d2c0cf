"""Conventions shared by every module of ``track/`` (and by the stages that feed it).

Frames
------
World frame
    Any right-handed metric frame in which the three control points are known. Scenes put the
    tags on the ground plane z = 0 by default, but nothing in ``track/`` assumes that.
Camera frame
    OpenCV's: origin at the optical centre, x to the right of the image, y down the image,
    z forward along the optical axis.
Canonical frame (Rieck, section 2.2 and 5.1)
    The frame in which the paper's formulas hold: the control points' circumcircle is the unit
    circle in the plane z = 0, the camera is at z > 0, and the points are rotated about z so that
    t1 + t2 + t3 = 0 with t_j = tan(phi_j / 2). Lengths are in units of the circumradius R.
    :class:`track.cylinder.DangerCylinder` maps between world and canonical coordinates exactly.

Poses
-----
A pose is camera-to-world: ``R_world_cam`` (3, 3) rotates camera-frame vectors into the world
frame and ``C_world`` (3,) is the optical centre in world coordinates, so that a world point X has
camera coordinates ``R_world_cam.T @ (X - C_world)``. (OpenCV's ``rvec, tvec`` are world-to-camera:
``R_cam_world = R_world_cam.T`` and ``t = -R_world_cam.T @ C_world``.)

Measurements
------------
Bearings are unit vectors in the camera frame, one per control point, as the rows of a (3, 3)
array in the fixed order P1, P2, P3 (row j is the direction from the optical centre towards P_j).
Control points are the rows of a (3, 3) array in the same order.

Cosines follow Rieck's naming: theta_j is the angle at the camera between the rays to the two
control points other than P_j, so ``c1 = b2 . b3``, ``c2 = b3 . b1``, ``c3 = b1 . b2``; d_j is
the distance between the two control points other than P_j.

Batches
-------
Every numeric function accepts an optional leading batch axis: (3, 3) bearings for one frame or
(N, 3, 3) for N independent problems; results carry the same leading axis.
"""

from __future__ import annotations

import numpy as np

from .errors import TrackError

#: Bearings whose norm is further than this from 1 are rejected as not unit length.
UNIT_TOLERANCE = 1e-6


def check_control_points(points_world, *, name: str = "points_world") -> np.ndarray:
    """Validate three control points and return them as a float (3, 3) array.

    Raises :class:`TrackError` when the shape is wrong, a value is not finite, or the points are
    coincident or collinear (P3P needs a triangle with a circumcircle).
    """
    P = np.asarray(points_world, dtype=float)
    if P.shape != (3, 3):
        raise TrackError(f"{name} must have shape (3, 3) (rows P1, P2, P3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise TrackError(f"{name} contains NaN or infinite values: {P.tolist()}")
    sides = np.linalg.norm(P[[1, 2, 0]] - P[[2, 0, 1]], axis=1)
    scale = float(sides.max())
    if scale == 0.0 or sides.min() <= 1e-12 * scale:
        raise TrackError(f"{name}: two control points coincide (side lengths {sides.tolist()}); "
                         "P3P needs three distinct points")
    area2 = np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0]))
    if area2 <= 1e-9 * scale * scale:
        raise TrackError(f"{name}: the control points are collinear; P3P needs three points "
                         "that span a triangle")
    return P


def _bearings_of_shape(bearings_cam, batch: bool | None, name: str) -> np.ndarray:
    """The bearings as a float array, or :class:`TrackError` when the shape is not (3, 3)
    (``batch=False``), (N, 3, 3) (``batch=True``) or either (``None``)."""
    B = np.asarray(bearings_cam, dtype=float)
    ok_shape = (B.ndim == 2 and B.shape == (3, 3)) if batch is False else \
               (B.ndim == 3 and B.shape[1:] == (3, 3)) if batch is True else \
               (B.shape == (3, 3) or (B.ndim == 3 and B.shape[1:] == (3, 3)))
    if not ok_shape:
        want = {False: "(3, 3)", True: "(N, 3, 3)", None: "(3, 3) or (N, 3, 3)"}[batch]
        raise TrackError(f"{name} must have shape {want} (rows = unit bearings of P1, P2, P3), "
                         f"got {B.shape}")
    return B


def check_bearings(bearings_cam, *, batch: bool | None = None,
                   name: str = "bearings_cam") -> np.ndarray:
    """Validate unit bearings, (3, 3) or (N, 3, 3), and return them as a float array.

    ``batch=True`` demands the (N, 3, 3) form, ``batch=False`` the (3, 3) form, ``None`` accepts
    either. Raises :class:`TrackError` naming the problem: wrong shape, NaN or infinity, or a
    vector whose length is not 1 (normalise pixel rays before calling).
    """
    B = _bearings_of_shape(bearings_cam, batch, name)
    if not np.all(np.isfinite(B)):
        bad = np.argwhere(~np.isfinite(B))[0].tolist()
        raise TrackError(f"{name} contains NaN or infinite values (first at index {bad})")
    norms = np.sqrt(np.einsum("...i,...i->...", B, B))
    err = np.abs(norms - 1.0)
    if np.any(err > UNIT_TOLERANCE):
        i = np.unravel_index(int(np.argmax(err)), err.shape)
        raise TrackError(f"{name} must be unit vectors: vector {list(i)} has length "
                         f"{norms[i]:.9g}; divide each ray by its norm first")
    return B


def screen_bearings(bearings_cam, *, batch: bool, name: str = "bearings_cam"):
    """Bearings for a tracker's step: (B, bad), B (N, 3, 3) and bad (N,) bool.

    The shape must be right ((3, 3) for ``batch=False``, (N, 3, 3) for ``batch=True``; else
    :class:`TrackError`), but a frame whose bearings are not finite or not unit length is not
    an error: it is marked ``bad`` and its rows are replaced by the axes (three valid, mutually
    orthogonal bearings), so the tracker can compute on it and then discard the result.
    """
    B = _bearings_of_shape(bearings_cam, bool(batch), name).reshape(-1, 3, 3)
    with np.errstate(invalid="ignore"):
        norms = np.sqrt(np.einsum("nji,nji->nj", B, B))
        bad = ~np.all(np.isfinite(B), axis=(1, 2)) | np.any(np.abs(norms - 1.0) > UNIT_TOLERANCE,
                                                            axis=1)
    if np.any(bad):
        B = B.copy()
        B[bad] = np.eye(3)
    return B, bad


def cosines_from_bearings(bearings_cam: np.ndarray) -> np.ndarray:
    """(..., 3, 3) unit bearings -> (..., 3) cosines (c1, c2, c3) = (b2.b3, b3.b1, b1.b2)."""
    B = np.asarray(bearings_cam, dtype=float)
    return np.einsum("...ji,...ji->...j", B[..., [1, 2, 0], :], B[..., [2, 0, 1], :])
