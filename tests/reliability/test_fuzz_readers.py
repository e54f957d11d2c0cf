"""Every reader, fuzzed: each input gives a result, a per-frame status or a one-line project
error (SceneError, RenderError, DetectError, EvalError, TrackError; exit 2 from ``p3p``), never
another exception.

Inputs are the tiny scene's real files, mutated in structure or bytes (:mod:`.fuzz`). The
default suite tries a few examples per reader (the same ones every run); ``-m slow`` tries many,
drawn afresh.
"""

import contextlib
import io
import json
import shutil
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import scenes
from scenes import SceneError

from .crash import TINY_SCENE
from .fuzz import (extreme_numbers, json_inputs, jsonl_inputs, mangled, mutated,
                   project_outcome, to_toml)

DEFAULT_EXAMPLES = 12
SLOW_EXAMPLES = 400


def fuzz(strategy, default=DEFAULT_EXAMPLES):
    """Two tests from one property: ``default`` examples (derandomized) in the default suite,
    :data:`SLOW_EXAMPLES` fresh ones under ``-m slow``."""
    common = dict(deadline=None, database=None, print_blob=True,
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                         HealthCheck.filter_too_much])

    def make(prop):
        fast = settings(max_examples=default, derandomize=True, **common)(given(strategy)(prop))
        slow = pytest.mark.slow(settings(max_examples=SLOW_EXAMPLES, **common)(
            given(strategy)(prop)))
        return fast, slow
    return make


@pytest.fixture(scope="module")
def base(inputs):
    """The tiny dataset after render, detect and track (read-only: examples copy from it)."""
    return inputs["track"] / "ds"


@contextlib.contextmanager
def dataset_copy(base: Path, replace: dict[str, bytes], images=False):
    """A scratch copy of the dataset's text files (images linked, or copied when ``images``),
    with ``replace``'s files written over."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        root.mkdir()
        for p in base.iterdir():
            if p.is_file():
                shutil.copy(p, root / p.name)
        (root / "estimates").mkdir()
        for p in (base / "estimates").iterdir():
            shutil.copy(p, root / "estimates" / p.name)
        if images:
            shutil.copytree(base / "images", root / "images")
        else:
            (root / "images").symlink_to(base / "images")
        for name, data in replace.items():
            (root / name).write_bytes(data)
        yield root


def quiet(fn):
    """Run ``fn`` with stdout and stderr swallowed (a ``p3p`` command in this process)."""
    def run():
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            return fn()
    return run


def p3p(*argv):
    """``p3p`` in this process: 0, or 2 with a one-line error; anything else fails."""
    from eval.cli import main

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    assert code in (0, 2), f"p3p {argv[0]} returned {code}"
    if code == 2:
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"p3p {argv[0]}: error: "), lines
    return code


# -- scene and sweep TOML --------------------------------------------------------------------
SCENE = tomllib.loads(TINY_SCENE)
SCENE_TEXT = TINY_SCENE.encode()


@st.composite
def scene_inputs(draw):
    """("dict", table) for scenes.load(table) or ("file", bytes) for a .toml file."""
    if draw(st.booleans()):
        return "dict", draw(mutated(SCENE) | extreme_numbers(SCENE))
    if draw(st.booleans()):
        return "file", to_toml(draw(mutated(SCENE))).encode()
    return "file", draw(mangled(SCENE_TEXT))


def _scene_property(kind_data):
    kind, data = kind_data
    if kind == "dict":
        out = project_outcome(lambda: scenes.load(data))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "scene.toml"
            path.write_bytes(data)
            out = project_outcome(lambda: scenes.load(path))
    assert isinstance(out, (scenes.Scene, SceneError))


test_scene_toml, test_scene_toml_slow = fuzz(scene_inputs())(_scene_property)

SWEEP = {"scenes": ["tiny.toml", "paper-crossing"], "seeds": 2, "seed": 3,
         "render": {"frames": 3, "spp": 1, "quality": "clean"},
         "scene": {"camera": {"width": 320, "height": 240, "fov_x_deg": 70.0},
                   "look": {"min_tag_px": 2.0, "margin_px": 1.0}},
         "trajectories": {"crossing": [{"kind": "radial", "theta_deg": 90, "height_R": 2.5,
                                        "rho_from_R": 0.7, "rho_to_R": 1.3, "back": False,
                                        "speed_R": 0.1}]}}
SWEEP_TEXT = to_toml(SWEEP).encode()


def _sweep_property(data):
    from render.sweep import expand_sweep

    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "tiny.toml").write_text(TINY_SCENE)
        path = Path(tmp) / "sweep.toml"
        path.write_bytes(data)
        out = project_outcome(lambda: expand_sweep(path, Path(tmp) / "out"))
    assert isinstance(out, (list, Exception))


test_sweep_toml, test_sweep_toml_slow = fuzz(
    (mutated(SWEEP) | extreme_numbers(SWEEP)).map(lambda d: to_toml(d).encode())
    | mangled(SWEEP_TEXT))(_sweep_property)


def test_the_sweep_serialiser_writes_what_tomllib_reads():
    assert tomllib.loads(SWEEP_TEXT.decode()) == SWEEP


# -- dataset files ---------------------------------------------------------------------------
def read_everything(root: Path, *, track=True):
    """Every reader of a dataset folder, each on its own: the detect stage's, the tracker's,
    the evaluation's and eval.Dataset's. Returns their outcomes."""
    from detect import read_dataset, read_detections
    from detect.sequence import sequence_bearings
    from eval import Dataset
    from eval.metrics import evaluate
    from eval.sequence import read_control_tags, read_groundtruth
    from eval.tracking import load_inputs, read_estimates

    def dataset_view():
        ds = Dataset(root)
        for frame in ds:
            (frame.index, frame.timestamp, frame.C_world, frame.R_world_cam,
             frame.cylinder_distance, frame.tag_projections, frame.bearings_cam, frame.K)
        ds.trajectory(), ds.points_world, ds.control_ids, ds.family, ds.camera
        return ds

    def detection():  # detect's per-frame loop over the first two frames
        from detect.sequence import detect_frames

        ds = read_dataset(root)
        frames = list(detect_frames(type(ds)(ds.root, ds.camera, ds.tags, ds.frames[:2])))
        assert len(frames) == len(ds.frames[:2])  # a status per frame
        return frames

    readers = [lambda: read_dataset(root), detection, lambda: read_detections(root),
               lambda: sequence_bearings(root), lambda: read_groundtruth(root),
               lambda: read_control_tags(root), lambda: load_inputs(root),
               lambda: read_estimates(root, "rieck"), lambda: evaluate(root, ["rieck"]),
               dataset_view]
    outcomes = [project_outcome(r) for r in readers]
    if track:
        outcomes.append(p3p("track", root, "--methods", "rieck-basic", "--no-progress"))
    return outcomes


def _file_property(name, track=True):
    def prop(base, data):
        with dataset_copy(base, {name: data}) as root:
            read_everything(root, track=track)
    return prop


def _dataset_test(name, strategy_of, track=True):
    """The fuzz tests of one dataset file: the strategy is built from the file's bytes."""
    def strategy_for(base):
        return strategy_of((base / name).read_bytes())

    prop = _file_property(name, track)

    def fast(base):
        settings(max_examples=DEFAULT_EXAMPLES, derandomize=True, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck))(
            given(strategy_for(base))(lambda data: prop(base, data)))()

    @pytest.mark.slow
    def slow(base):
        settings(max_examples=SLOW_EXAMPLES, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck))(
            given(strategy_for(base))(lambda data: prop(base, data)))()
    return fast, slow


