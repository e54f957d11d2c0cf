"""Scenes: presets, user files, the paper's layout, trajectories, and errors that name the field."""

import copy
import math
import tomllib

import numpy as np
import pytest

import scenes
from scenes import SceneError
from scenes.geometry import matrix_from_quaternion_xyzw, quaternion_xyzw_from_matrix
from track import DangerCylinder


def preset_dict(name):
    return tomllib.loads((scenes.PRESET_DIR / f"{name}.toml").read_text())


@pytest.mark.parametrize("name", scenes.presets())
def test_every_preset_loads_and_keeps_all_three_tags_in_view(name):
    s = scenes.load(name)
    assert len(s.trajectory) >= 100
    cam = s.camera
    for R, C in zip(s.trajectory.R_world_cam, s.trajectory.C_world):
        for tag in s.tags:
            uv, z = cam.project(np.vstack([tag.center_world, tag.corners_world]), R, C)
            assert np.all(z > 0) and np.all(cam.in_image(uv, 4.0))
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0


def test_the_issue_names_these_presets():
    names = set(scenes.presets())
    assert {"default", "paper-crossing", "equilateral-crossing", "obtuse-crossing"} <= names


def test_paper_layout_puts_the_tags_at_rieck_section_5_3_angles():
    s = scenes.load("paper-crossing")
    t = np.array([4.3, -4.0, -0.3])
    phi = 2 * np.arctan(t)
    assert np.allclose(phi, [2.684, -2.652, -0.583], atol=1e-3)  # as printed in section 5.3
    P = s.control_points_world
    assert np.allclose(P, np.c_[np.cos(phi), np.sin(phi), np.zeros(3)] * s.radius_m, atol=1e-12)
    cyl = s.cylinder
    assert math.isclose(cyl.radius, s.radius_m, rel_tol=1e-12)
    assert abs(sum(cyl.canonical.t)) < 1e-9
    assert [tg.control_point for tg in s.tags] == [1, 2, 3]


def test_default_preset_crosses_the_cylinder_both_ways_then_grazes_it():
    s = scenes.load("default")
    assert (s.camera.width, s.camera.height) == (640, 480)
    assert 250 <= len(s.trajectory) <= 350
    d = s.cylinder.signed_distance(s.trajectory.C_world) / s.radius_m
    radial = d[s.trajectory.segment == 0]
    off = radial[np.abs(radial) > 1e-12]
    assert np.count_nonzero(np.diff(np.sign(off))) == 2  # in, then out again
    assert radial[0] > 0 and radial[len(radial) // 2] < 0
    assert np.count_nonzero(np.abs(radial) < 1e-12) == 2  # and a frame exactly on it each way
    graze = d[s.trajectory.segment == 1]
    assert abs(graze.min()) < 1e-3 and np.all(graze > -1e-9)


def test_obtuse_and_equilateral_layouts_are_what_they_say():
    P = scenes.load("obtuse-crossing").control_points_world
    a = [np.degrees(np.arccos(np.dot(P[j - 1] - P[j], P[j - 2] - P[j])
                              / np.linalg.norm(P[j - 1] - P[j]) / np.linalg.norm(P[j - 2] - P[j])))
         for j in range(3)]
    assert max(a) > 100
    P = scenes.load("equilateral-crossing").control_points_world
    sides = np.linalg.norm(P - np.roll(P, 1, axis=0), axis=1)
    assert np.allclose(sides, sides[0])


def test_speed_is_at_most_speed_R_per_frame_and_heights_stay_positive():
    for name in scenes.presets():
        s = scenes.load(name)
        steps = np.linalg.norm(np.diff(s.trajectory.C_world, axis=0), axis=1) / s.radius_m
        assert steps.max() <= 0.1 + 1e-9, name  # random moves <= 0.1 R; others 0.01 R
        h = s.cylinder.height(s.trajectory.C_world)
        assert np.all(np.abs(h) > 0.5 * s.radius_m), name


def test_radial_segment_speed_is_the_requested_one():
    s = scenes.load("paper-crossing")
    steps = np.linalg.norm(np.diff(s.trajectory.C_world, axis=0), axis=1) / s.radius_m
    assert np.allclose(steps, 0.01, atol=1e-9)


def test_random_moves_stay_within_the_band_and_are_reproducible():
    a, b = scenes.load("paper-random"), scenes.load("paper-random")
    assert np.array_equal(a.trajectory.C_world, b.trajectory.C_world)
    d = a.cylinder.signed_distance(a.trajectory.C_world) / a.radius_m
    assert np.all(np.abs(d) <= 0.04 + 1e-12)
    other = preset_dict("paper-random")
    other["seed"] = 123
    c = scenes.load(other)
    assert not np.allclose(c.trajectory.C_world, a.trajectory.C_world)


def test_look_at_jitter_is_seeded():
    d = preset_dict("paper-crossing")
    d["look"] = {"jitter_deg": 0.5}
    a, b = scenes.load(d), scenes.load(copy.deepcopy(d))
    assert np.array_equal(a.trajectory.R_world_cam, b.trajectory.R_world_cam)
    plain = scenes.load("paper-crossing")
    assert not np.allclose(a.trajectory.R_world_cam, plain.trajectory.R_world_cam)


def test_a_users_toml_file_loads_like_a_preset(tmp_path):
    text = (scenes.PRESET_DIR / "paper-crossing.toml").read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text)
    a, b = scenes.load(path), scenes.load("paper-crossing")
    assert np.array_equal(a.trajectory.C_world, b.trajectory.C_world)
    assert a.source == str(path)


