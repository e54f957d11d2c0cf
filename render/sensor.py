"""Sensor effects applied after rendering: lens distortion, Gaussian noise, 8-bit encoding.

(Motion blur is sub-frame averaging, done in :mod:`render.sequence` because it needs the
renderer.) Images stay linear: an sRGB curve would bias AprilTag edge positions.
"""

from __future__ import annotations

import numpy as np

from scenes import Camera


def undistort_normalized(camera: Camera, xy_d, iterations: int = 30) -> np.ndarray:
    """Invert OpenCV's distortion model: distorted normalised coordinates -> undistorted."""
    xy_d = np.asarray(xy_d, dtype=float)
    k1, k2, p1, p2, k3 = camera.dist_coeffs
    x, y = xy_d[..., 0].copy(), xy_d[..., 1].copy()
    for _ in range(iterations):  # the fixed-point iteration of OpenCV's undistortPoints
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x = (xy_d[..., 0] - dx) / radial
        y = (xy_d[..., 1] - dy) / radial
    return np.stack([x, y], axis=-1)


def distortion_maps(camera: Camera) -> tuple[np.ndarray, np.ndarray] | None:
    """``cv2.remap`` maps that turn a pinhole render into the distorted camera's image.

    For each pixel of the distorted image, the pixel of the pinhole image that shows the same
    ray. None when the camera has no distortion.
    """
    if not camera.distortion:
        return None
    v, u = np.mgrid[0:camera.height, 0:camera.width].astype(float)
    xy_d = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy], axis=-1)
    xy = undistort_normalized(camera, xy_d)
    map_x = (camera.fx * xy[..., 0] + camera.cx).astype(np.float32)
    map_y = (camera.fy * xy[..., 1] + camera.cy).astype(np.float32)
    return map_x, map_y


def apply_distortion(img: np.ndarray, maps) -> np.ndarray:
    import cv2

    if maps is None:
        return img
    return cv2.remap(img, maps[0], maps[1], interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def add_noise(img: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Additive Gaussian noise of standard deviation ``sigma`` (fraction of full scale)."""
    if sigma <= 0:
        return img
    return img + rng.normal(scale=sigma, size=img.shape).astype(np.float32)


def to_gray_uint8(img: np.ndarray) -> np.ndarray:
    """Linear RGB (H, W, 3) or grey (H, W) in [0, 1] -> 8-bit grey, rounded, clipped."""
    g = img if img.ndim == 2 else img[..., :3] @ np.full(3, 1.0 / 3.0, np.float32)
    return np.clip(np.rint(g * 255.0), 0, 255).astype(np.uint8)
