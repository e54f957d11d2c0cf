"""Pixels to unit bearing vectors in the camera frame, and the control points' bearings.

Camera frame: OpenCV's (x right, y down, z forward). Pixels: OpenCV's convention. A bearing is
the unit vector from the optical centre along the ray through the (undistorted) pixel. The
control points' bearings are the rows of a (3, 3) array in the order P1, P2, P3 and their
cosines follow Rieck's naming, c1 = b2.b3, c2 = b3.b1, c3 = b1.b2 (see
:mod:`track.conventions`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from track.conventions import cosines_from_bearings

from .camera import Camera
from .detection import homography_center
from .errors import DetectError

__all__ = ["bearings_from_pixels", "center_from_corners", "control_point_bearings",
           "cosines_from_bearings", "distort_normalized", "normalized_from_pixels"]

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def normalized_from_pixels(pixels_px, camera: Camera) -> np.ndarray:
    """(..., 2) pixels -> (..., 2) undistorted normalised coordinates (x/z, y/z).

    Undistorts with the camera's model when it has one (iterated to 1e-14 in normalised
    coordinates, far below detection noise).
    """
    if not isinstance(camera, Camera):
        raise DetectError(f"camera must be a detect.Camera, got {type(camera).__name__}")
    uv = np.asarray(pixels_px, dtype=float)
    if uv.ndim == 0 or uv.shape[-1] != 2:
        raise DetectError(f"pixels_px must have shape (..., 2) (u, v), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise DetectError("pixels_px contains NaN or infinite values")
    flat = uv.reshape(-1, 2)
    if camera.distortion_model == "none":
        xy = np.linalg.solve(camera.K, np.column_stack([flat, np.ones(len(flat))]).T).T
        xy = xy[:, :2] / xy[:, 2:3]
    else:
        src = flat.reshape(-1, 1, 2)
        if camera.distortion_model == "opencv":
            xy = cv2.undistortPoints(src, camera.K, camera.distortion_coeffs,
                                     criteria=_UNDISTORT_CRITERIA)
        else:
            xy = cv2.fisheye.undistortPoints(src, camera.K, camera.distortion_coeffs,
                                             criteria=_UNDISTORT_CRITERIA)
        xy = xy.reshape(-1, 2)
    return xy.reshape(uv.shape)


def distort_normalized(xy, camera: Camera) -> np.ndarray:
    """(..., 2) undistorted normalised coordinates -> (..., 2) pixels (the camera's projection)."""
    xy = np.asarray(xy, dtype=float)
    flat = xy.reshape(-1, 2)
    if camera.distortion_model == "none":
        uv = flat @ camera.K[:2, :2].T + camera.K[:2, 2]
    else:
        pts = np.column_stack([flat, np.ones(len(flat))]).reshape(-1, 1, 3)
        zero = np.zeros(3)
        if camera.distortion_model == "opencv":
            uv, _ = cv2.projectPoints(pts, zero, zero, camera.K, camera.distortion_coeffs)
        else:
            uv, _ = cv2.fisheye.projectPoints(pts, zero, zero, camera.K,
                                              camera.distortion_coeffs)
        uv = uv.reshape(-1, 2)
    return uv.reshape(xy.shape)


def bearings_from_pixels(pixels_px, camera: Camera) -> np.ndarray:
    """(..., 2) pixels -> (..., 3) unit bearings in the camera frame (undistorted first)."""
    xy = normalized_from_pixels(pixels_px, camera)
    rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def center_from_corners(corners_px, camera: Camera) -> np.ndarray:
    """(4, 2) corners in the (distorted) image -> (2,) pixel of the tag's centre.

    A homography maps the square's centre to the intersection of its diagonals only on the
    pinhole image plane, so the corners are undistorted first, the diagonals intersected there,
    and the point distorted back: the exact image of the centre when the corners are exact.
    Without distortion this is :func:`detect.detection.homography_center`.
    """
    if not camera.has_distortion:
        return homography_center(corners_px)
    xy = normalized_from_pixels(corners_px, camera)
    return distort_normalized(homography_center(xy), camera)


def control_point_bearings(centers_px: Mapping[int, Sequence[float]], control_ids: Sequence[int],
                           camera: Camera) -> np.ndarray:
    """Tag centres by id -> (3, 3) bearings, row j for the tag of control point P_{j+1}.

    ``centers_px`` maps tag id to its (u, v) centre (e.g. ``{i: d.center_px for i, d in
    frame.tags.items()}``); ``control_ids`` are the ids of P1, P2, P3 in that order. Raises
    :class:`DetectError` when one is missing: check the frame's ``usable`` flag first.
    """
    control_ids = [int(i) for i in control_ids]
    if len(control_ids) != 3 or len(set(control_ids)) != 3:
        raise DetectError(f"control_ids must be three distinct tag ids (P1, P2, P3), "
                          f"got {control_ids}")
    missing = [i for i in control_ids if i not in centers_px]
    if missing:
        raise DetectError(f"no centre for control tag(s) {missing}; this frame is not usable "
                          "for P3P (check its usable flag)")
    return bearings_from_pixels(np.array([centers_px[i] for i in control_ids], float), camera)