test_camera_json, test_camera_json_slow = _dataset_test("camera.json", json_inputs)
test_tags_json, test_tags_json_slow = _dataset_test("tags.json", json_inputs)
test_frames_jsonl, test_frames_jsonl_slow = _dataset_test("frames.jsonl", jsonl_inputs)
test_detections_jsonl, test_detections_jsonl_slow = _dataset_test("detections.jsonl",
                                                                  jsonl_inputs)
test_estimates_jsonl, test_estimates_jsonl_slow = _dataset_test("estimates/rieck.jsonl",
                                                                jsonl_inputs, track=False)


# -- manifest.jsonl ---------------------------------------------------------------------------
MANIFEST_RECORD = {"id": "tiny-000", "out_dir": "tiny-000", "scene": "tiny.toml",
                   "scene_sha256": "0" * 64, "seed": 1, "status": "done", "error": None,
                   "frames": 3, "rendered": 3, "seconds": 0.5, "node": "here", "attempts": 1,
                   "variant": "llvm_ad_rgb", "fingerprint": "0123456789abcdef"}
MANIFEST = [MANIFEST_RECORD, dict(MANIFEST_RECORD, id="tiny-001", out_dir="tiny-001",
                                  status="failed", error="RenderError: boom")]
MANIFEST_TEXT = "".join(json.dumps(r) + "\n" for r in MANIFEST).encode()


