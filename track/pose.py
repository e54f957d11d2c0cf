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
