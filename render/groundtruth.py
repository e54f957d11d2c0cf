"""Exact ground truth per frame, and the dataset's JSON and TUM records.

Field names are a contract with ``detect/`` and ``eval/``, stated by the models of
:mod:`render.schema` (see the dataset section of the README in ``render/``): poses
camera-to-world (``R_world_cam``, ``C_world``), pixels in OpenCV's convention (pixel (0, 0)'s
centre at (0, 0)), corners in libapriltag's order.
"""

from __future__ import annotations

import numpy as np

from scenes import Scene
from scenes.geometry import quaternion_xyzw_from_matrix

from .schema import CameraFile, FrameRecord, TagsFile


def camera_record(scene: Scene) -> dict:
    """``camera.json`` (:class:`render.schema.CameraFile`)."""
    cam = scene.camera
    dist = None
    if cam.distortion:
        dist = {"model": "opencv", **{k: float(v) for k, v in cam.distortion.items()},
                "coefficients": cam.dist_coeffs.tolist()}
    return CameraFile(
        width=cam.width, height=cam.height, K=cam.K.tolist(), distortion=dist,
        pixel_center="integer", fov_x_deg=cam.fov_x_deg,
        convention="OpenCV: x right, y down, z forward; pixel (0, 0)'s centre at (0, 0)").record()


def tags_record(scene: Scene) -> dict:
    """``tags.json`` (:class:`render.schema.TagsFile`)."""
    return TagsFile(
        corner_order="libapriltag lb-rb-rt-lt: bottom-left, bottom-right, top-right, top-left "
                     "of the upright tag (tag frame (-1,-1), (1,-1), (1,1), (-1,1) x size/2); "
                     "corners of the black square",
        radius_m=scene.radius_m,
        cylinder={"center_world": scene.cylinder.center_world.tolist(),
                  "axis_world": scene.cylinder.axis_world.tolist(),
                  "radius": scene.cylinder.radius},
        tags=[{"id": t.id, "family": t.family, "size": t.size_m,
               "control_point": t.control_point, "center_world": t.center_world.tolist(),
               "corners_world": t.corners_world.tolist(), "normal_world": t.normal_world.tolist(),
               "printed_size": t.printed_size_m}
              for t in scene.tags]).record()


def tag_projections(scene: Scene, R_world_cam, C_world) -> dict:
    """Per tag id: exact projected centre and corners (distortion included) and visibility.

    A tag is visible when the camera is on its face side, all its corners and its centre are in
    front of the camera, inside the image, and not hidden by a prop.
    """
    cam = scene.camera
    out = {}
    for tag in scene.tags:
        pts = np.vstack([tag.center_world, tag.corners_world])
        uv, z = cam.project(pts, R_world_cam, C_world)
        visible = bool(
            (np.asarray(C_world) - tag.center_world) @ tag.normal_world > 0
            and np.all(z > 0) and np.all(cam.in_image(uv))
            and not np.any(scene.occluded(C_world, pts)))
        out[str(tag.id)] = {"center_px": uv[0].tolist(), "corners_px": uv[1:].tolist(),
                            "visible": visible}
    return out


def frame_record(scene: Scene, position: int, frame: int, image: str) -> dict:
    """One line of ``frames.jsonl`` (:class:`render.schema.FrameRecord`) for trajectory frame
    ``frame``, written as image ``position``."""
    tr = scene.trajectory
    R, C = tr.R_world_cam[frame], tr.C_world[frame]
    d = float(scene.cylinder.signed_distance(C))
    seg = int(tr.segment[frame])
    return FrameRecord(
        index=position,
        timestamp=float(tr.timestamps[frame]),
        R_world_cam=R.tolist(),
        C_world=C.tolist(),
        tags=tag_projections(scene, R, C),
        cylinder_distance=d,
        cylinder_distance_R=d / scene.radius_m,
        trajectory_frame=frame,
        segment=scene.segments[seg]["name"] if seg >= 0 else "transit",
        image=image).record()


def tum_line(timestamp: float, R_world_cam, C_world) -> str:
    """``timestamp tx ty tz qx qy qz qw`` (camera-to-world), exactly 8 columns."""
    q = quaternion_xyzw_from_matrix(R_world_cam)
    vals = [timestamp, *np.asarray(C_world, float), *q]
    return " ".join(f"{v:.9f}" for v in vals)
