"""What a scene is: three AprilTags (the control points), a camera, a background and a trajectory.

A :class:`Scene` is built and validated by :func:`scenes.load`; everything in it is plain numpy.

Frames and units
----------------
World coordinates are metres. The *layout frame* has its origin at the control points'
circumcentre, ``e_z`` along the tags' face normal (the side the camera must be on) and ``e_x``
towards polar angle 0 of the layout (for a ``circle`` layout the circle's own phi = 0; for a
``points`` layout the direction of P1). Trajectories are written in cylindrical coordinates of this
frame in units of the circumradius R (= the danger cylinder's radius): ``rho`` from the axis,
``theta`` polar angle, ``h`` height above the tags' plane. The camera convention is OpenCV's and
poses are camera-to-world, as stated in :mod:`track.conventions`.

Tag corners
-----------
``Tag.corners_world`` follows libapriltag's order (the upstream detector's ``lb-rb-rt-lt``):
bottom-left, bottom-right, top-right, top-left of the upright tag image, i.e. tag-frame
(-1, -1), (+1, -1), (+1, +1), (-1, +1) with the tag frame's x to the right of the printed tag, y up
it and z out of its face. Corners are those of the black square (``size_m`` is its edge length);
the printed tag adds a white border of one cell around it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from track import DangerCylinder

#: AprilTag families that can be generated without network access (OpenCV's aruco dictionaries):
#: family -> (cells across the black square, cells across the whole printed tag incl. white border).
TAG_FAMILIES = {
    "tag16h5": (6, 8),
    "tag25h9": (7, 9),
    "tag36h10": (8, 10),
    "tag36h11": (8, 10),
}

#: libapriltag's corner order in the tag frame (x right, y up the printed tag), units of size/2.
CORNER_SIGNS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


@dataclass(frozen=True)
class Tag:
    """One AprilTag; its centre is control point ``control_point`` (1, 2 or 3)."""

    id: int
    family: str
    size_m: float
    control_point: int
    center_world: np.ndarray  # (3,)
    R_world_tag: np.ndarray  # (3, 3): columns = tag x (right), y (up), z (face normal)

    @property
    def corners_world(self) -> np.ndarray:
        """(4, 3) corners of the black square in libapriltag's order (see module docstring)."""
        h = 0.5 * self.size_m
        ex, ey = self.R_world_tag[:, 0], self.R_world_tag[:, 1]
        return self.center_world + h * (CORNER_SIGNS[:, :1] * ex + CORNER_SIGNS[:, 1:] * ey)

    @property
    def printed_size_m(self) -> float:
        """Edge length of the whole printed tag, white border included."""
        black, total = TAG_FAMILIES[self.family]
        return self.size_m * total / black

    @property
    def normal_world(self) -> np.ndarray:
        return self.R_world_tag[:, 2]


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics in OpenCV's pixel convention (pixel (0, 0)'s centre at (0, 0)).

    ``distortion`` is None or OpenCV's (k1, k2, p1, p2, k3) as a dict; it is applied to the
    rendered image after rendering and to every projected ground-truth point.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: dict | None = None

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_x_deg(self) -> float:
        return float(np.degrees(2.0 * np.arctan(0.5 * self.width / self.fx)))

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV's (k1, k2, p1, p2, k3); zeros without distortion."""
        d = self.distortion or {}
        return np.array([float(d.get(k, 0.0)) for k in ("k1", "k2", "p1", "p2", "k3")])

    def distort_normalized(self, xy) -> np.ndarray:
        """OpenCV's distortion model on normalised image coordinates (..., 2) -> (..., 2)."""
        xy = np.asarray(xy, dtype=float)
        if not self.distortion:
            return xy
        k1, k2, p1, p2, k3 = self.dist_coeffs
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def project(self, X_world, R_world_cam, C_world) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixels (N, 2) (distortion included) and depths z_cam (N,)."""
        X_cam = (np.asarray(X_world, dtype=float) - np.asarray(C_world)) @ np.asarray(R_world_cam)
        z = X_cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = X_cam[..., :2] / z[..., None]
        xy = self.distort_normalized(xy)
        uv = np.stack([self.fx * xy[..., 0] + self.cx, self.fy * xy[..., 1] + self.cy], axis=-1)
        return uv, z

    def in_image(self, uv, margin_px: float = 0.0) -> np.ndarray:
        """Whether pixels (..., 2) lie inside the image, ``margin_px`` away from its edges."""
        uv = np.asarray(uv)
        lo = -0.5 + margin_px
        return ((uv[..., 0] >= lo) & (uv[..., 0] <= self.width - 0.5 - margin_px)
                & (uv[..., 1] >= lo) & (uv[..., 1] <= self.height - 0.5 - margin_px))


@dataclass(frozen=True)
class LayoutFrame:
    """Origin (circumcentre) and axes of the layout frame, in world coordinates; R in metres."""

    origin_world: np.ndarray
    e_x: np.ndarray
    e_y: np.ndarray
    e_z: np.ndarray
    radius_m: float

    def to_world(self, xyh_R) -> np.ndarray:
        """Layout-frame Cartesian points (..., 3) in units of R -> world points in metres."""
        p = np.asarray(xyh_R, dtype=float) * self.radius_m
        return self.origin_world + p[..., :1] * self.e_x + p[..., 1:2] * self.e_y + p[..., 2:] * self.e_z

    def from_cylindrical(self, rho_R, theta_rad, h_R) -> np.ndarray:
        rho, th, h = np.broadcast_arrays(np.asarray(rho_R, float), np.asarray(theta_rad, float),
                                         np.asarray(h_R, float))
        return self.to_world(np.stack([rho * np.cos(th), rho * np.sin(th), h], axis=-1))


@dataclass(frozen=True)
class Background:
    """Ground plane texture and (for the ``shaded`` quality) the lighting."""

    ground: str  # "checker" | "noise" | "plain"
    ground_size_R: float
    ground_albedo: tuple[float, float]
    checker_size_R: float
    light_height_R: float
    light_size_R: float
    light_power: float  # irradiance from the area light on the tags' plane, relative units
    ambient: float  # constant environment radiance
    ground_z_m: float = 0.0  # the ground is the world plane z = ground_z_m, facing +z
    props: tuple = ()  # boxes on the ground that cast shadows: ((center (3,), half_extent (3,)), ...)


def segment_hits_box(A, B, center, half_extent) -> np.ndarray:
    """Whether segments A -> B (..., 3) pass through an axis-aligned box (slab test)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    d = B - A
    lo, hi = np.asarray(center) - half_extent, np.asarray(center) + half_extent
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - A) / d, (hi - A) / d
    inside = (A >= lo) & (A <= hi)
    # an axis the segment does not move along: all t or none, as A is inside the slab or not
    near = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    far = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    t_near, t_far = near.max(axis=-1), far.min(axis=-1)
    return (t_near <= t_far) & (t_far >= 0) & (t_near <= 1)


