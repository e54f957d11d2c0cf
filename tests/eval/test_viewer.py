"""The recording in the real rerun viewer, run headless (on the CPU through Mesa's software Vulkan
driver where there is no GPU): it loads, and each view shows what it should, judged by its
pixels. One viewer serves the module; the tests that need none come last."""

import shutil

import cv2
import numpy as np
import pytest

from eval import palette, rerun_log, viewer
from eval.cli import main
from eval.metrics import evaluate
from eval.report import take_viewer_pictures, viewer_moments, write_report

SIZE = (1280, 800)
METHODS = ["rieck", "rieck-basic"]


def need_vulkan():
    if not viewer.vulkan_drivers():
        pytest.skip("the real rerun viewer needs a Vulkan adapter and none is installed: "
                    f"{viewer.VULKAN_FIX}")


@pytest.fixture(scope="module")
def recorded(tracked_dataset, tmp_path_factory):
    """A copy of the small rendered crossing with its recording, and its evaluation."""
    d = tmp_path_factory.mktemp("viewer") / "seq"
    shutil.copytree(tracked_dataset, d)
    rerun_log.log_sequence(d, progress=False)
    return d, evaluate(d)


@pytest.fixture(scope="module")
def session(recorded):
    need_vulkan()
    d, _ = recorded
    with viewer.HeadlessViewer(SIZE) as v:
        v.open(d / "run.rrd")
        yield v


@pytest.fixture(scope="module")
def on_frame(recorded):
    """The frame nearest the cylinder (within 0.05 R: the weak direction is drawn)."""
    _, ev = recorded
    moments = viewer_moments(ev.distance_R)
    assert moments, "the test crossing must pass within 0.05 R of the cylinder"
    return int(ev.gt.index[moments[1].frame])


