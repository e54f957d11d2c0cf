"""A scene as a Mitsuba 3 scene, loaded once; the camera moves per frame through ``mi.traverse``.

Mitsuba's ``look_at`` camera frame has columns (left, up, forward); ours is OpenCV's (right, down,
forward), so ``T_world_mitsuba = T_world_cv @ diag(-1, -1, 1, 1)``. Mitsuba puts pixel centres at
i + 0.5; with ``fov_axis = x``, fx = (W / 2) / tan(fov_x / 2) and the principal point at the
image centre, which in OpenCV's convention is (W / 2 - 0.5, H / 2 - 0.5), unless moved by
``principal_point_offset_x/y`` (fractions of the image size).

``rectangle`` UVs run u = (x + 1) / 2, v = (y + 1) / 2 with bitmap row 0 at y = -1, so a texture
seen from +z would come out mirrored vertically: tag images are flipped upside down before they
are handed over, which puts the tag's top row at the rectangle's +y (the tag frame's up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scenes import Scene

from .errors import RenderError
from .textures import ground_texture, tag_image

#: Reflectance of a tag's black and white cells (linear).
TAG_BLACK, TAG_WHITE = 0.05, 0.9

QUALITIES = {
    # noise-free albedo: the fast default; a fixed 2 x 2 grid of samples per pixel (no jitter),
    # so the image has no Monte Carlo noise at all (AprilTag centres 0.04 px RMS, vs 0.08 px for
    # 4 random samples)
    "clean": {"integrator": {"type": "aov", "aovs": "albedo:albedo"}, "spp": 4,
              "sampler": {"type": "stratified", "jitter": False}},
    # an area light and a constant environment, shadows, Monte Carlo noise
    # (direct light only: one shadow ray per sample, the cheapest way to soft shadows)
    "shaded": {"integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}, "spp": 16,
               "sampler": {"type": "independent"}},
}
#: The quality of a render that names none.
DEFAULT_QUALITY = "clean"

SENSOR_ID = "camera"


def mitsuba_to_world(R_world_cam, C_world) -> np.ndarray:
    """(4, 4) Mitsuba sensor ``to_world`` for an OpenCV camera pose (camera-to-world)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R_world_cam) @ np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = C_world
    return T


def _frame_matrix(center, e_x, e_y, e_z) -> np.ndarray:
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = e_x, e_y, e_z, center
    return T


def scene_dict(scene: Scene, quality: str = DEFAULT_QUALITY, *, spp: int | None = None,
               shape_index: bool = False) -> dict:
    """The Mitsuba scene description (a dict for ``mi.load_dict``); needs a variant set.

    ``shape_index=True`` adds an ``si`` channel (clean quality only) with each pixel's shape
    index, for tests that measure where the tags landed in the image.
    """
    import mitsuba as mi

    if quality not in QUALITIES:
        raise RenderError(f"quality {quality!r} is unknown; use one of {', '.join(QUALITIES)}")
    q = QUALITIES[quality]
    integrator = dict(q["integrator"])
    if shape_index:
        if quality != "clean":
            raise RenderError("shape_index is only available with quality 'clean'")
        integrator["aovs"] += ",si:shape_index"
    cam = scene.camera
    bg = scene.background
    R = scene.radius_m
    d: dict = {
        "type": "scene",
        "integrator": integrator,
        SENSOR_ID: {
            "type": "perspective",
            "fov": cam.fov_x_deg,
            "fov_axis": "x",
            # Mitsuba shifts the sampled image position by this fraction of the image: a point
            # that a centred camera shows at u appears at u - offset * W
            "principal_point_offset_x": (cam.width / 2 - 0.5 - cam.cx) / cam.width,
            "principal_point_offset_y": (cam.height / 2 - 0.5 - cam.cy) / cam.height,
            "near_clip": 0.01 * R,
            "far_clip": 1000.0 * R,
            "to_world": mi.ScalarTransform4f(mitsuba_to_world(scene.trajectory.R_world_cam[0],
                                                              scene.trajectory.C_world[0])),
            "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height,
                     "rfilter": {"type": "box"}, "sample_border": False,
                     "pixel_format": "rgb", "component_format": "float32"},
            "sampler": {**q["sampler"], "sample_count": int(spp or q["spp"])},
        },
    }
    # Ground: a square of ground_size_R, centred below the layout's origin, on z = ground_z_m.
    half = 0.5 * bg.ground_size_R * R
    cells = max(2, int(round(bg.ground_size_R / bg.checker_size_R)))
    ground = ground_texture(bg.ground, bg.ground_albedo, cells, scene.seed)
    o = scene.layout.origin_world
    d["ground"] = {
        "type": "rectangle",
        "to_world": mi.ScalarTransform4f(_frame_matrix([o[0], o[1], bg.ground_z_m], [half, 0, 0],
                                                       [0, half, 0], [0, 0, 1])),
        "bsdf": {"type": "diffuse", "reflectance": {
            "type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(
                np.repeat(ground[::-1, :, None], 3, axis=2))),
            "raw": True, "filter_type": "nearest" if bg.ground == "checker" else "bilinear"}},
    }
    for j, tag in enumerate(scene.tags):
        img = tag_image(tag.family, tag.id).astype(np.float32) / 255.0
        refl = TAG_BLACK + (TAG_WHITE - TAG_BLACK) * img[::-1]  # flipped: see module docstring
        h = 0.5 * tag.printed_size_m
        d[f"tag{j + 1}"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(_frame_matrix(
                tag.center_world, h * tag.R_world_tag[:, 0], h * tag.R_world_tag[:, 1],
                tag.R_world_tag[:, 2])),
            "bsdf": {"type": "diffuse", "reflectance": {
                "type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(
                    np.repeat(refl[:, :, None], 3, axis=2))),
                "raw": True, "filter_type": "nearest", "wrap_mode": "clamp"}},
        }
    for k, (center, half_ext) in enumerate(bg.props):
        d[f"prop{k}"] = {
            "type": "cube",
            "to_world": mi.ScalarTransform4f(_frame_matrix(center, [half_ext[0], 0, 0],
                                                           [0, half_ext[1], 0], [0, 0, half_ext[2]])),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}},
        }
    if quality == "shaded":
        H = bg.light_height_R * R
        s = 0.5 * bg.light_size_R * R
        c = scene.layout.origin_world + np.array([0.3 * H, 0.2 * H, 0.0])
        # radiance such that a white (albedo 1) surface at the layout's origin comes out at
        # light_power: reflected radiance = albedo * E / pi with E = radiance * F
        F = _irradiance_factor(H, s, c[:2] - scene.layout.origin_world[:2])
        radiance = bg.light_power * math.pi / F
        d["light"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(_frame_matrix([c[0], c[1], bg.ground_z_m + H],
                                                           [s, 0, 0], [0, -s, 0], [0, 0, -1])),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": radiance}},
        }
        if bg.ambient > 0:
            d["ambient"] = {"type": "constant", "radiance": {"type": "rgb", "value": bg.ambient}}
    return d


