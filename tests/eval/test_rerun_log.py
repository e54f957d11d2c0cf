"""``p3p log`` / ``p3p view``: the rerun recording of a rendered crossing, read back with rerun's
own reader, holds the scene's entity paths and the values of the dataset and the estimates."""

import json
import shutil
import sys
import tomllib

import numpy as np
import pyarrow as pa
import pytest

import render
import scenes
from detect import detect_sequence
from eval import rerun_log
from eval.cli import main
from eval.errors import EvalError
from eval.tracking import track_sequence

METHODS = ["rieck", "rieck-basic"]
LOST_FRAME = 3     # its detections are made unusable, so every method loses it


def tiny_crossing() -> dict:
    """The paper's layout at 320 x 240, crossing the cylinder from 0.97 R to 1.03 R."""
    d = tomllib.loads((scenes.PRESET_DIR / "paper-crossing.toml").read_text())
    d["camera"] = {"width": 320, "height": 240, "fov_x_deg": 70.0}
    d["look"] = {"min_tag_px": 2.0, "margin_px": 1.0}
    d["trajectory"][0].update(rho_from_R=0.97, rho_to_R=1.03, back=False, speed_R=0.01)
    return d


def drop_a_tag(dataset, index: int, tag_id: str = "2") -> None:
    """Rewrite detections.jsonl as p3p detect would had it missed ``tag_id`` in frame ``index``."""
    path = dataset / "detections.jsonl"
    rows = [json.loads(s) for s in path.read_text().splitlines() if s.strip()]
    for r in rows:
        if r["index"] == index:
            r["tags"].pop(tag_id, None)
            r["missing_ids"] = sorted(set(r["missing_ids"]) | {int(tag_id)})
            r["usable"] = False
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("rerun") / "seq"
    render.render_sequence(scenes.load(tiny_crossing()), out, frames=8, progress=False)
    detect_sequence(out, progress=False)
    drop_a_tag(out, LOST_FRAME)
    track_sequence(out, METHODS, init="gt", progress=False)
    return out


@pytest.fixture(scope="module")
def rrd(dataset):
    path = rerun_log.log_sequence(dataset, progress=False)
    assert path == dataset / "run.rrd"
    return path


def lines(path):
    return [json.loads(s) for s in path.read_text().splitlines() if s.strip()]


def read_entity(rrd_path, entity: str, component: str) -> dict:
    """{frame: value} of a temporal component (value None where a row lacks it), or
    {None: value} for a static one, read with rerun.chunk.RrdReader."""
    from rerun.chunk import RrdReader

    values = {}
    for chunk in RrdReader(rrd_path).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        col = batch.column(component).to_pylist()
        frames = [None] * len(col) if chunk.is_static else batch.column("frame").to_pylist()
        for f, v in zip(frames, col):
            if v is not None or f not in values:
                values[f] = v
    return values


def entity_paths(rrd_path) -> set[str]:
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(rrd_path).stream()}


def test_the_recording_lays_out_the_scene_in_entity_paths(rrd):
    expected = {
        "/world", "/world/tags/0", "/world/tags/1", "/world/tags/2", "/world/tags/0/centre",
        "/world/cylinder", "/world/camera/gt", "/world/camera/gt/image",
        "/world/camera/gt/image/detections/centres", "/world/camera/gt/image/detections/corners",
        "/world/camera/gt/image/groundtruth/centres", "/world/camera/gt/image/groundtruth/corners",
        "/world/trajectory/gt", "/plots/cylinder_distance",
    }
    for m in METHODS:
        expected |= {f"/world/methods/{m}/camera", f"/world/methods/{m}/camera/frustum",
                     f"/world/methods/{m}/trajectory", f"/plots/error/{m}",
                     f"/plots/rotation_error/{m}", f"/plots/locked/{m}"}
    assert expected <= entity_paths(rrd)


def test_the_ground_truth_camera_is_frames_pose_at_every_frame(rrd, dataset):
    truth = lines(dataset / "frames.jsonl")
    translation = read_entity(rrd, "/world/camera/gt", "Transform3D:translation")
    rotation = read_entity(rrd, "/world/camera/gt", "Transform3D:mat3x3")
    assert sorted(translation) == [f["index"] for f in truth]
    for f in truth:
        np.testing.assert_allclose(translation[f["index"]][0], f["C_world"], atol=1e-6)
        # rerun stores 3x3 matrices column-major
        R = np.reshape(rotation[f["index"]][0], (3, 3)).T
        np.testing.assert_allclose(R, f["R_world_cam"], atol=1e-6)


