"""Dataset folders: the contracted files and fields, atomic writes, resuming, determinism,
sensor effects."""

import json
import os

import cv2
import numpy as np
import pytest

import render.sequence
import scenes
from render import RenderError, render_sequence
from render.files import atomic_write_bytes
from track import DangerCylinder

from .conftest import small_scene_dict


@pytest.fixture(scope="module")
def small():
    return scenes.load(small_scene_dict())


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, small, llvm_variant):
    out = tmp_path_factory.mktemp("ds") / "seq"
    render_sequence(small, out, progress=False)
    return out


def test_dataset_has_the_contracted_files_and_fields(dataset, small):
    names = {p.name for p in dataset.iterdir()}
    assert names == {"metadata.json", "camera.json", "tags.json", "groundtruth.txt",
                     "frames.jsonl", "images"}
    cam = json.loads((dataset / "camera.json").read_text())
    assert (cam["width"], cam["height"]) == (160, 120)
    K = np.array(cam["K"])
    assert K[0, 2] == 160 / 2 - 0.5 and K[1, 2] == 120 / 2 - 0.5 and K[0, 0] == K[1, 1]
    assert cam["distortion"] is None and cam["pixel_center"] == "integer"

    tags = json.loads((dataset / "tags.json").read_text())["tags"]
    assert [t["control_point"] for t in tags] == [1, 2, 3]
    for t in tags:
        assert set(t) >= {"id", "family", "size", "control_point", "center_world", "corners_world"}
        assert np.array(t["corners_world"]).shape == (4, 3)
    P = np.array([t["center_world"] for t in tags])

    frames = [json.loads(line) for line in (dataset / "frames.jsonl").read_text().splitlines()]
    assert len(frames) == len(small.trajectory)
    cyl = DangerCylinder(P)
    for i, fr in enumerate(frames):
        assert fr["index"] == i and fr["image"] == f"images/{i:06d}.png"
        assert (dataset / fr["image"]).exists()
        assert np.array(fr["R_world_cam"]).shape == (3, 3) and len(fr["C_world"]) == 3
        assert set(fr["tags"]) == {str(t["id"]) for t in tags}
        for g in fr["tags"].values():
            assert len(g["center_px"]) == 2 and np.array(g["corners_px"]).shape == (4, 2)
            assert g["visible"] is True
        assert np.isclose(fr["cylinder_distance"], cyl.signed_distance(fr["C_world"]))
        assert isinstance(fr["timestamp"], float)

    rows = [r for r in (dataset / "groundtruth.txt").read_text().splitlines() if not r.startswith("#")]
    assert len(rows) == len(frames) and all(len(r.split(" ")) == 8 for r in rows)
    assert np.allclose([float(r.split()[0]) for r in rows], [f["timestamp"] for f in frames])

    meta = json.loads((dataset / "metadata.json").read_text())
    assert meta["complete"] is True and meta["seed"] == small.seed
    assert meta["variant"] in ("llvm_ad_rgb", "cuda_ad_rgb", "scalar_rgb")
    assert meta["versions"]["mitsuba"] and meta["scene"]["layout"]["t"] == [4.3, -4.0, -0.3]
    img = cv2.imread(str(dataset / "images/000000.png"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (120, 160) and img.dtype == np.uint8 and img.std() > 5


def test_an_interrupted_render_resumes_without_losing_or_duplicating_frames(tmp_path, small,
                                                                           dataset, llvm_variant,
                                                                           monkeypatch):
    out = tmp_path / "seq"

    def stop_after_three(i):
        if i == 2:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(render.sequence, "_after_frame", stop_after_three)
        with pytest.raises(KeyboardInterrupt):
            render_sequence(small, out, progress=False)
    done = sorted(p.name for p in (out / "images").iterdir())
    assert done == ["000000.png", "000001.png", "000002.png"]  # complete files only
    assert json.loads((out / "metadata.json").read_text())["complete"] is False
    mtimes = {p: os.stat(out / "images" / p).st_mtime_ns for p in done}
    # a temporary file left by a process killed mid-write is cleaned up on resume
    (out / "images" / ".000003.png.tmp-99999").write_bytes(b"half")

    r = render_sequence(small, out, progress=False)
    assert (r.skipped, r.rendered) == (3, len(small.trajectory) - 3)
    names = sorted(p.name for p in (out / "images").iterdir())
    assert names == [f"{i:06d}.png" for i in range(len(small.trajectory))]
    assert all(os.stat(out / "images" / p).st_mtime_ns == m for p, m in mtimes.items())
    assert json.loads((out / "metadata.json").read_text())["complete"] is True
    # the same seed gives the same images as the uninterrupted render
    for name in names:
        assert (out / "images" / name).read_bytes() == (dataset / "images" / name).read_bytes()
    assert (out / "frames.jsonl").read_text() == (dataset / "frames.jsonl").read_text()
    # and a third run has nothing left to do
    assert render_sequence(small, out, progress=False).rendered == 0


def test_a_different_render_into_the_same_folder_is_refused_unless_overwrite(tmp_path, small,
                                                                           llvm_variant):
    out = tmp_path / "seq"
    render_sequence(small, out, frames=2, progress=False)
    with pytest.raises(RenderError, match="different render.*frames"):
        render_sequence(small, out, frames=3, progress=False)
    r = render_sequence(small, out, frames=3, progress=False, overwrite=True)
    assert r.rendered == 3 and len(list((out / "images").iterdir())) == 3


def test_a_run_stopped_while_it_wrote_the_first_metadata_resumes(tmp_path, small, llvm_variant):
    """Stopped inside the first atomic write: the folder holds only that write's temporary and
    the empty images/ folder, which is no one else's dataset."""
    out = tmp_path / "seq"
    (out / "images").mkdir(parents=True)
    (out / ".metadata.json.tmp-12345").write_text("{")
    r = render_sequence(small, out, frames=1, progress=False)
    assert r.rendered == 1
    assert not any(p.name.startswith(".") for p in out.iterdir())


def test_a_folder_with_images_but_no_dataset_is_not_used(tmp_path, small):
    (tmp_path / "images").mkdir()
    (tmp_path / "images" / "000000.png").write_bytes(b"not ours")
    with pytest.raises(RenderError, match="not empty"):
        render_sequence(small, tmp_path, frames=1, progress=False)
    assert (tmp_path / "images" / "000000.png").read_bytes() == b"not ours"


def test_a_folder_with_other_files_is_not_used(tmp_path, small):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(RenderError, match="not empty"):
        render_sequence(small, tmp_path, frames=1, progress=False)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_frames_picks_frames_spread_over_the_trajectory(tmp_path, small, llvm_variant):
    out = tmp_path / "seq"
    render_sequence(small, out, frames=3, progress=False)
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert [f["trajectory_frame"] for f in frames] == [0, (len(small.trajectory) - 1) // 2,
                                                      len(small.trajectory) - 1]
    assert [f["index"] for f in frames] == [0, 1, 2]


@pytest.mark.parametrize("bad,match", [({"quality": "fancy"}, "quality"),
                                       ({"frames": 0}, "frames"), ({"spp": -1}, "spp")])
def test_bad_render_arguments_name_the_option(tmp_path, small, bad, match):
    with pytest.raises(RenderError, match=match):
        render_sequence(small, tmp_path / "x", progress=False, **bad)


def test_atomic_write_leaves_no_partial_file_when_the_rename_fails(tmp_path, monkeypatch):
    target = tmp_path / "a.png"

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_bytes(target, b"x" * 1000)
    assert list(tmp_path.iterdir()) == []


def test_sensor_noise_and_blur_are_seeded_and_change_the_image(tmp_path, llvm_variant):
    plain = scenes.load(small_scene_dict())
    noisy = scenes.load(small_scene_dict(noise_sigma=0.02))
    blurred = scenes.load(small_scene_dict(blur_subframes=4, shutter=1.0))
    imgs = {}
    for name, s in (("plain", plain), ("noisy", noisy), ("noisy2", noisy), ("blurred", blurred)):
        render_sequence(s, tmp_path / name, frames=2, progress=False)
        imgs[name] = cv2.imread(str(tmp_path / name / "images/000001.png"), cv2.IMREAD_UNCHANGED)
    d = imgs["noisy"].astype(float) - imgs["plain"]
    assert 3 < d.std() < 7  # 0.02 of full scale = 5.1 DN
    assert np.array_equal(imgs["noisy"], imgs["noisy2"])
    assert not np.array_equal(imgs["blurred"], imgs["plain"])
    # blur smooths: fewer strong gradients
    g = lambda im: np.abs(np.diff(im.astype(float), axis=1)).mean()  # noqa: E731
    assert g(imgs["blurred"]) < g(imgs["plain"])


def test_distorted_images_put_the_tags_at_the_distorted_ground_truth(tmp_path, llvm_variant):
    from .conftest import detect_tags, preset_dict

    d = preset_dict("paper-crossing")
    d["camera"]["distortion"] = {"k1": -0.15, "k2": 0.02}
    s = scenes.load(d)
    out = tmp_path / "dist"
    render_sequence(s, out, frames=2, progress=False)
    cam = json.loads((out / "camera.json").read_text())
    assert cam["distortion"]["k1"] == -0.15 and len(cam["distortion"]["coefficients"]) == 5
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    for fr in frames:
        gray = cv2.imread(str(out / fr["image"]), cv2.IMREAD_UNCHANGED)
        found = detect_tags(gray)
        assert set(found) == {int(k) for k in fr["tags"]}
        for k, g in fr["tags"].items():
            # the detector fits straight edges to slightly curved ones: allow a little more
            assert np.linalg.norm(found[int(k)]["center"] - g["center_px"]) < 0.3


def test_dataset_jobs_are_self_contained_and_failures_are_named(tmp_path, llvm_variant):
    import pickle

    from render import RenderJob, render_datasets
    from render.dataset import plan_jobs

    jobs = plan_jobs(["paper-crossing", "paper-crossing"], tmp_path, frames=1)
    assert [j.out_dir.rsplit("/", 1)[1] for j in jobs] == ["paper-crossing", "paper-crossing-2"]
    assert pickle.loads(pickle.dumps(jobs[0])) == jobs[0] and isinstance(jobs[0], RenderJob)
    with pytest.raises(scenes.SceneError, match="no-such-scene"):
        plan_jobs(["paper-crossing", "no-such-scene"], tmp_path)
    (tmp_path / "paper-crossing").mkdir()
    (tmp_path / "paper-crossing" / "mine.txt").write_text("x")  # not a dataset: refused
    with pytest.raises(RenderError, match="1 of 2 sequences failed: paper-crossing:"):
        render_datasets(["paper-crossing", "obtuse-crossing"], tmp_path, frames=1, progress=False)
    index = json.loads((tmp_path / "datasets.json").read_text())
    assert len(index["sequences"]) == 1 and len(index["failed"]) == 1
