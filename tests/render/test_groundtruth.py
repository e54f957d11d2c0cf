"""The projected ground truth matches the rendered image.

Two independent measurements:
- the tags' own pixels, from an ``aov`` pass with the shape index at 64 samples per pixel on a
  fixed grid: each tag's coverage-weighted centroid must match the centroid of its exactly
  projected outline (a perspective image of a square's centre is not its area centroid, so the
  area centroid is compared with the area centroid, and the projected centre with the
  homography centre below);
- libapriltag's homography centre and corners on the rendered 8-bit image must match the
  projected centre and corners.
"""

import numpy as np
import pytest

import scenes
from render.groundtruth import frame_record, tag_projections, tum_line
from render.mitsuba_scene import MitsubaRenderer
from render.sensor import to_gray_uint8
from scenes.geometry import matrix_from_quaternion_xyzw

from .conftest import closeup_scene_dict, detect_tags


def polygon_centroid_and_area(P):
    x, y = P[:, 0], P[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    A = cross.sum() / 2
    return np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * A), abs(A)


def diagonal_intersection(c):
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    cross = lambda a, b: a[0] * b[1] - a[1] * b[0]  # noqa: E731
    t = cross(q - p, s) / cross(r, s)
    return p + t * r


def closeup_with_principal_point(dx, dy):
    d = closeup_scene_dict()
    W, H, fov = d["camera"]["width"], d["camera"]["height"], d["camera"].pop("fov_x_deg")
    f = (W / 2) / np.tan(np.radians(fov) / 2)
    d["camera"]["K"] = [[f, 0, W / 2 - 0.5 + dx], [0, f, H / 2 - 0.5 + dy], [0, 0, 1]]
    d["look"] = {"margin_px": 1.0}
    return scenes.load(d)


@pytest.mark.parametrize("dx,dy", [(0.0, 0.0), (9.0, -6.0)], ids=["centred", "off-centre"])
def test_rendered_tag_pixels_sit_exactly_where_the_tags_project(llvm_variant, dx, dy):
    s = closeup_with_principal_point(dx, dy)
    r = MitsubaRenderer(s, "clean", spp=64, shape_index=True)
    worst, checked = 0.0, 0
    for f in range(len(s.trajectory)):
        R, C = s.trajectory.R_world_cam[f], s.trajectory.C_world[f]
        si = r.render(R, C, seed=f)[..., 3]
        ground = np.median(si[si == np.round(si)])  # most pixels see the ground only
        gt = tag_projections(s, R, C)
        for tag in s.tags:
            g = gt[str(tag.id)]
            assert g["visible"]
            printed = tag.center_world + (tag.corners_world - tag.center_world) * (
                tag.printed_size_m / tag.size_m)
            outline, _ = s.camera.project(printed, R, C)
            if not np.all(s.camera.in_image(outline, 3.0)):
                continue  # the white border runs off the image: its pixels are cut
            checked += 1
            u, v = np.round(g["center_px"]).astype(int)
            k = si[v, u]
            assert k == np.round(k) and k != ground
            lo = np.maximum(np.floor(outline.min(axis=0)).astype(int) - 3, 0)
            hi = np.minimum(np.ceil(outline.max(axis=0)).astype(int) + 4,
                            [s.camera.width, s.camera.height])
            win = si[lo[1]:hi[1], lo[0]:hi[0]]
            cov = np.clip((win - ground) / (k - ground), 0, 1)
            vv, uu = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]]
            centroid = np.array([(cov * uu).sum(), (cov * vv).sum()]) / cov.sum()
            expect, area = polygon_centroid_and_area(outline)
            err = np.linalg.norm(centroid - expect)
            worst = max(worst, err)
            assert err < 0.1, (f, tag.id, centroid, expect)
            assert abs(cov.sum() - area) < 0.01 * area
    print(f"worst area-centroid error {worst:.4f} px over {checked} tag views")
    assert worst < 0.1 and checked >= 15