def test_both_timelines_follow_the_frames(rrd, dataset):
    from rerun.chunk import RrdReader

    truth = {f["index"]: f["timestamp"] for f in lines(dataset / "frames.jsonl")}
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/world/camera/gt" and not chunk.is_static:
            batch = chunk.to_record_batch()
            frames = batch.column("frame").to_pylist()
            ns = batch.column("time").cast(pa.int64()).to_pylist()
            for f, t in zip(frames, ns):
                assert t / 1e9 == pytest.approx(truth[f], abs=1e-9)


def test_the_error_series_are_the_distances_between_estimate_and_truth(rrd, dataset):
    truth = {f["index"]: np.array(f["C_world"]) for f in lines(dataset / "frames.jsonl")}
    for m in METHODS:
        est = lines(dataset / "estimates" / f"{m}.jsonl")
        series = read_entity(rrd, f"/plots/error/{m}", "Scalars:scalars")
        with_pose = {r["index"]: r for r in est if r["C_world"] is not None}
        assert set(series) == set(with_pose)
        assert LOST_FRAME not in series
        for i, r in with_pose.items():
            assert series[i][0] == pytest.approx(np.linalg.norm(np.subtract(r["C_world"],
                                                                              truth[i])))


def test_the_locked_series_is_the_tracker_state(rrd, dataset):
    for m in METHODS:
        est = lines(dataset / "estimates" / f"{m}.jsonl")
        series = read_entity(rrd, f"/plots/locked/{m}", "Scalars:scalars")
        assert {i: v[0] for i, v in series.items()} == {
            r["index"]: float(r["state"] == "locked") for r in est}


def test_the_cylinder_distance_series_is_the_ground_truth(rrd, dataset):
    series = read_entity(rrd, "/plots/cylinder_distance", "Scalars:scalars")
    for f in lines(dataset / "frames.jsonl"):
        assert series[f["index"]][0] == pytest.approx(f["cylinder_distance"])


def test_a_method_camera_follows_its_estimates_and_is_cleared_when_lost(rrd, dataset):
    for m in METHODS:
        est = {r["index"]: r for r in lines(dataset / "estimates" / f"{m}.jsonl")}
        assert est[LOST_FRAME]["state"] == "lost"
        path = f"/world/methods/{m}/camera"
        translation = read_entity(rrd, path, "Transform3D:translation")
        cleared = read_entity(rrd, path, "Clear:is_recursive")
        assert {i for i, v in translation.items() if v is not None} == {
            i for i, r in est.items() if r["C_world"] is not None}
        assert {i for i, v in cleared.items() if v is not None} == {
            i for i, r in est.items() if r["C_world"] is None}
        for i, v in translation.items():
            if v is not None:
                np.testing.assert_allclose(v[0], est[i]["C_world"], atol=1e-6)


def test_the_trajectories_grow_frame_by_frame_and_break_where_lost(rrd, dataset):
    truth = lines(dataset / "frames.jsonl")
    gt = read_entity(rrd, "/world/trajectory/gt", "LineStrips3D:strips")
    last = truth[-1]["index"]
    np.testing.assert_allclose(np.concatenate(gt[last]), [f["C_world"] for f in truth],
                               atol=1e-6)
    est = read_entity(rrd, "/world/methods/rieck/trajectory", "LineStrips3D:strips")
    assert len(est[last]) == 2      # before and after the lost frame


def test_projecting_a_tag_through_the_logged_camera_lands_on_its_logged_image_point(rrd, dataset):
    """The pinhole, the pose and the 2D overlays agree (both in rerun's pixel convention)."""
    tags = {str(t["id"]): np.array(t["center_world"])
            for t in json.loads((dataset / "tags.json").read_text())["tags"]}
    K = np.reshape(read_entity(rrd, "/world/camera/gt/image",
                               "Pinhole:image_from_camera")[None][0], (3, 3)).T
    C = read_entity(rrd, "/world/camera/gt", "Transform3D:translation")
    R = read_entity(rrd, "/world/camera/gt", "Transform3D:mat3x3")
    points = read_entity(rrd, "/world/camera/gt/image/groundtruth/centres", "Points2D:positions")
    labels = read_entity(rrd, "/world/camera/gt/image/groundtruth/centres", "Points2D:labels")
    for i in points:
        R_wc = np.reshape(R[i][0], (3, 3)).T
        for label, uv in zip(labels[i], points[i]):
            X_cam = R_wc.T @ (tags[label] - np.array(C[i][0]))
            np.testing.assert_allclose((K @ X_cam)[:2] / X_cam[2], uv, atol=1e-3)


