"""``p3p log`` / ``p3p view``: the rerun recording of a rendered crossing, read back with rerun's
own reader, holds the scene's entity paths and the values of the dataset and the estimates."""

import json
import shutil
import sys
import tomllib

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

import render
import scenes
from detect import detect_sequence
from eval import rerun_images, rerun_layout, rerun_log, rerun_values, viewer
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
        "/world", "/world/tags", "/world/tags/centres", "/world/legend",
        "/world/cylinder", "/world/camera/gt", "/world/camera/gt/image",
        "/world/camera/gt/image/detections/centres", "/world/camera/gt/image/detections/corners",
        "/world/camera/gt/image/groundtruth/centres", "/world/camera/gt/image/groundtruth/corners",
        "/world/trajectory/gt", "/world/weak_direction", "/plots/cylinder_distance",
        "/plots/band", "/plots/error", "/plots/thresholds", "/plots/rotation_error",
        "/plots/lock", "/events",
    }
    for m in METHODS:
        expected |= {f"/world/methods/{m}/camera", f"/world/methods/{m}/trajectory"}
    expected |= {"/world/methods/rieck/covariance"}     # the filter has a covariance
    assert expected <= entity_paths(rrd)
    assert "/world/methods/rieck-basic/covariance" not in entity_paths(rrd)