def _manifest_property(data):
    """The readers (Manifest, read_manifest) and a dataset run over the manifest (its
    sequences rendered by a stand-in that writes nothing)."""
    import render.dataset as dataset
    from render.manifest import Manifest, read_manifest
    from render.sweep import expand_sweep

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "tiny.toml").write_text(TINY_SCENE)
        (tmp / "sweep.toml").write_text('scenes = ["tiny.toml"]\nseeds = 2\n[render]\nframes = 2\n')
        root = tmp / "out"
        root.mkdir()
        (root / "manifest.jsonl").write_bytes(data)
        project_outcome(lambda: Manifest(root, ["tiny-000", "tiny-001"]))
        project_outcome(lambda: read_manifest(root))
        planned = expand_sweep(tmp / "sweep.toml", root)
        real = dataset.run_task
        dataset.run_task = lambda job, inject=False: {"frames": 2, "rendered": 2,
                                                      "variant": None, "seconds": 0.0,
                                                      "node": "here"}
        try:
            out = project_outcome(lambda: dataset.render_dataset(planned, root, progress=False))
        finally:
            dataset.run_task = real
        if not isinstance(out, Exception):
            ids = [r["id"] for r in read_manifest(root)]
            assert ids[:2] == ["tiny-000", "tiny-001"] and len(set(ids)) == len(ids)


test_manifest_jsonl, test_manifest_jsonl_slow = fuzz(
    st.one_of(st.just(MANIFEST).flatmap(lambda m: st.builds(
        lambda a, b: (json.dumps(a) + "\n" + json.dumps(b) + "\n").encode(),
        mutated(m[0]), mutated(m[1]))), mangled(MANIFEST_TEXT)))(_manifest_property)


# -- images ----------------------------------------------------------------------------------
def _image_property(base, data, fmt):
    """A frame's image replaced: the image reader gives an image or a DetectError, detection
    gives that frame a status (usable or not, with a reason), eval.Dataset's frame.image an
    image or an EvalError."""
    from detect import read_dataset, read_gray_image
    from detect.sequence import detect_frames
    from eval import Dataset

    with dataset_copy(base, {}, images=True) as root:
        first = root / "images" / "000000.png"
        first.unlink()
        target = first.with_suffix(fmt)
        target.write_bytes(data)
        if fmt != ".png":  # frames.jsonl names the file
            text = (root / "frames.jsonl").read_text().replace("000000.png", "000000" + fmt, 1)
            (root / "frames.jsonl").write_text(text)
        project_outcome(lambda: read_gray_image(target))
        ds = read_dataset(root)
        ds = type(ds)(ds.root, ds.camera, ds.tags, ds.frames[:2])
        frames = project_outcome(lambda: list(detect_frames(ds)))
        assert isinstance(frames, list) and len(frames) == 2  # a status per frame
        assert frames[0].usable or frames[0].reason or frames[0].missing_ids
        project_outcome(lambda: Dataset(root)[0].image)


@st.composite
def encoded_arrays(draw):
    """An image file of any size, depth and channel count OpenCV writes (1 x 1 up, 8 or 16
    bits, 1, 3 or 4 channels): (format, bytes)."""
    import cv2
    import numpy as np

    fmt = draw(st.sampled_from([".png", ".tif", ".bmp", ".jpg"]))
    depth = np.uint16 if fmt in (".png", ".tif") and draw(st.booleans()) else np.uint8
    h, w = draw(st.integers(1, 300)), draw(st.integers(1, 400))
    channels = draw(st.sampled_from([1, 3, 4] if fmt != ".jpg" else [1, 3]))
    value = draw(st.integers(0, int(np.iinfo(depth).max)))
    img = np.full((h, w, channels) if channels > 1 else (h, w), value, depth)
    ok, buf = cv2.imencode(fmt, img)
    assume(ok)
    return fmt, buf.tobytes()


@st.composite
def image_inputs(draw, base_images):
    if draw(st.integers(0, 3)) == 0:
        return draw(encoded_arrays())
    fmt = draw(st.sampled_from(sorted(base_images)))
    return fmt, draw(mangled(base_images[fmt], max_changes=2))


def _image_test():
    def images_of(base):
        import cv2

        img = cv2.imread(str(base / "images" / "000000.png"), cv2.IMREAD_UNCHANGED)
        out = {}
        for fmt in (".png", ".jpg", ".tif", ".bmp"):
            ok, buf = cv2.imencode(fmt, img)
            assert ok
            out[fmt] = buf.tobytes()
        return out

    def run(base, n, **kw):
        settings(max_examples=n, deadline=None, database=None,
                 suppress_health_check=list(HealthCheck), **kw)(
            given(image_inputs(images_of(base)))(
                lambda fd: _image_property(base, fd[1], fd[0])))()

    def fast(base):
        run(base, DEFAULT_EXAMPLES, derandomize=True)

    @pytest.mark.slow
    def slow(base):
        run(base, SLOW_EXAMPLES // 2)
    return fast, slow


test_images, test_images_slow = _image_test()