def rgb(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None, "not a PNG"
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(int)


def pixels_of(img: np.ndarray, colour, tol: int = 12) -> int:
    """How many pixels are within ``tol`` of ``colour`` in every channel."""
    return int(np.all(np.abs(img - np.array(colour[:3])) <= tol, axis=2).sum())


def shot(v, view: str, frame: int) -> np.ndarray:
    v.show_frame(frame)
    return rgb(v.screenshot(v.view_id(view)))


def test_the_viewer_loads_the_recording_and_every_view_is_healthy(session, recorded):
    d, ev = recorded
    state = session.viewer.get_state()
    assert not state.loading
    assert session.frames() == (int(ev.gt.index[0]), int(ev.gt.index[-1]))
    views = {v.name: v for v in state.views}
    for name in ("scene", "image", "position error", "rotation error", "signed distance",
                 "lock state", "tracker events"):
        (hit,) = [n for n in views if n.startswith(name)]
        assert not [r for r in views[hit].reports if r.severity == "error"], views[hit].reports
    whole = rgb(session.screenshot())
    assert whole.shape[:2] == (SIZE[1], SIZE[0])
    # not the empty or the "Failed to load" screen: the recording's own colours are there
    assert pixels_of(whole, palette.GROUND_TRUTH) > 200
    for m, c in palette.method_colours(METHODS).items():
        assert pixels_of(whole, c) > 50, m


def test_the_3d_view_shows_the_ground_truth_and_each_method_in_its_colour(session, on_frame):
    scene = shot(session, "scene", on_frame)
    assert pixels_of(scene, palette.GROUND_TRUTH) > 200
    for m, c in palette.method_colours(METHODS).items():
        assert pixels_of(scene, c) > 30, m
    assert pixels_of(scene, palette.WEAK_DIRECTION) > 20       # within 0.05 R of the cylinder
    assert pixels_of(scene, palette.TAGS, tol=20) > 50


def test_the_paths_grow_with_the_time_cursor_in_their_colours(session, recorded):
    """Beyond the legend and the cameras: each colour covers more of the 3D view at the last
    frame, with the whole path drawn, than at the first."""
    _, ev = recorded
    first = shot(session, "scene", int(ev.gt.index[0]))
    last = shot(session, "scene", int(ev.gt.index[-1]))
    for name, c in {"ground truth": palette.GROUND_TRUTH,
                    **palette.method_colours(METHODS)}.items():
        assert pixels_of(last, c) > 1.3 * pixels_of(first, c), name


def test_the_weak_direction_is_gone_far_from_the_cylinder(session, recorded):
    _, ev = recorded
    far = int(ev.gt.index[int(np.argmax(np.abs(ev.distance_R)))])
    assert abs(ev.distance_R).max() > 0.2
    assert pixels_of(shot(session, "scene", far), palette.WEAK_DIRECTION) == 0


def test_the_image_view_shows_the_rendered_frame_with_the_detection_overlays(session, recorded,
                                                                              on_frame):
    d, _ = recorded
    img = shot(session, "image", on_frame)
    grey = (np.abs(img[..., 0] - img[..., 1]) <= 3) & (np.abs(img[..., 1] - img[..., 2]) <= 3)
    value = img[..., 0]
    # the checkerboard floor: many dark and many light grey pixels (beside the view's own
    # near-black background around the picture)
    assert (grey & (value > 25) & (value < 90)).sum() > 0.1 * grey.size
    assert (grey & (value > 110)).sum() > 0.1 * grey.size
    assert pixels_of(img, palette.DETECTIONS, tol=30) > 15
    assert pixels_of(img, palette.PROJECTIONS, tol=30) > 15


def test_the_plots_are_not_empty(session, on_frame):
    colours = palette.method_colours(METHODS)
    error = shot(session, "position error", on_frame)
    for m, c in colours.items():
        assert pixels_of(error, c) > 30, m
    assert pixels_of(error, palette.THRESHOLD, tol=6) > 100       # the 0.01 R and 0.1 R lines
    rotation = shot(session, "rotation error", on_frame)
    for m, c in colours.items():
        assert pixels_of(rotation, c) > 30, m
    assert pixels_of(shot(session, "signed distance", on_frame), palette.GROUND_TRUTH) > 100
    lock = shot(session, "lock state", on_frame)
    for m, c in colours.items():
        assert pixels_of(lock, c) > 30, m
    events = shot(session, "tracker events", 0)          # each method's first event, in colour
    for m, c in colours.items():
        assert pixels_of(events, c, tol=40) > 10, m


def test_the_report_shows_the_viewer_entering_on_and_leaving_the_band(session, recorded):
    d, ev = recorded
    from track import DangerCylinder

    from eval.sequence import read_control_tags

    pictures = take_viewer_pictures(d, ev, viewer=session)
    assert pictures.reason is None
    assert [m.key for m, _ in pictures.shots] == ["enter", "on", "leave"]
    frames = [m.frame for m, _ in pictures.shots]
    assert frames == sorted(frames) and frames[0] < frames[2]
    report = write_report(d, ev, DangerCylinder(read_control_tags(d).points_world),
                          pictures=pictures).read_text()
    for m, path in pictures.shots:
        assert f"(plots/viewer_{m.key}.png)" in report and m.caption in report
        img = rgb(path.read_bytes())
        assert img.shape[:2] == (SIZE[1], SIZE[0])
        assert pixels_of(img, palette.GROUND_TRUTH) > 200


def test_p3p_view_screenshot_writes_one_view_at_the_frame_asked_for(recorded, tmp_path, capsys):
    need_vulkan()
    d, ev = recorded
    out = tmp_path / "image.png"
    frame = int(ev.gt.index[2])
    assert main(["view", str(d), "--screenshot", str(out), "--view", "image", "--frame",
                 str(frame), "--size", "1500x900"]) == 0
    assert f"frame {frame}" in capsys.readouterr().out
    img = rgb(out.read_bytes())
    assert img.shape[0] < 900 and img.shape[1] < 1500             # the image view alone
    assert pixels_of(img, palette.DETECTIONS, tol=30) > 15
    assert main(["view", str(d), "--screenshot", str(tmp_path / "x.png"), "--frame",
                 "100000"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outside the recording's frames" in err


# -- without a viewer ---------------------------------------------------------------------------
def test_without_a_vulkan_adapter_the_report_says_why_and_how_to_fix_it(recorded, monkeypatch):
    d, ev = recorded
    from track import DangerCylinder

    from eval.sequence import read_control_tags

    monkeypatch.setattr(viewer, "vulkan_drivers", lambda: [])
    pictures = take_viewer_pictures(d, ev)
    assert pictures.shots == [] and "mesa-vulkan-drivers" in pictures.reason
    report = write_report(d, ev, DangerCylinder(read_control_tags(d).points_world),
                          pictures=pictures).read_text()
    assert "No pictures: the headless viewer cannot run here: no Vulkan adapter" in report


def test_without_a_recording_the_report_names_p3p_log(recorded, tmp_path):
    d, ev = recorded
    bare = tmp_path / "bare"
    shutil.copytree(d, bare, ignore=shutil.ignore_patterns("run.rrd"))
    assert "p3p log" in take_viewer_pictures(bare, ev).reason


def test_the_moments_enter_touch_and_leave_the_first_pass_through_the_band():
    d = np.array([0.3, 0.1, 0.04, 0.01, -0.02, -0.049, -0.2, 0.03, 0.2])
    enter, on, leave = viewer_moments(d)
    assert (enter.frame, on.frame, leave.frame) == (2, 3, 5)
    assert "entering" in enter.caption and "leaving" in leave.caption
    assert viewer_moments(np.array([0.2, 0.3])) == []


@pytest.mark.parametrize("argv, says", [
    (["--frame", "3"], "--screenshot"),
    (["--view", "image"], "--screenshot"),
    (["--port", "9000"], "--web"),
    (["--screenshot", "out.png", "--size", "huge"], "WIDTHxHEIGHT"),
    (["--screenshot", "out.jpg"], "PNG"),
])
def test_p3p_view_options_out_of_place_are_one_line_and_exit_2(recorded, argv, says, capsys,
                                                               monkeypatch, tmp_path):
    d, _ = recorded
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(viewer, "HeadlessViewer",
                        lambda *a, **k: pytest.fail("the viewer should not start"))
    assert main(["view", str(d), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err


def test_p3p_view_web_serves_the_recording_on_the_port_asked_for(recorded, monkeypatch, capsys):
    d, _ = recorded
    called = []
    monkeypatch.setattr(viewer.subprocess, "call", lambda cmd: called.append(cmd) or 0)
    assert main(["view", str(d), "--web", "--port", "9123"]) == 0
    (cmd,) = called
    assert str(d / "run.rrd") in cmd and "--serve-web" in cmd
    assert cmd[cmd.index("--web-viewer-port") + 1] == "9123"
    assert "http://127.0.0.1:9123" in capsys.readouterr().out