def test_every_entity_is_sent_in_one_or_two_chunks_and_the_images_in_pieces(rrd, dataset):
    from rerun.chunk import RrdReader

    counts = {}
    for chunk in RrdReader(rrd).stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + 1
    frames = len(lines(dataset / "frames.jsonl"))
    images = counts.pop("/world/camera/gt/image")
    # + the static pinhole and the static video codec
    assert images <= 2 + -(-frames // rerun_images.IMAGE_CHUNK_FRAMES)
    assert max(counts.values()) <= 2, {p: n for p, n in counts.items() if n > 2}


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


def radius(dataset) -> float:
    return json.loads((dataset / "tags.json").read_text())["cylinder"]["radius"]


def test_the_error_plot_is_log10_of_the_distance_between_estimate_and_truth_in_R(rrd, dataset):
    truth = {f["index"]: np.array(f["C_world"]) for f in lines(dataset / "frames.jsonl")}
    names = read_entity(rrd, "/plots/error", "SeriesLines:names")[None]
    assert names == METHODS
    series = read_entity(rrd, "/plots/error", "Scalars:scalars")
    for j, m in enumerate(METHODS):
        est = {r["index"]: r for r in lines(dataset / "estimates" / f"{m}.jsonl")}
        assert est[LOST_FRAME]["C_world"] is None and np.isnan(series[LOST_FRAME][j])
        for i, r in est.items():
            if r["C_world"] is not None:
                e = np.linalg.norm(np.subtract(r["C_world"], truth[i])) / radius(dataset)
                assert series[i][j] == pytest.approx(np.log10(max(e, rerun_log.ERROR_FLOOR_R)))


def test_the_error_plot_draws_the_0_01_and_0_1_R_lines(rrd):
    levels = read_entity(rrd, "/plots/thresholds", "Scalars:scalars")
    assert all(np.allclose(v, [-2.0, -1.0]) for v in levels.values()) and len(levels) == 2
    assert read_entity(rrd, "/plots/thresholds", "SeriesLines:names")[None] == ["0.01 R", "0.1 R"]


def test_the_lock_plot_puts_each_method_on_its_lane_raised_while_locked(rrd, dataset):
    series = read_entity(rrd, "/plots/lock", "Scalars:scalars")
    for j, m in enumerate(METHODS):
        lane = len(METHODS) - 1 - j
        for r in lines(dataset / "estimates" / f"{m}.jsonl"):
            state = "lost" if r["C_world"] is None else r["state"]
            assert series[r["index"]][j] == pytest.approx(lane + rerun_values.LANE[state])


def read_rows(rrd_path, entity: str, component: str) -> list[tuple[int, object]]:
    """Every (frame, value) row of a temporal component, several per frame where logged so."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(rrd_path).stream():
        if chunk.entity_path == entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                rows += zip(batch.column("frame").to_pylist(),
                            batch.column(component).to_pylist())
    return sorted(rows, key=lambda r: r[0])


def test_the_events_say_each_change_of_a_trackers_event_or_state(rrd, dataset):
    text = [(i, t) for i, v in read_rows(rrd, "/events", "TextLog:text") for t in v]
    for m in METHODS:
        est = lines(dataset / "estimates" / f"{m}.jsonl")
        said = {i: t for i, t in text if t.startswith(f"{m}: ")}
        changes = [r["index"] for k, r in enumerate(est)
                   if k == 0 or (r["event"], r["state"]) != (est[k - 1]["event"],
                                                            est[k - 1]["state"])]
        assert sorted(said) == changes
        assert said[LOST_FRAME].startswith(f"{m}: lost (")
        assert said[0] == f"{m}: {est[0]['event']} ({est[0]['state']})"


def test_the_cylinder_distance_series_is_the_ground_truth_in_R(rrd, dataset):
    series = read_entity(rrd, "/plots/cylinder_distance", "Scalars:scalars")
    for f in lines(dataset / "frames.jsonl"):
        assert series[f["index"]][0] == pytest.approx(f["cylinder_distance"] / radius(dataset))


def test_the_weak_direction_is_drawn_both_ways_only_within_0_05_R(rrd, dataset):
    from track import DangerCylinder
    from track.cosines import weak_direction

    from eval.sequence import read_control_tags

    cyl = DangerCylinder(read_control_tags(dataset).points_world)
    origins = read_entity(rrd, "/world/weak_direction", "Arrows3D:origins")
    vectors = read_entity(rrd, "/world/weak_direction", "Arrows3D:vectors")
    near = 0
    for f in lines(dataset / "frames.jsonl"):
        i = f["index"]
        if abs(f["cylinder_distance"]) / radius(dataset) > rerun_log.NEAR_R:
            assert not vectors.get(i)
            continue
        near += 1
        X = cyl.to_canonical(np.array(f["C_world"]))
        u_can = np.array(weak_direction(*X, cyl.canonical)[:3])
        v = np.array(vectors[i])
        np.testing.assert_allclose(origins[i], [f["C_world"]] * 2, atol=1e-6)
        np.testing.assert_allclose(v[0], -v[1])
        along = cyl.directions_to_canonical(v[0]) / np.linalg.norm(v[0])
        assert abs(along @ u_can) == pytest.approx(1.0, abs=1e-6)
    assert near > 0


def test_a_method_camera_follows_its_estimates_and_is_cleared_when_lost(rrd, dataset):
    for m in METHODS:
        est = {r["index"]: r for r in lines(dataset / "estimates" / f"{m}.jsonl")}
        assert est[LOST_FRAME]["state"] == "lost"
        path = f"/world/methods/{m}/camera"
        translation = read_entity(rrd, path, "Transform3D:translation")
        cleared = read_entity(rrd, path, "Clear:is_recursive")
        frustum = read_entity(rrd, path, "Pinhole:image_from_camera")
        assert set(frustum) == {i for i, v in translation.items() if v is not None}
        assert {i for i, v in translation.items() if v is not None} == {
            i for i, r in est.items() if r["C_world"] is not None}
        assert {i for i, v in cleared.items() if v is not None} == {
            i for i, r in est.items() if r["C_world"] is None}
        for i, v in translation.items():
            if v is not None:
                np.testing.assert_allclose(v[0], est[i]["C_world"], atol=1e-6)


def test_the_trajectories_grow_a_segment_a_frame_and_break_where_lost(rrd, dataset):
    truth = lines(dataset / "frames.jsonl")
    gt = read_entity(rrd, "/world/trajectory/gt", "LineStrips3D:strips")
    for a, b in zip(truth, truth[1:]):
        np.testing.assert_allclose(gt[b["index"]], [[a["C_world"], b["C_world"]]], atol=1e-6)
    assert not gt[truth[0]["index"]]
    est = read_entity(rrd, "/world/methods/rieck/trajectory", "LineStrips3D:strips")
    drawn = {i for i, v in est.items() if v}
    assert LOST_FRAME not in drawn and LOST_FRAME + 1 not in drawn     # broken where lost
    assert {f["index"] for f in truth[1:]} - {LOST_FRAME, LOST_FRAME + 1} == drawn


def test_the_3d_view_shows_the_paths_up_to_the_cursor():
    bp = rerun_layout.blueprint(["rieck"])
    scene = bp.root_container.contents[0].contents[0]
    assert set(scene.visualizer_overrides) == {"/world/trajectory/gt",
                                              "/world/methods/rieck/trajectory"}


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
            ("TimeSeries", "/plots/rotation_error"), ("TimeSeries", "/plots/cylinder_distance"),
            ("TimeSeries", "/plots/lock"), ("TextLog", "/events")} <= views


def test_the_cylinder_wireframe_lies_on_the_cylinder():
    c, a, radius = np.array([0.5, -0.2, 0.1]), np.array([0.0, 0.6, 0.8]), 1.3
    strips = rerun_layout.cylinder_wireframe(c, a, radius, -1.0, 2.0)
    assert len(strips) == rerun_layout.CYLINDER_CIRCLES + rerun_layout.CYLINDER_LINES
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
    assert {f"/world/methods/{part}/camera", f"/world/methods/{part}/trajectory"} <= paths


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


def test_p3p_view_without_a_display_says_so_and_names_the_ways_without_one(rrd, dataset,
                                                                          monkeypatch, capsys):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer, "viewer_command", lambda rrd: pytest.fail("viewer started"))
    assert main(["view", str(dataset)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no display" in err
    assert "--screenshot" in err and "--web" in err


def test_p3p_view_without_a_recording_names_p3p_log(tmp_path, capsys):
    assert main(["view", str(tmp_path)]) == 2
    assert "p3p log" in capsys.readouterr().err


def test_p3p_view_opens_the_recording_in_the_viewer(rrd, dataset, monkeypatch):
    opened = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(viewer, "viewer_command",
                        lambda path: opened.append(path) or [sys.executable, "-c", "pass"])
    assert main(["view", str(dataset)]) == 0
    assert opened == [rrd]


def test_the_viewer_is_the_one_shipped_with_rerun_sdk(tmp_path):
    cmd = viewer.viewer_command(tmp_path)
    assert cmd[:3] == [sys.executable, "-m", "rerun"] and cmd[-1] == str(tmp_path)


def media_types(rrd_path) -> set[str]:
    return {t for v in read_entity(rrd_path, "/world/camera/gt/image",
                                   "EncodedImage:media_type").values() for t in v}


def decode_av1(samples: list[bytes]) -> list[np.ndarray]:
    """The grey frames of AV1 samples, decoded with PyAV's dav1d (not the viewer's decoder)."""
    import av

    dec = av.CodecContext.create("libdav1d" if "libdav1d" in av.codecs_available else "av1", "r")
    out = []
    for s in samples:
        out += [f.to_ndarray(format="gray") for f in dec.decode(av.Packet(s))]
    out += [f.to_ndarray(format="gray") for f in dec.decode(None)]
    return out


def test_the_images_are_one_av1_sample_per_frame_that_decodes_to_the_rendered_frames(rrd,
                                                                                        dataset):
    import cv2

    assert read_entity(rrd, "/world/camera/gt/image", "VideoStream:codec")[None] == [
        int(rr.VideoCodec.AV1.value)]
    samples = read_entity(rrd, "/world/camera/gt/image", "VideoStream:sample")
    keyframes = read_entity(rrd, "/world/camera/gt/image", "VideoStream:is_keyframe")
    truth = lines(dataset / "frames.jsonl")
    index = [f["index"] for f in truth]
    assert sorted(samples) == index                     # one sample at every frame
    assert keyframes[index[0]] == [True]                # decoding can start at the first frame
    every = rerun_images.VIDEO_KEYFRAME_EVERY
    assert [k for k in index if keyframes[k] == [True]] == index[::every]
    decoded = decode_av1([bytes(samples[k][0]) for k in index])
    assert len(decoded) == len(index)
    for f, img in zip(truth, decoded):
        png = cv2.imread(str(dataset / f["image"]), cv2.IMREAD_UNCHANGED)
        assert img.shape == png.shape
        assert np.mean(np.abs(img.astype(int) - png)) < 4, f["index"]   # the same picture


def test_images_jpeg_are_jpeg_and_png_or_lossless_keep_the_png_files(dataset, tmp_path):
    import cv2

    jpeg_rrd = rerun_log.log_sequence(dataset, tmp_path / "jpeg.rrd", progress=False,
                                      images="jpeg")
    assert media_types(jpeg_rrd) == {"image/jpeg"}
    assert read_entity(jpeg_rrd, "/world/camera/gt/image", "VideoStream:sample") == {}
    blobs = read_entity(jpeg_rrd, "/world/camera/gt/image", "EncodedImage:blob")
    first = lines(dataset / "frames.jsonl")[0]
    png = cv2.imread(str(dataset / first["image"]), cv2.IMREAD_UNCHANGED)
    jpeg = cv2.imdecode(np.asarray(blobs[first["index"]][0], np.uint8), cv2.IMREAD_UNCHANGED)
    assert jpeg.shape == png.shape
    assert np.mean(np.abs(jpeg.astype(int) - png)) < 8      # the same picture, lossy
    for kwargs in ({"images": "png"}, {"lossless": True}):
        lossless = rerun_log.log_sequence(dataset, tmp_path / "png.rrd", progress=False,
                                          **kwargs)
        assert media_types(lossless) == {"image/png"}
        blobs = read_entity(lossless, "/world/camera/gt/image", "EncodedImage:blob")
        assert bytes(blobs[first["index"]][0]) == (dataset / first["image"]).read_bytes()


def test_video_falls_back_to_jpeg_with_a_note_on_frames_of_odd_size(tmp_path, capsys):
    import cv2

    paths = []
    for k in range(3):
        paths.append(tmp_path / f"{k:06d}.png")
        cv2.imwrite(str(paths[-1]), np.full((41, 60), 40 * k, np.uint8))
    sender = rerun_images.ImageSender(paths, "video")
    try:
        assert sender.encoding == "jpeg" and "41" in sender.note and "even" in sender.note
    finally:
        sender.close()
    even = rerun_images.ImageSender(paths[:0], "video")
    assert even.encoding == "video" and even.note is None
    even.close()
    assert rerun_images.video_unavailable(60, 40) is None


def test_video_refuses_frames_of_changing_size(tmp_path):
    import cv2

    paths = [tmp_path / "a.png", tmp_path / "b.png"]
    cv2.imwrite(str(paths[0]), np.zeros((40, 60), np.uint8))
    cv2.imwrite(str(paths[1]), np.zeros((40, 64), np.uint8))
    with pytest.raises(EvalError, match=r"frame 1 is 64x40, the first was 60x40"):
        rerun_images.encode_av1(paths, 60, 40)


@pytest.mark.parametrize("kwargs, message", [
    ({"images": "gif"}, r"one of video, jpeg, png, not 'gif'"),
    ({"video_crf": 64}, r"rate factor must be 0 to 63, got 64"),
])
def test_a_bad_image_option_names_what_is_allowed(dataset, tmp_path, kwargs, message):
    with pytest.raises(EvalError, match=message):
        rerun_log.log_sequence(dataset, tmp_path / "x.rrd", progress=False, **kwargs)


def test_a_jpeg_quality_outside_1_to_100_is_one_line_and_exit_2(dataset, tmp_path, capsys):
    assert main(["log", str(dataset), "--out", str(tmp_path / "x.rrd"), "--jpeg-quality", "0",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "1 to 100" in err


def test_the_eye_sees_every_point_of_the_scene_from_above_it():
    rng = np.random.default_rng(3)
    up = np.array([0.0, 0.0, 1.0])
    for _ in range(20):
        pts = rng.normal(size=(50, 3)) * rng.uniform(0.2, 3.0, size=3) + rng.normal(size=3)
        eye = rerun_layout.scene_eye(pts, up, fov_y_deg=55.0)
        position, target = np.array(eye.position), np.array(eye.look_target)
        forward = (target - position) / np.linalg.norm(target - position)
        assert forward @ up < 0                                  # looking down onto it
        d = pts - position
        depth = d @ forward
        assert np.all(depth > 0)
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        screen_up = np.cross(right, forward)
        tan_half = np.tan(np.radians(55.0 / 2))
        assert np.all(np.abs(d @ screen_up) / depth <= tan_half)   # inside the picture
        assert np.all(np.abs(d @ right) / depth <= 1.4 * tan_half)


def test_the_legend_stands_left_of_the_scene_as_the_eye_sees_it():
    pts = np.array([[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.3, 2.5]])
    eye = rerun_layout.scene_eye(pts, [0.0, 0.0, 1.0])
    legend = rerun_layout.legend_positions(eye, pts, 5)
    forward = np.subtract(eye.look_target, eye.position)
    right = np.cross(forward, eye.up)
    assert np.all(legend @ right < (pts @ right).min())
    assert np.all(np.diff(legend[:, 2]) < 0)                      # top to bottom


def test_p3p_log_orders_the_methods_as_p3p_run_writes_them():
    from eval.tracking import run_order

    on_disk = ["poselib", "rieck+smooth", "zeta", "rieck", "alpha+smooth", "alpha", "grunert",
               "rieck-rules"]
    assert run_order(on_disk) == ["rieck", "rieck+smooth", "rieck-rules", "grunert", "poselib",
                                  "alpha", "alpha+smooth", "zeta"]


def test_the_recording_shows_the_methods_on_disk_in_run_order(tmp_path):
    (tmp_path / "estimates").mkdir()
    for name in ["poselib", "rieck+smooth", "rieck", "grunert"]:
        (tmp_path / "estimates" / f"{name}.jsonl").write_text("")
    assert rerun_log._methods_on_disk(tmp_path) == ["rieck", "rieck+smooth", "grunert",
                                                     "poselib"]


def test_frames_encoded_ahead_give_the_same_recording_and_other_frames_are_encoded_anew(
        rrd, dataset, tmp_path):
    samples = read_entity(rrd, "/world/camera/gt/image", "VideoStream:sample")
    ahead = rerun_log.log_sequence(dataset, tmp_path / "ahead.rrd", progress=False,
                                   started=rerun_log.start_images(dataset))
    assert read_entity(ahead, "/world/camera/gt/image", "VideoStream:sample") == samples
    other = rerun_images.ImageSender(sorted((dataset / "images").glob("*.png"))[:2], "jpeg")
    anew = rerun_log.log_sequence(dataset, tmp_path / "anew.rrd", progress=False, started=other)
    assert other.stop.is_set()                       # the mismatched one was closed
    assert read_entity(anew, "/world/camera/gt/image", "VideoStream:sample") == samples


def test_a_stopped_encoding_returns_nothing(dataset):
    import threading

    stop = threading.Event()
    stop.set()
    paths = sorted((dataset / "images").glob("*.png"))
    assert rerun_images.encode_av1(paths, 320, 240, stop=stop) is None
    assert len(rerun_images.encode_av1(paths, 320, 240)) == len(paths)


def test_the_recording_reads_the_camera_as_detection_does(tmp_path):
    """A ``"half"`` camera.json (pixel centres at i + 0.5) gives the K of OpenCV's convention,
    shifted by -0.5, as detect.Camera holds it; a bad file is one line naming the field."""
    K = [[500.0, 0.0, 320.5], [0.0, 500.0, 240.5], [0.0, 0.0, 1.0]]
    (tmp_path / "camera.json").write_text(json.dumps(
        {"width": 640, "height": 480, "K": K, "pixel_center": "half"}))
    cam = rerun_log._read_camera(tmp_path)
    assert (cam["width"], cam["height"]) == (640, 480)
    np.testing.assert_array_equal(cam["K"], [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0],
                                             [0.0, 0.0, 1.0]])
    (tmp_path / "camera.json").write_text(json.dumps({"width": 640, "K": K}))
    with pytest.raises(EvalError, match=r"camera\.json: height: is missing"):
        rerun_log._read_camera(tmp_path)
