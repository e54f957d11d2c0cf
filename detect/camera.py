"""The camera a dataset was taken with: ``camera.json``.

Format (written by ``p3p render``; a user's own file for their own images works the same)::

    {"width": 640, "height": 480,
     "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
     "distortion": null | {"model": "opencv", "coefficients": [k1, k2, p1, p2, k3 ...]}
                        | {"model": "fisheye", "coefficients": [k1, k2, k3, k4]},
     "pixel_center": "integer"}

``pixel_center`` is ``"integer"`` (OpenCV: pixel (0, 0)'s centre at (0, 0), the default when the
key is absent) or ``"half"`` (pixel centres at i + 0.5, as in libapriltag and Mitsuba); a
``"half"`` K is shifted by -0.5 on load, so :class:`Camera` always holds OpenCV's convention.
A distortion object may also give OpenCV's coefficients by name (``k1, k2, p1, p2, k3, ...``).
The fields and their defaults: :class:`detect.schema.CameraInput`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DetectError
from .schema import CameraInput, read_record

DISTORTION_MODELS = ("none", "opencv", "fisheye")
_MODEL_ALIASES = {"radtan": "opencv", "brown": "opencv", "brown-conrady": "opencv",
                  "plumb_bob": "opencv", "equidistant": "fisheye", "kannala-brandt": "fisheye"}
_OPENCV_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4",
                 "tau_x", "tau_y")
_OPENCV_LENGTHS = (4, 5, 8, 12, 14)


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole intrinsics in OpenCV's pixel convention, with an optional distortion model.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : (3, 3) float array
        [[fx, s, cx], [0, fy, cy], [0, 0, 1]], pixel centres at integers.
    distortion_model : str
        ``"none"``, ``"opencv"`` (cv2.undistortPoints) or ``"fisheye"`` (cv2.fisheye).
    distortion_coeffs : (k,) float array
        The model's coefficients in OpenCV's order; empty for ``"none"``.
    """

    width: int
    height: int
    K: np.ndarray
    distortion_model: str = "none"
    distortion_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        K = check_intrinsics(self.K)
        object.__setattr__(self, "K", K)
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0):
                raise DetectError(f"camera {name} must be a positive integer (pixels), got {v!r}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise DetectError(f"distortion model {self.distortion_model!r} is unknown; expected "
                              f"one of {', '.join(DISTORTION_MODELS)}")
        d = np.asarray(self.distortion_coeffs, float).ravel()
        if self.distortion_model == "none":
            d = np.zeros(0)
        elif self.distortion_model == "opencv" and d.size not in _OPENCV_LENGTHS:
            raise DetectError(f"opencv distortion needs 4, 5, 8, 12 or 14 coefficients "
                              f"(k1, k2, p1, p2[, k3 ...]), got {d.size}")
        elif self.distortion_model == "fisheye" and d.size != 4:
            raise DetectError(f"fisheye distortion needs 4 coefficients (k1..k4), got {d.size}")
        if not np.all(np.isfinite(d)):
            raise DetectError(f"distortion coefficients must be finite, got {d.tolist()}")
        if self.distortion_model != "none" and not np.any(d):
            object.__setattr__(self, "distortion_model", "none")
            d = np.zeros(0)
        object.__setattr__(self, "distortion_coeffs", d)

    @property
    def has_distortion(self) -> bool:
        return self.distortion_model != "none"

    @classmethod
    def from_json(cls, path) -> "Camera":
        """Read ``camera.json`` (see the module docstring); errors name the file and field."""
        path = Path(path)
        if path.is_dir():
            path = path / "camera.json"
        if not path.is_file():
            raise DetectError(f"{path} does not exist: detection needs the camera's intrinsics, "
                              'a JSON file like {"width": 640, "height": 480, "K": [[fx, 0, cx], '
                              '[0, fy, cy], [0, 0, 1]], "distortion": null, '
                              '"pixel_center": "integer"}')
        try:
            obj = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DetectError(f"{path} is not readable JSON: {exc}") from None
        try:
            return cls.from_dict(obj)
        except DetectError as exc:
            raise DetectError(f"{path}: {exc}") from None

    @classmethod
    def from_dict(cls, obj) -> "Camera":
        """A parsed ``camera.json`` (:class:`detect.schema.CameraInput`)."""
        try:
            c = read_record(CameraInput, obj)
        except ValueError as exc:
            raise DetectError(str(exc)) from None
        K = np.array(c.K, dtype=float)
        if c.pixel_center == "half":
            K[0, 2] -= 0.5
            K[1, 2] -= 0.5
        model, coeffs = _parse_distortion(c.distortion)
        return cls(width=c.width, height=c.height, K=K, distortion_model=model,
                   distortion_coeffs=coeffs)

    def to_dict(self) -> dict:
        dist = None if not self.has_distortion else {
            "model": self.distortion_model, "coefficients": self.distortion_coeffs.tolist()}
        return {"width": int(self.width), "height": int(self.height), "K": self.K.tolist(),
                "distortion": dist, "pixel_center": "integer"}


def check_intrinsics(K) -> np.ndarray:
    """Validate a 3x3 pinhole matrix (positive focal lengths, last row 0 0 1)."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise DetectError(f"K must be 3x3 [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise DetectError(f"K contains NaN or infinite values: {K.tolist()}")
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[1, 0] == 0 and np.allclose(K[2], [0, 0, 1])):
        raise DetectError("K must be upper triangular with positive fx, fy and last row [0, 0, 1], "
                          f"got {K.tolist()}")
    return K


def _parse_distortion(dist):
    if dist is None or dist == [] or dist == {}:
        return "none", np.zeros(0)
    if isinstance(dist, (list, tuple)):
        return "opencv", _coeffs(dist)
    model = str(dist.get("model", "opencv")).lower()
    model = _MODEL_ALIASES.get(model, model)
    if model not in DISTORTION_MODELS:
        raise DetectError(f'distortion model {dist.get("model")!r} is unknown; expected one of '
                          f'{", ".join(DISTORTION_MODELS)}')
    if model == "none":
        return "none", np.zeros(0)
    for key in ("coefficients", "coeffs", "dist_coeffs"):
        if key in dist:
            return model, _coeffs(dist[key])
    names = [n for n in (_OPENCV_NAMES if model == "opencv" else ("k1", "k2", "k3", "k4"))]
    if any(n in dist for n in names):
        values = [float(dist.get(n, 0.0)) for n in names]
        if model == "opencv":
            last = max(i for i, n in enumerate(names) if n in dist)
            size = next(n for n in _OPENCV_LENGTHS if n > last)
            values = values[:size]
        return model, _coeffs(values)
    raise DetectError(f'distortion {dist!r} gives no coefficients; expected "coefficients": '
                      "[k1, k2, p1, p2, k3] (opencv) or [k1, k2, k3, k4] (fisheye)")


def _coeffs(values) -> np.ndarray:
    try:
        return np.array(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise DetectError(f"distortion coefficients must be numbers, got {values!r}") from None
