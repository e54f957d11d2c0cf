"""``p3p detect DIR`` end to end on a folder in the format ``p3p render`` writes."""

import json
import shutil

import numpy as np
import pytest

from eval.cli import main


def test_p3p_detect_writes_one_line_per_frame_with_accurate_centres(dataset_dir, tmp_path,
                                                                    capsys):
    d = tmp_path / "ds"
    shutil.copytree(dataset_dir, d)
    (d / "detections.jsonl").unlink(missing_ok=True)
    assert main(["detect", str(d)]) == 0
    out, err = capsys.readouterr()
    assert "4 frames, 4 usable" in out
    assert "detect" in err  # the progress bar
    lines = [json.loads(s) for s in (d / "detections.jsonl").read_text().splitlines()]
    truth = [json.loads(s) for s in (d / "frames.jsonl").read_text().splitlines()]
    assert len(lines) == len(truth) == 4
    errors = []
    for got, gt in zip(lines, truth):
        assert got["index"] == gt["index"] and got["image"] == gt["image"] and got["usable"]
        assert sorted(got["tags"]) == ["0", "1", "2"]
        for key, tag in got["tags"].items():
            errors.append(np.subtract(tag["center_px"], gt["tags"][key]["center_px"]))
            assert np.abs(np.subtract(tag["corners_px"], gt["tags"][key]["corners_px"])).max() < 0.2
    assert np.sqrt(np.mean(np.sum(np.square(errors), axis=1))) <= 0.03


@pytest.fixture
def built(monkeypatch):
    """What ``p3p detect`` builds: each backend's (name, options) and each region tracker's
    full_every, recorded on the way to the real classes (detection itself is unchanged)."""
    import detect.detector as detector
    import detect.sequence as sequence

    seen = {"backends": [], "regions": []}
    for name, cls in list(detector.BACKENDS.items()):
        def record(family, _cls=cls, _name=name, **options):
            seen["backends"].append((_name, options))
            return _cls(family, **options)
        monkeypatch.setitem(detector.BACKENDS, name, record)
    real_roi = sequence.RoiDetector

    def roi(detectors, control_ids=None, **kw):
        seen["regions"].append(kw.get("full_every"))
        return real_roi(detectors, control_ids, **kw)
    monkeypatch.setattr(sequence, "RoiDetector", roi)
    return seen


def _usable_frames(path):
    return sum(json.loads(s)["usable"] for s in path.read_text().splitlines())


@pytest.mark.parametrize("argv,backend,options,regions", [
    (["--backend", "aruco", "--output", "{tmp}/aruco.jsonl"], "aruco",
     {"refinement": "template"}, []),
    (["--decimate", "1", "--no-refine-edges"], "apriltag",
     {"decimate": 1.0, "blur": 0.6, "refine_edges": False, "subpixel": "template"}, []),
    (["--preset", "library", "--blur", "0.8", "--subpixel", "edges"], "apriltag",
     {"blur": 0.8, "subpixel": "edges"}, []),
    (["--regions", "--full-every", "2", "--threads", "2"], "apriltag",
     {"decimate": 1.5, "blur": 0.6, "refine_edges": True, "subpixel": "template", "threads": 2},
     [2]),
])
def test_p3p_detect_options_reach_the_detector(dataset_dir, tmp_path, built, argv, backend,
                                               options, regions):
    d = tmp_path / "ds"
    shutil.copytree(dataset_dir, d)
    (d / "detections.jsonl").unlink(missing_ok=True)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(["detect", str(d), "--no-progress", *argv]) == 0
    assert built["backends"] and all(b == (backend, options) for b in built["backends"])
    assert built["regions"] == regions
    out = tmp_path / "aruco.jsonl" if backend == "aruco" else d / "detections.jsonl"
    assert _usable_frames(out) == 4  # and the detector so built found the tags


def test_p3p_detect_refuses_apriltag_options_for_aruco(dataset_dir, tmp_path, capsys, built):
    d = tmp_path / "ds"
    shutil.copytree(dataset_dir, d)
    assert main(["detect", str(d), "--backend", "aruco", "--decimate", "2"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == ("p3p detect: --decimate, --blur, --no-refine-edges, --subpixel and "
                           "--threads apply to the apriltag backend only")
    assert built["backends"] == []  # refused before any detector was built


def test_p3p_detect_on_a_users_own_images_needs_only_camera_json(dataset_dir, tmp_path, capsys):
    d = tmp_path / "mine"
    d.mkdir()
    shutil.copy(dataset_dir / "camera.json", d)
    for p in sorted((dataset_dir / "images").glob("*.png"))[:2]:
        shutil.copy(p, d / f"shot_{p.name}")
    assert main(["detect", str(d), "--no-progress"]) == 0
    lines = [json.loads(s) for s in (d / "detections.jsonl").read_text().splitlines()]
    assert [x["image"] for x in lines] == ["shot_000000.png", "shot_000001.png"]
    assert all(x["usable"] and sorted(x["tags"]) == ["0", "1", "2"] for x in lines)


def test_p3p_detect_errors_are_one_line_and_exit_code_2(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("p3p detect: ") and "\n" not in err and "Traceback" not in err
    (tmp_path / "images").mkdir()
    assert main(["detect", str(tmp_path)]) == 2
    assert "camera.json does not exist" in capsys.readouterr().err
