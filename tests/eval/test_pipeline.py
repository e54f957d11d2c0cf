"""The tracking and evaluation stages end to end on a small rendered crossing."""

import json

import numpy as np
import pytest

from eval.cli import main
from eval.metrics import evaluate, ghost_events
from eval.pipeline import evaluate_and_report
from eval.tracking import read_estimates, track_sequence


def test_rieck_tracks_the_rendered_crossing_without_ghost_events(tracked_dataset):
    ev = evaluate(tracked_dataset)
    m = ev.metrics["methods"]["rieck"]
    assert m["ghost_events"] == 0
    assert m["frames_lost"] == 0
    far = np.abs(ev.distance_R) > 0.1
    assert np.median(ev.errors["rieck"].position[far]) / ev.radius < 0.02
    assert m["by_cylinder_distance"]["beyond_0.05R"]["frames"] > 0


def test_every_output_file_exists_and_parses(dataset_copy):
    ev, metrics, report, pictures = evaluate_and_report(dataset_copy, screenshots=False)
    assert pictures is None
    data = json.loads(metrics.read_text())
    for name in ("rieck", "rieck-basic"):
        m = data["methods"][name]
        for key in ("position_error_median", "position_error_p95", "rotation_error_median_deg",
                    "ghost_events", "frames_locked", "frames_lost"):
            assert key in m
        assert set(m["by_cylinder_distance"]) == {"within_0.01R", "0.01R_to_0.05R",
                                                  "beyond_0.05R"}
        rows = read_estimates(dataset_copy, name)
        assert len(rows) == len(ev.gt)
        tum = (dataset_copy / "estimates" / f"{name}.txt").read_text().splitlines()
        assert len(tum) == sum(r["C_world"] is not None for r in rows)
        for line in tum:
            cols = [float(v) for v in line.split(" ")]
            assert len(cols) == 8 and abs(np.linalg.norm(cols[4:]) - 1) < 1e-6
    text = report.read_text()
    assert "| rieck |" in text
    weak = text.split("## Near the cylinder: the weak direction")[1].split("## ")[0]
    assert "| rieck | " in weak and "| rieck-basic | " in weak
    for png in ("error_by_frame", "error_by_distance", "trajectories"):
        path = dataset_copy / "plots" / f"{png}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"plots/{png}.png" in text


def test_tum_estimates_load_with_evo(tracked_dataset):
    # evo is in the dev extra: without it this fails, it does not skip.
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(str(tracked_dataset / "estimates/rieck.txt"))
    # evo's poses (camera-to-world) are the method's own estimates
    records = [r for r in read_estimates(tracked_dataset, "rieck") if r["C_world"] is not None]
    assert traj.num_poses == len(records) > 0
    assert np.allclose(traj.timestamps, [r["timestamp"] for r in records])
    T = np.stack(traj.poses_se3)
    assert np.allclose(T[:, :3, 3], [r["C_world"] for r in records], atol=1e-9)
    assert np.allclose(T[:, :3, :3], [r["R_world_cam"] for r in records], atol=1e-6)


def test_each_stage_rerun_alone_gives_the_same_outputs(dataset_copy):
    first = {p.name: p.read_bytes() for p in (dataset_copy / "estimates").iterdir()}
    track_sequence(dataset_copy, ["rieck", "rieck-basic"], init="gt", progress=False)
    again = {p.name: p.read_bytes() for p in (dataset_copy / "estimates").iterdir()}
    assert first == again
    evaluate_and_report(dataset_copy, screenshots=False)
    m1 = (dataset_copy / "metrics.json").read_bytes()
    r1 = (dataset_copy / "report.md").read_bytes()
    assert main(["eval", str(dataset_copy), "--no-screenshots"]) == 0
    assert (dataset_copy / "metrics.json").read_bytes() == m1
    assert (dataset_copy / "report.md").read_bytes() == r1


def test_tag_initialisation_finds_the_true_solution(dataset_copy):
    track_sequence(dataset_copy, ["rieck"], init="tag", progress=False)
    ev = evaluate(dataset_copy, ["rieck"])
    assert ev.metrics["methods"]["rieck"]["frames_lost"] == 0
    assert ev.errors["rieck"].position[0] / ev.radius < 0.05


def test_ghost_events_need_three_frames():
    g = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1], bool)
    assert ghost_events(g) == [(4, 7), (9, 13)]


def run_cli(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err
    return code, err


def test_bad_input_is_one_clear_line(tmp_path, capsys, dataset_copy):
    code, err = run_cli(capsys, "track", str(tmp_path / "nowhere"))
    assert code == 2 and err.count("\n") == 1 and "does not exist" in err
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "camera.json").write_text((dataset_copy / "camera.json").read_text())
    code, err = run_cli(capsys, "track", str(partial))
    assert code == 2 and err.count("\n") == 1 and "p3p detect" in err
    code, err = run_cli(capsys, "track", str(dataset_copy), "--methods", "no-such-method")
    assert code == 2 and "unknown method 'no-such-method'" in err and "rieck" in err
    code, err = run_cli(capsys, "eval", str(partial))
    assert code == 2 and err.count("\n") == 1
    bad_scene = tmp_path / "bad.toml"
    bad_scene.write_text('name = "bad"\n[layout]\nkind = "circle"\nradius_m = -1\n')
    code, err = run_cli(capsys, "run", "--scene", str(bad_scene), "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err


def test_one_bad_detection_record_loses_that_frame_only(dataset_copy):
    """A non-finite tag centre in one line of detections.jsonl: that frame is lost with its
    reason, every other frame is tracked."""
    import json

    from eval.cli import main
    from eval.tracking import read_estimates

    path = dataset_copy / "detections.jsonl"
    lines = path.read_text().splitlines()
    rec = json.loads(lines[5])
    first = sorted(rec["tags"])[0]
    rec["tags"][first]["center_px"] = [float("nan"), 100.0]
    lines[5] = json.dumps(rec)
    path.write_text("\n".join(lines) + "\n")
    assert main(["track", str(dataset_copy), "--methods", "rieck-basic", "--init", "gt",
                 "--no-progress"]) == 0
    rows = read_estimates(dataset_copy, "rieck-basic")
    assert rows[5]["state"] == "lost" and "bad detection record" in rows[5]["reason"]
    assert all(r["C_world"] is not None for i, r in enumerate(rows) if i != 5)


def test_p3p_track_refuses_a_folder_another_process_writes(dataset_copy, capsys):
    """One writer per dataset folder: a live holder's lock refuses p3p track in one line;
    p3p eval, a reader, needs no lock."""
    import json
    import socket
    import subprocess
    import sys

    from eval.cli import main
    from render.lock import LOCK_NAME

    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (dataset_copy / LOCK_NAME).write_text(json.dumps({
            "host": socket.gethostname(), "pid": sleeper.pid, "command": "p3p render",
            "started": "2026-01-01 00:00:00"}))
        assert main(["track", str(dataset_copy), "--methods", "rieck-basic", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "is being written by p3p render" in err and len(err.strip().splitlines()) == 1
        assert main(["eval", str(dataset_copy)]) == 0
    finally:
        sleeper.kill()
        sleeper.wait()