def _irradiance_factor(height: float, half_size: float, offset_xy) -> float:
    """Irradiance at a point of a horizontal plane from a horizontal square emitter of unit
    radiance, ``height`` above it, centred at ``offset_xy``: the integral of cos cos' / r^2."""
    n = 200
    g = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    x, y = np.meshgrid(offset_xy[0] + half_size * g, offset_xy[1] + half_size * g)
    r2 = x * x + y * y + height * height
    dA = (2.0 * half_size / n) ** 2
    return float(np.sum(height * height / (r2 * r2)) * dA)


@dataclass
class MitsubaRenderer:
    """A loaded Mitsuba scene whose camera is moved per frame (no reload).

    With a JIT variant (llvm/cuda) and ``freeze=True`` the render call is wrapped in
    ``drjit.freeze``: its kernels are recorded on the first frame and replayed afterwards with the
    new camera, which skips re-tracing the integrator in Python every frame (same images).
    """

    scene: Scene
    quality: str = DEFAULT_QUALITY
    spp: int | None = None
    shape_index: bool = False
    freeze: bool = True

    def __post_init__(self):
        import mitsuba as mi

        self._mi = mi
        self.spp = int(self.spp or QUALITIES.get(self.quality, {}).get("spp", 4))
        self.mi_scene = mi.load_dict(scene_dict(self.scene, self.quality, spp=self.spp,
                                                shape_index=self.shape_index))
        self.params = mi.traverse(self.mi_scene)
        self._key = f"{SENSOR_ID}.to_world"
        if self._key not in self.params:
            raise RenderError(f"the Mitsuba scene has no parameter {self._key!r}")
        self._frozen = None
        if self.freeze and not mi.variant().startswith("scalar"):
            import drjit as dr

            @dr.freeze
            def _render(scene, seed, spp):
                return mi.render(scene, seed=seed, spp=spp)

            self._frozen = _render

    def set_camera(self, R_world_cam, C_world) -> None:
        self.params[self._key] = self._mi.Transform4f(mitsuba_to_world(R_world_cam, C_world))
        self.params.update()

    def render(self, R_world_cam, C_world, *, seed: int = 0, spp: int | None = None) -> np.ndarray:
        """Linear image (H, W, C) float32 from the given camera pose: RGB, plus the shape index
        as a 4th channel when ``shape_index`` is on."""
        self.set_camera(R_world_cam, C_world)
        spp = int(spp or self.spp)
        if self._frozen is not None:
            img = self._frozen(self.mi_scene, self._mi.UInt32(int(seed)), spp)
        else:
            img = self._mi.render(self.mi_scene, seed=int(seed), spp=spp)
        return np.array(img, dtype=np.float32, copy=True)
