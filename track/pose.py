"""Camera poses in the project's convention (camera-to-world; see :mod:`track.conventions`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A camera pose: ``R_world_cam`` (3, 3) and optical centre ``C_world`` (3,).

    ``flags`` carries solver remarks (for example ``"double_root"`` for a solution that a solver
    found twice because the camera is on the danger cylinder).
    """

    R_world_cam: np.ndarray
    C_world: np.ndarray
    flags: tuple[str, ...] = ()

    @classmethod
    def from_world_to_camera(cls, R_cam_world, t_cam, flags: tuple[str, ...] = ()) -> "Pose":
        """From OpenCV's / PoseLib's x_cam = R_cam_world @ X + t_cam."""
        R = np.asarray(R_cam_world, dtype=float)
        t = np.asarray(t_cam, dtype=float).reshape(3)
        return cls(R.T.copy(), -R.T @ t, flags)

    def world_to_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(R_cam_world, t_cam) with x_cam = R_cam_world @ X + t_cam."""
        R_cw = self.R_world_cam.T
        return R_cw, -R_cw @ self.C_world

    def bearings_to(self, points_world) -> np.ndarray:
        """Unit bearings (rows) in the camera frame towards the given (M, 3) world points."""
        v = (np.asarray(points_world, dtype=float) - self.C_world) @ self.R_world_cam
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


#: |view direction x up| below this: the camera looks along ``up`` and the image has no "up".
ALONG_UP = 1e-9


def _view_and_right(C_world, target_world, up_world):
    f = np.asarray(target_world, dtype=float) - np.asarray(C_world, dtype=float)
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    up = np.broadcast_to(np.asarray(up_world, dtype=float), f.shape)
    return f, np.cross(f, up)


def looks_along_up(C_world, target_world, up_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Whether a camera at ``C_world`` looking at ``target_world`` looks along ``up_world``:
    a bool, or (N,) for (N, 3) inputs."""
    _, x = _view_and_right(C_world, target_world, up_world)
    return np.linalg.norm(x, axis=-1) < ALONG_UP


def look_at(C_world, target_world, up_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``R_world_cam`` of a camera at ``C_world`` looking at ``target_world``, (3, 3) or
    (N, 3, 3) for (N, 3) inputs.

    OpenCV axes: z towards the target, x = z x up (right in the image), y = z x x (down), so
    ``up_world`` points up the image. Where the camera looks along ``up_world``
    (:func:`looks_along_up`), the world x axis serves as up.
    """
    f, x = _view_and_right(C_world, target_world, up_world)
    bad = np.linalg.norm(x, axis=-1) < ALONG_UP
    if np.any(bad):
        x = np.where(bad[..., None], np.cross(f, np.broadcast_to([1.0, 0.0, 0.0], f.shape)), x)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(f, x)
    return np.stack([x, y, f], axis=-1)