@dataclass(frozen=True)
class Sensor:
    """Effects applied after rendering (fields and defaults: :class:`scenes.schema.SensorTable`)."""

    noise_sigma: float  # standard deviation, fraction of full scale
    blur_subframes: int
    shutter: float  # exposure as a fraction of the frame interval, centred on the frame time


@dataclass(frozen=True)
class Trajectory:
    """The sampled camera path: one row per frame."""

    timestamps: np.ndarray  # (F,) seconds
    C_world: np.ndarray  # (F, 3)
    R_world_cam: np.ndarray  # (F, 3, 3)
    segment: np.ndarray  # (F,) int: index into Scene.segments, -1 for an inserted transit

    def __len__(self) -> int:
        return len(self.timestamps)

    def pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Camera pose at time ``t`` (linear position, rotation by normalised quaternion lerp)."""
        from .geometry import matrix_from_quaternion_xyzw, quaternion_xyzw_from_matrix

        ts = self.timestamps
        if len(ts) == 1:
            return self.R_world_cam[0], self.C_world[0]
        i = int(np.clip(np.searchsorted(ts, t) - 1, 0, len(ts) - 2))
        a = float(np.clip((t - ts[i]) / (ts[i + 1] - ts[i]), -1.0, 2.0))
        C = (1 - a) * self.C_world[i] + a * self.C_world[i + 1]
        q0 = quaternion_xyzw_from_matrix(self.R_world_cam[i])
        q1 = quaternion_xyzw_from_matrix(self.R_world_cam[i + 1])
        if q0 @ q1 < 0:
            q1 = -q1
        return matrix_from_quaternion_xyzw((1 - a) * q0 + a * q1), C


@dataclass(frozen=True)
class Scene:
    """Everything needed to render one sequence; built by :func:`scenes.load`."""

    name: str
    description: str
    seed: int
    fps: float
    tags: tuple[Tag, Tag, Tag]
    layout: LayoutFrame
    camera: Camera
    background: Background
    sensor: Sensor
    segments: tuple[dict, ...]
    trajectory: Trajectory
    config: dict = field(repr=False)  # the scene as loaded, defaults filled in (JSON-able)
    source: str = ""

    @property
    def control_points_world(self) -> np.ndarray:
        """(3, 3) rows P1, P2, P3: the tag centres in the scene's tag order."""
        return np.stack([t.center_world for t in self.tags])

    @functools.cached_property
    def cylinder(self) -> DangerCylinder:
        """The danger cylinder through the tag centres (:class:`track.DangerCylinder`)."""
        return DangerCylinder(self.control_points_world)

    @property
    def radius_m(self) -> float:
        return self.layout.radius_m

    def occluded(self, C_world, X_world) -> np.ndarray:
        """Whether the lines of sight from ``C_world`` to points (N, 3) are blocked by a prop."""
        X = np.asarray(X_world, float)
        hit = np.zeros(X.shape[:-1], bool)
        for center, half in self.background.props:
            hit |= segment_hits_box(np.broadcast_to(C_world, X.shape), X, center, half)
        return hit

    def frame_indices(self, frames: int | None = None) -> np.ndarray:
        """Indices of ``frames`` frames spread evenly over the trajectory (all when None)."""
        n = len(self.trajectory)
        if frames is None or frames >= n:
            return np.arange(n)
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        if frames == 1:
            return np.array([0])
        return np.unique(np.round(np.linspace(0, n - 1, frames)).astype(int))
