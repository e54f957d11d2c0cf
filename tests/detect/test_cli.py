"""``p3p detect DIR`` end to end on a folder in the format ``p3p render`` writes."""

import json
import shutil

import numpy as np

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


def test_p3p_detect_with_the_aruco_backend_and_options(dataset_dir, tmp_path, capsys):
    d = tmp_path / "ds"
    shutil.copytree(dataset_dir, d)
    assert main(["detect", str(d), "--backend", "aruco", "--no-progress",
                 "--output", str(tmp_path / "aruco.jsonl")]) == 0
    assert (tmp_path / "aruco.jsonl").exists()
    assert main(["detect", str(d), "--decimate", "1", "--no-refine-edges", "--no-progress"]) == 0
    assert main(["detect", str(d), "--preset", "library", "--blur", "0.8", "--subpixel", "edges",
                 "--no-progress"]) == 0
    assert main(["detect", str(d), "--regions", "--full-every", "2", "--no-progress"]) == 0
    assert main(["detect", str(d), "--backend", "aruco", "--decimate", "2"]) == 2
    assert "apply to the apriltag backend only" in capsys.readouterr().err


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