def test_detected_centres_are_shifted_half_a_pixel_into_rerun_convention(rrd, dataset):
    dets = {d["index"]: d for d in lines(dataset / "detections.jsonl")}
    points = read_entity(rrd, "/world/camera/gt/image/detections/centres", "Points2D:positions")
    labels = read_entity(rrd, "/world/camera/gt/image/detections/centres", "Points2D:labels")
    assert set(points) == set(dets)
    for i, d in dets.items():
        assert sorted(labels[i] or []) == sorted(d["tags"])
        for label, uv in zip(labels[i] or [], points[i] or []):
            np.testing.assert_allclose(uv, np.add(d["tags"][label]["center_px"], 0.5),
                                       atol=1e-4)


def test_the_recording_carries_a_blueprint_with_the_views(rrd):
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    (bp,) = reader.blueprints()
    views = set()
    for chunk in reader.stream(store=bp):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            views.add((batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                       batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]))
    assert {("3D", "/world"), ("2D", "/world/camera/gt/image"), ("TimeSeries", "/plots/error"),
            ("TimeSeries", "/plots/cylinder_distance"), ("TimeSeries", "/plots/locked")} <= views


def test_the_cylinder_wireframe_lies_on_the_cylinder():
    c, a, radius = np.array([0.5, -0.2, 0.1]), np.array([0.0, 0.6, 0.8]), 1.3
    strips = rerun_log.cylinder_wireframe(c, a, radius, -1.0, 2.0)
    assert len(strips) == rerun_log.CYLINDER_CIRCLES + rerun_log.CYLINDER_LINES
    p = np.concatenate(strips) - c
    along = p @ a
    assert np.allclose(np.linalg.norm(p - along[:, None] * a, axis=1), radius)
    assert along.min() == pytest.approx(-1.0) and along.max() == pytest.approx(2.0)


def test_a_rendered_folder_alone_is_logged_without_methods(dataset, tmp_path):
    d = tmp_path / "render_only"
    shutil.copytree(dataset, d, ignore=shutil.ignore_patterns("estimates", "detections.jsonl",
                                                              "run.rrd"))
    paths = entity_paths(rerun_log.log_sequence(d, progress=False))
    assert "/world/camera/gt/image" in paths
    assert not any(p.startswith(("/world/methods", "/plots/error")) for p in paths)


def test_method_names_that_are_not_plain_path_parts_are_escaped(dataset, tmp_path):
    import rerun as rr

    d = tmp_path / "ds"
    shutil.copytree(dataset, d, ignore=shutil.ignore_patterns("run.rrd"))
    shutil.copy(d / "estimates" / "rieck.jsonl", d / "estimates" / "grunert+cv.jsonl")
    paths = entity_paths(rerun_log.log_sequence(d, methods=["grunert+cv"], progress=False))
    part = rr.escape_entity_path_part("grunert+cv")
    assert {f"/world/methods/{part}/camera", f"/plots/error/{part}"} <= paths


def test_an_unknown_method_names_the_command_that_writes_it(dataset, tmp_path):
    with pytest.raises(EvalError, match="p3p track"):
        rerun_log.log_sequence(dataset, tmp_path / "x.rrd", ["grunert"], progress=False)
    assert not list(tmp_path.iterdir())


def test_p3p_log_writes_where_asked_and_says_so(dataset, tmp_path, capsys):
    out = tmp_path / "sub" / "crossing.rrd"
    assert main(["log", str(dataset), "--out", str(out), "--methods", "rieck",
                 "--no-progress"]) == 0
    assert str(out) in capsys.readouterr().out
    paths = entity_paths(out)
    assert "/world/methods/rieck/camera" in paths
    assert "/world/methods/rieck-basic/camera" not in paths


def test_p3p_log_on_a_missing_folder_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["log", str(tmp_path / "nowhere"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err


def test_p3p_view_without_a_display_says_so_and_opens_nothing(rrd, dataset, monkeypatch,
                                                              capsys):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(rerun_log, "viewer_command", lambda rrd: pytest.fail("viewer started"))
    assert main(["view", str(dataset)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no display" in err


def test_p3p_view_without_a_recording_names_p3p_log(tmp_path, capsys):
    assert main(["view", str(tmp_path)]) == 2
    assert "p3p log" in capsys.readouterr().err


def test_p3p_view_opens_the_recording_in_the_viewer(rrd, dataset, monkeypatch):
    opened = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rerun_log, "viewer_command",
                        lambda path: opened.append(path) or [sys.executable, "-c", "pass"])
    assert main(["view", str(dataset)]) == 0
    assert opened == [rrd]


def test_the_viewer_is_the_one_shipped_with_rerun_sdk(tmp_path):
    cmd = rerun_log.viewer_command(tmp_path)
    assert cmd[:3] == [sys.executable, "-m", "rerun"] and cmd[-1] == str(tmp_path)