def test_tilted_layout_tags_lie_in_the_tilted_plane_and_face_the_camera():
    s = scenes.load("tilted-crossing")
    n = s.tags[0].normal_world
    assert math.isclose(math.degrees(math.acos(n[2])), 30.0, abs_tol=1e-9)
    for tag in s.tags:
        assert np.allclose(tag.normal_world, n)
        assert np.allclose((tag.corners_world - tag.center_world) @ n, 0, atol=1e-12)
    assert np.allclose(np.abs(s.cylinder.axis_world), np.abs(n))
    C = s.trajectory.C_world
    assert np.all((C - s.tags[0].center_world) @ n > 0)


def test_tag_corners_are_in_libapriltag_order():
    tag = scenes.load("paper-crossing").tags[0]
    local = (tag.corners_world - tag.center_world) @ tag.R_world_tag / (tag.size_m / 2)
    assert np.allclose(local[:, :2], [[-1, -1], [1, -1], [1, 1], [-1, 1]])
    assert math.isclose(tag.printed_size_m, tag.size_m * 10 / 8)


def test_quaternions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.normal(size=4)
        R = matrix_from_quaternion_xyzw(q)
        q2 = quaternion_xyzw_from_matrix(R)
        assert np.allclose(matrix_from_quaternion_xyzw(q2), R, atol=1e-12)
        assert q2[3] >= 0


def test_frame_selection_spreads_frames_and_keeps_the_ends():
    s = scenes.load("paper-crossing")
    idx = s.frame_indices(5)
    assert idx[0] == 0 and idx[-1] == len(s.trajectory) - 1 and len(idx) == 5
    assert len(s.frame_indices(None)) == len(s.trajectory)


def _set(d, path, value):
    keys = path.split(".")
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d.setdefault(k, {})
    if value is _DELETE:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value


_DELETE = object()

BAD = [
    ("colour", "blue", "colour: unknown key"),
    ("layout.radius", 2.0, "layout.radius: unknown key"),
    ("layout", _DELETE, "layout: is missing"),
    ("trajectory", _DELETE, "trajectory: is missing"),
    ("trajectory.0.speed", 0.1, "trajectory[0].speed: unknown key"),
    ("trajectory.0.kind", "zigzag", "trajectory[0].kind"),
    ("trajectory.0.speed_R", -0.01, "trajectory[0].speed_R"),
    ("trajectory.0.height_R", -1.0, "trajectory[0].height_R"),
    ("tags.size_m", -0.2, "tags.size_m"),
    ("tags.size_m", 0.9, "tags.size_m"),  # tags would overlap
    ("tags.ids", [1, 1, 2], "tags.ids"),
    ("tags.family", "tag99h1", "tags.family"),
    ("layout.radius_m", 0.0, "layout.radius_m"),
    ("layout.t", [0.0, 0.0, 1.0], "layout.t"),  # two tags at the same place
    ("layout.t", "4.3", "layout.t"),
    ("camera.width", -640, "camera.width"),
    ("camera.fov_x_deg", 20.0, "out of view"),
    ("camera.K", [[500, 0, 319.5], [0, 510, 239.5], [0, 0, 1]], "camera.K"),
    ("camera.K", [[500, 0, 700], [0, 500, 239.5], [0, 0, 1]], "camera.K"),
    ("sensor.shutter", 1.5, "sensor.shutter"),
    ("look.target", "centre", "look.target"),
    ("camera.distortion", {"k9": 0.1}, "camera.distortion.k9: unknown key in camera.distortion; "
                                       "known keys are: k1, k2, k3, p1, p2"),
    ("trajectory.0.kind", _DELETE, "trajectory[0].kind: is missing: one of radial, graze, orbit, "
                                   "helix, random, line"),
    ("layout.t", [1.0, 2.0], "layout.t: = [1.0, 2.0] is not a list of 3 finite numbers"),
    ("sensor.blur_subframes", 0, "sensor.blur_subframes: = 0 is impossible: must be >= 1"),
    ("background.ground_albedo", [0.2, 1.5], "background.ground_albedo: = [0.2, 1.5] is "
                                             "impossible: albedos lie in [0, 1]"),
]


@pytest.mark.parametrize("path,value,expect", BAD)
def test_bad_scenes_give_errors_that_name_the_field(path, value, expect):
    d = preset_dict("paper-crossing")
    if path.startswith("camera.K"):
        d["camera"].pop("fov_x_deg")
    _set(d, path, value)
    with pytest.raises(SceneError) as err:
        scenes.load(d)
    assert expect in str(err.value)


