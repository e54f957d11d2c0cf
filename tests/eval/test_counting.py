"""What the metrics count, end to end: a method on the ghost solution makes ghost events in
metrics.json and the printed table; a coasting frame is a lost frame; ``p3p demo`` prints what
its trackers did."""

import json

import numpy as np

from eval.cli import main
from eval.demo import run_demo
from eval.metrics import GHOST_MIN_FRAMES, SAME_SOLUTION_R, evaluate, method_errors, summarise
from eval.sequence import read_control_tags, read_groundtruth
from eval.tracking import read_estimates, write_estimates
from track import DangerCylinder, solve_p3p
from track.testing import bearings


def _ghost_run(gt, points, frames):
    """(first frame, per-frame ghost centre or None): the first run of ``frames`` consecutive
    frames with another exact-bearing P3P solution more than 2 SAME_SOLUTION_R from the truth,
    found here with solve_p3p on the ground truth's own bearings."""
    radius = DangerCylinder(points).radius
    B = bearings(points, gt.C_world, gt.R_world_cam)
    sol = solve_p3p(B, np.broadcast_to(points, B.shape), method="gao-chen")
    ghost = [None] * len(gt)
    for k in range(len(gt)):
        C = sol.C_world[k][sol.valid[k]]
        d = np.linalg.norm(C - gt.C_world[k], axis=1)
        if len(C) > 1 and d.min() < 1e-6 * radius and (d > 2 * SAME_SOLUTION_R * radius).any():
            ghost[k] = C[np.argmax(np.where(d > 2 * SAME_SOLUTION_R * radius, -d, -np.inf))]
    for k in range(len(gt) - frames):
        if all(g is not None for g in ghost[k:k + frames]):
            return k, ghost
    raise AssertionError("no stretch of frames with a separate second solution")


def test_a_method_on_the_ghost_makes_ghost_events_in_the_metrics_and_the_table(dataset_copy,
                                                                                capsys):
    gt = read_groundtruth(dataset_copy)
    points = read_control_tags(dataset_copy).points_world
    n = GHOST_MIN_FRAMES + 2
    start, ghost = _ghost_run(gt, points, 2 * n + 2)
    records = read_estimates(dataset_copy, "rieck")
    # two stretches on the ghost: one long enough to be an event, one a frame too short
    for k in [*range(start, start + n), *range(start + n + 2, start + n + 1 + GHOST_MIN_FRAMES)]:
        records[k] = dict(records[k], C_world=ghost[k].tolist(), event="basic")
    write_estimates(dataset_copy / "estimates", "on-ghost", records)
    assert main(["eval", str(dataset_copy), "--methods", "rieck", "on-ghost",
                 "--no-screenshots"]) == 0
    metrics = json.loads((dataset_copy / "metrics.json").read_text())["methods"]
    assert metrics["on-ghost"]["ghost_events"] == 1
    assert metrics["on-ghost"]["frames_on_ghost"] == n + GHOST_MIN_FRAMES - 1
    assert metrics["rieck"]["ghost_events"] == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()
            if line.split() and line.split()[0] in ("rieck", "on-ghost")}
    assert rows["on-ghost"][5] == "1" and rows["rieck"][5] == "0"  # the table's ghosts column


def test_a_coasting_frame_counts_as_lost(tracked_dataset):
    gt = read_groundtruth(tracked_dataset)
    points = read_control_tags(tracked_dataset).points_world
    ev = evaluate(tracked_dataset, ["rieck"])
    base = ev.metrics["methods"]["rieck"]
    records = read_estimates(tracked_dataset, "rieck")
    B = bearings(points, gt.C_world, gt.R_world_cam)
    sol = solve_p3p(B, np.broadcast_to(points, B.shape), method="gao-chen")
    sols = [sol.C_world[k][sol.valid[k]] for k in range(len(gt))]
    true_idx = np.array([np.argmin(np.linalg.norm(s - c, axis=1)) for s, c in
                         zip(sols, gt.C_world)])
    radius = DangerCylinder(points).radius
    # frame 5 keeps frame 4's pose (a coast); frame 6 is a basic step that happens to give the
    # same pose: only the coast is lost
    records[5] = dict(records[4], index=records[5]["index"], timestamp=records[5]["timestamp"],
                      event="coast")
    records[6] = dict(records[6], event="basic")
    e = method_errors("rieck", records, gt, sols, true_idx, radius)
    assert e.lost[5] and not e.lost[6] and not e.lost[4]
    assert np.isnan(e.position[5]) and np.isnan(e.rotation_deg[5])
    assert summarise(e, gt.cylinder_distance / radius)["frames_lost"] == base["frames_lost"] + 1


def test_p3p_demo_prints_each_trackers_run(capsys):
    assert main(["demo", "--frames", "60"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("Simulated crossing of the danger cylinder: 60 frames")
    assert "bearing noise 0 rad" in out[0]
    dist, results = run_demo(frames=60)
    rows = {line.split()[0]: line.split() for line in out[3:6]}
    assert list(rows) == ["rieck", "rieck-paper", "rieck-basic"]
    for r in results:
        cols = rows[r.name]
        assert float(cols[1]) == float(f"{np.median(r.errors_R):.2e}")
        assert float(cols[2]) == float(f"{r.errors_R.max():.2e}")
        assert int(cols[4]) == int((r.errors_R > 0.1).sum())
        assert int(cols[5]) == int(r.locked.sum()) and int(cols[6]) == r.exits
        # an exit is what ends a lock: as many exits as locked-to-unlocked steps
        assert r.exits == int(np.sum(r.locked[:-1] & ~r.locked[1:]))
    # on exact bearings the path crosses the cylinder twice and grazes it: the full tracker
    # locks and leaves and is never 0.1 R off; the paper's algorithm as printed (no prediction)
    # leaves this fast crossing on the ghost
    assert int(rows["rieck"][4]) == 0 and int(rows["rieck"][5]) > 0 and int(rows["rieck"][6]) >= 2
    assert int(rows["rieck-paper"][4]) > 0
    assert int(rows["rieck-basic"][5]) == 0  # no lock without lock-onto-cylinder


def test_p3p_demo_noise_follows_the_seed(capsys):
    tables = []
    for seed in (3, 3, 4):
        assert main(["demo", "--frames", "30", "--noise", "1e-4", "--seed", str(seed)]) == 0
        out = capsys.readouterr().out
        assert "bearing noise 0.0001 rad" in out
        tables.append(out.splitlines()[3:6])
    assert tables[0] == tables[1] and tables[0] != tables[2]