def test_detector_centres_and_corners_match_the_projected_ground_truth(llvm_variant):
    s = scenes.load("default")
    r = MitsubaRenderer(s, "clean")
    errs, corner_errs = [], []
    for f in s.frame_indices(6):
        R, C = s.trajectory.R_world_cam[f], s.trajectory.C_world[f]
        gray = to_gray_uint8(r.render(R, C, seed=int(f)))
        found = detect_tags(gray)
        gt = tag_projections(s, R, C)
        assert set(found) == {t.id for t in s.tags}
        for tag in s.tags:
            g = gt[str(tag.id)]
            errs.append(np.linalg.norm(found[tag.id]["center"] - g["center_px"]))
            corner_errs.append(np.linalg.norm(found[tag.id]["corners"] - g["corners_px"], axis=1).max())
    errs = np.array(errs)
    assert np.sqrt(np.mean(errs ** 2)) < 0.08 and errs.max() < 0.15
    assert max(corner_errs) < 0.5  # right corner order: a wrong one is off by a tag's width


def test_projected_centre_is_the_intersection_of_the_projected_diagonals():
    s = scenes.load("paper-orbit")
    for f in (0, 100, 200):
        gt = tag_projections(s, s.trajectory.R_world_cam[f], s.trajectory.C_world[f])
        for g in gt.values():
            c = np.array(g["corners_px"])
            assert np.allclose(diagonal_intersection(c), g["center_px"], atol=1e-9)


def test_frame_record_carries_pose_distance_and_projections():
    s = scenes.load("paper-crossing")
    f = 40
    rec = frame_record(s, 3, f, "images/000003.png")
    assert rec["index"] == 3 and rec["trajectory_frame"] == f and rec["image"] == "images/000003.png"
    assert np.isclose(rec["timestamp"], f / s.fps)
    assert np.allclose(rec["C_world"], s.trajectory.C_world[f])
    assert np.isclose(rec["cylinder_distance"], s.cylinder.signed_distance(s.trajectory.C_world[f]))
    R, C = np.array(rec["R_world_cam"]), np.array(rec["C_world"])
    for tag in s.tags:
        t = rec["tags"][str(tag.id)]
        x = R.T @ (tag.center_world - C)
        uv = s.camera.K @ (x / x[2])
        assert np.allclose(t["center_px"], uv[:2], atol=1e-9)
        assert len(t["corners_px"]) == 4 and t["visible"] is True


def test_tum_line_has_eight_columns_and_the_camera_to_world_pose():
    s = scenes.load("paper-crossing")
    R, C = s.trajectory.R_world_cam[7], s.trajectory.C_world[7]
    cols = tum_line(0.25, R, C).split(" ")
    assert len(cols) == 8
    vals = np.array(cols, dtype=float)
    assert np.allclose(vals[1:4], C, atol=1e-9)
    assert np.allclose(matrix_from_quaternion_xyzw(vals[4:]), R, atol=1e-8)


def test_distortion_moves_the_ground_truth_like_opencv():
    import cv2

    d = closeup_scene_dict()
    d["camera"]["distortion"] = {"k1": -0.12, "k2": 0.03, "p1": 0.001, "p2": -0.0005}
    s = scenes.load(d)
    R, C = s.trajectory.R_world_cam[0], s.trajectory.C_world[0]
    pts = np.vstack([t.corners_world for t in s.tags])
    uv, _ = s.camera.project(pts, R, C)
    rvec, _ = cv2.Rodrigues(R.T)
    ref, _ = cv2.projectPoints(pts, rvec, -R.T @ C, s.camera.K, s.camera.dist_coeffs)
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-6)


def test_frozen_and_plain_rendering_give_the_same_images(llvm_variant):
    from .conftest import small_scene_dict

    s = scenes.load(small_scene_dict())
    frozen, plain = MitsubaRenderer(s, "clean"), MitsubaRenderer(s, "clean", freeze=False)
    for f in range(len(s.trajectory)):
        R, C = s.trajectory.R_world_cam[f], s.trajectory.C_world[f]
        assert np.array_equal(frozen.render(R, C, seed=f), plain.render(R, C, seed=f))
    shaded_f, shaded_p = MitsubaRenderer(s, "shaded"), MitsubaRenderer(s, "shaded", freeze=False)
    for f in (0, 3):
        R, C = s.trajectory.R_world_cam[f], s.trajectory.C_world[f]
        assert np.array_equal(shaded_f.render(R, C, seed=f), shaded_p.render(R, C, seed=f))