def test_collinear_control_points_are_refused_naming_the_field():
    d = preset_dict("paper-crossing")
    d["layout"] = {"kind": "points", "points_m": [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}
    with pytest.raises(SceneError, match=r"layout\.points_m.*collinear"):
        scenes.load(d)


def test_unknown_preset_lists_the_presets():
    with pytest.raises(SceneError, match="paper-crossing"):
        scenes.load("no-such-preset")


def test_tags_too_small_in_the_image_are_refused():
    d = preset_dict("paper-crossing")
    d["tags"]["size_m"] = 0.05
    with pytest.raises(SceneError, match="min_tag_px"):
        scenes.load(d)


def test_points_layout_matches_the_danger_cylinder():
    P = [[0.3, 0.1, 0.0], [-0.8, 0.5, 0.0], [-0.2, -0.9, 0.0]]
    d = preset_dict("paper-crossing")
    d["layout"] = {"kind": "points", "points_m": P}
    d["tags"]["size_m"] = 0.15
    d["trajectory"][0]["theta_deg"] = 200.0
    s = scenes.load(d)
    cyl = DangerCylinder(np.array(P))
    assert np.allclose(s.layout.origin_world, cyl.center_world)
    assert math.isclose(s.radius_m, cyl.radius)
    d_frame = s.cylinder.signed_distance(s.trajectory.C_world) / s.radius_m
    assert math.isclose(d_frame.min(), -0.4, abs_tol=1e-9)


def test_segments_through_a_box_are_caught_and_others_are_not():
    from scenes.model import segment_hits_box

    c, h = np.array([0.0, 0.0, 0.5]), np.array([0.5, 0.5, 0.5])
    A = np.array([[-2.0, 0, 0.5], [-2.0, 0, 2.0], [-2.0, 0, 0.5], [0.0, 0, 0.5]])
    B = np.array([[2.0, 0, 0.5], [2.0, 0, 2.0], [-1.0, 0, 0.5], [3.0, 3, 3.0]])
    assert segment_hits_box(A, B, c, h).tolist() == [True, False, False, True]


def test_a_camera_that_sees_a_tag_behind_a_prop_is_refused():
    d = preset_dict("paper-crossing")
    s0 = scenes.load(d)
    center, half = s0.background.props[0]
    # from beyond the prop, looking at the tags: find a radial line through it
    theta = math.degrees(math.atan2(center[1], center[0]))
    d["trajectory"] = [{"kind": "line", "from_R": [0, 0, 0.05], "to_R": [0, 0, 0.05]}]
    d["camera"]["fov_x_deg"] = 150.0
    d["look"] = {"min_tag_px": 0.0}
    rho = np.hypot(center[0], center[1]) / s0.radius_m + 0.6
    d["trajectory"][0]["from_R"] = [rho * math.cos(math.radians(theta)),
                                    rho * math.sin(math.radians(theta)), 0.12]
    d["trajectory"][0]["to_R"] = d["trajectory"][0]["from_R"]
    with pytest.raises(SceneError, match="prop"):
        scenes.load(d)


@pytest.mark.parametrize("name", scenes.presets())
def test_the_scene_as_loaded_reloads_to_the_same_scene(name):
    # metadata.json stores Scene.config: loading it again must give the same sequence
    a = scenes.load(name)
    b = scenes.load(copy.deepcopy(a.config))
    assert np.array_equal(a.trajectory.C_world, b.trajectory.C_world)
    assert np.array_equal(a.trajectory.R_world_cam, b.trajectory.R_world_cam)
    assert np.array_equal(a.control_points_world, b.control_points_world)
    assert b.config == a.config


def test_a_name_is_a_preset_unless_it_looks_like_a_path(tmp_path, monkeypatch):
    """A folder or file named like a preset in the working directory does not hide it; a path
    is a name ending in .toml or holding a separator; a folder given as a scene is an error."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "default").mkdir()
    assert scenes.load("default").name == scenes.load(scenes.PRESET_DIR / "default.toml").name
    with pytest.raises(SceneError, match="is a folder; give a preset name or a .toml file"):
        scenes.load("./default")
    (tmp_path / "paper-orbit").write_text("not toml at all [")
    assert scenes.load("paper-orbit").name == "paper-orbit"
    with pytest.raises(SceneError, match="no preset named 'mine'"):
        scenes.load("mine")
    (tmp_path / "bad.toml").write_bytes(b"\xff\xfe\x00 binary")
    with pytest.raises(SceneError, match="cannot be read as UTF-8 text"):
        scenes.load("bad.toml")


def test_p3p_render_given_a_folder_as_the_scene_is_a_one_line_error(tmp_path, monkeypatch,
                                                                      capsys):
    from eval.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "default").mkdir()
    assert main(["render", "--scene", "./default", "--out", "out"]) == 2
    err = capsys.readouterr().err
    assert "is a folder" in err and len(err.strip().splitlines()) == 1
