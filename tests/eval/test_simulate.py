"""``p3p simulate``: the paper's simulations (Rieck, sections 5.3-5.4) on a few trials."""

import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from eval.cli import build_parser, main
from eval.errors import EvalError
from eval.simulate import (COSTOL, canonical_to_world, cylinder_distance, exact_bearings,
                           grunert_nearest, grunert_positions, grunert_tracker, grunert_with_lock,
                           lock_points, paper_frame_constants, sample_band, sample_near, simulate)
from track import DangerCylinder
from track.conventions import cosines_from_bearings
from track.solvers import solve_p3p
from track.testing import points_on_circle

TRIALS = 20_000


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("simulate")
    return simulate(trials=TRIALS, seed=3, out_dir=out, progress=False), out


def row(result, start):
    hits = [r for r in result["rows"] if r["quantity"].startswith(start)]
    assert hits, f"no row starting with {start!r}"
    return hits[0]


#: What Rieck reports in section 5.4, by the quantity it measures (the paper's text, not this
#: module's constants).
PAPER_SECTION_5_4 = {
    "COSTOL 5e-4: lockings %, cam 0.00-0.01": 88.0,
    "COSTOL 5e-4: mean error of those lockings, cam 0.00-0.01": 0.014,
    "COSTOL 5e-4: lockings %, cam 0.03-0.04": 57.0,
    "COSTOL 5e-4: mean error of those lockings, cam 0.03-0.04": 0.075,
    "Grunert (nearest prev): mean error": 0.04,
    "Grunert with locking: mean error": 0.01,
}


def test_json_has_rows_of_quantity_ours_and_paper(run):
    result, out = run
    doc = json.loads((out / "simulate.json").read_text())
    assert doc["trials"] == TRIALS and doc["seed"] == 3
    assert doc["rows"] and len(doc["rows"]) == len(result["rows"])
    for r, mine in zip(doc["rows"], result["rows"]):
        assert set(r) == {"quantity", "ours", "paper"}
        assert r["quantity"] == mine["quantity"] and r["paper"] == mine["paper"]
        # the file holds the run's numbers; an empty bin (NaN) is written as null
        if math.isnan(mine["ours"]):
            assert r["ours"] is None
        else:
            assert r["ours"] == mine["ours"]
        if "%" in r["quantity"] and r["ours"] is not None:
            assert 0.0 <= r["ours"] <= 100.0
        if r["paper"] is None:
            assert "paper:" in r["quantity"]  # says that the paper gives no number
    # each of the paper's numbers stands beside the quantity it measures, and no other
    for start, value in PAPER_SECTION_5_4.items():
        hits = [r for r in doc["rows"] if r["quantity"].startswith(start)]
        assert hits and all(r["paper"] == value for r in hits), start
    reported = {r["paper"] for r in doc["rows"] if r["paper"] is not None}
    assert reported == set(PAPER_SECTION_5_4.values())


def test_lock_rate_falls_with_the_cameras_distance_to_the_cylinder(run):
    result, _ = run
    for series in result["curves"]["fig5"]["series"].values():
        pct = series["percent"]
        assert pct[0] > pct[-1] + 3.0
        assert all(0.0 <= p <= 100.0 for p in pct)
    rates = [row(result, f"Fig 5: lockings %, cam {b}")["ours"]
             for b in ("0.00-0.01", "0.01-0.02", "0.02-0.03", "0.03-0.04")]
    assert rates == sorted(rates, reverse=True)


def test_a_looser_costol_locks_more_often(run):
    result, _ = run
    near = row(result, "COSTOL 5e-4: lockings %, cam 0.00-0.01, prev")["ours"]
    assert near > row(result, "Fig 5: lockings %, cam 0.00-0.01")["ours"]


def test_the_costol_sweep_repeats_the_trackers_own_lock_decision(run):
    assert run[0]["counts"]["lock_decision_differences"] == 0


def test_locked_estimates_are_no_nearer_than_the_cameras_distance(run):
    # A locked estimate lies on the cylinder, so its error is at least the camera's distance
    # |d| to it. Cameras are uniform in volume in a band 0.04 R wide at radius 1, so |d| is
    # uniform on each 0.01-wide bin [lo, hi] to within 4 %; of a bin's cameras a share L locks
    # (Figure 5). Even if the locked ones were the nearest, their mean |d| would be
    # lo + (hi - lo) L / 2; the sample mean over >= 500 trials is within 5 % of that.
    result, _ = run
    for lo, hi in ((0.0, 0.01), (0.03, 0.04)):
        b = f"{lo:.2f}-{hi:.2f}"
        share = row(result, f"Fig 5: lockings %, cam {b}")["ours"] / 100
        bound = lo + 0.95 * (hi - lo) * share / 2
        assert row(result, f"Fig 8: mean error of lockings, cam {b}")["ours"] >= bound


def test_the_plots_exist_and_are_png(run):
    result, out = run
    names = {"fig5_lockings.png", "fig6_unlocked.png", "fig7_two_iterations.png",
             "fig8_locked.png", "fig9_exit.png", "grunert_locking.png"}
    assert names <= {p.name for p in out.iterdir()}
    images = {}
    for name in names:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        img = plt.imread(out / name)[..., :3]
        assert img.shape[0] > 200 and img.shape[1] > 200
        # a plot, not a blank canvas: axes, text and coloured curves give many colours, and
        # most of the picture is background
        colours = np.unique((img[::3, ::3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
        assert len(colours) > 50, name
        assert 0.01 < np.mean(np.any(img < 0.9, axis=-1)) < 0.9, name
        images[name] = img
    # six different pictures, not one written six times
    shapes = {k: v.shape for k, v in images.items()}
    for a in names:
        for b in names:
            if a < b and shapes[a] == shapes[b]:
                assert not np.array_equal(images[a], images[b]), (a, b)
    assert sorted(map(str, result["files"])) == sorted(str(out / n) for n in
                                                      names | {"simulate.json"})


def test_grunert_with_locking_beats_grunert_near_the_cylinder(run):
    result, _ = run
    plain = row(result, "Grunert (nearest prev): mean error")["ours"]
    locked = row(result, "Grunert with locking: mean error")["ours"]
    assert locked < plain
    g = result["curves"]["grunert"]
    assert g["Grunert with locking"]["mean"][0] < g["Grunert"]["mean"][0]


def test_the_same_seed_gives_the_same_numbers_and_another_seed_others():
    a = simulate(trials=3000, seed=7, progress=False)
    b = simulate(trials=3000, seed=7, progress=False)
    c = simulate(trials=3000, seed=8, progress=False)
    ours = [[r["ours"] for r in x["rows"]] for x in (a, b, c)]
    np.testing.assert_array_equal(ours[0], ours[1])
    assert not np.array_equal(np.nan_to_num(ours[0]), np.nan_to_num(ours[2]))
    assert "files" not in a  # nothing written without out_dir


def test_samples_lie_where_the_paper_puts_them():
    rng = np.random.default_rng(0)
    P0 = sample_band(rng, 5000)
    C1 = sample_near(rng, P0, 0.1)
    C2 = sample_near(rng, C1, 0.1, distance=(0.04, 0.1))
    assert np.abs(cylinder_distance(P0)).max() <= 0.04
    assert np.abs(cylinder_distance(C1)).max() <= 0.04
    assert np.linalg.norm(C1 - P0, axis=1).max() <= 0.1
    d2 = np.abs(cylinder_distance(C2))
    assert d2.min() >= 0.04 and d2.max() <= 0.1
    for P in (P0, C1, C2):
        assert P[:, 2].min() >= 1.0 and P[:, 2].max() <= 4.0


def test_fast_grunert_positions_are_solve_p3ps_solutions():
    points = points_on_circle()
    cyl = DangerCylinder(points)
    rng = np.random.default_rng(1)
    C = sample_band(rng, 300, band=0.3)
    B = exact_bearings(points, cyl.to_world(C))
    from track.tracker.basic import basic_iteration

    c = cosines_from_bearings(B)
    pos, ok = grunert_positions(c, cyl.canonical)
    ref = solve_p3p(B, points, method="grunert")
    for i in range(len(C)):
        ours = pos[i][ok[i]]
        theirs = cyl.to_canonical(ref.C_world[i][ref.valid[i]])
        theirs = theirs[theirs[:, 2] > 0]
        assert len(ours) >= len(theirs)
        # every solution of solve_p3p is one of ours: ours are unrefined roots of the quartic,
        # so polish each by Newton steps on the same cosines before comparing
        polished = np.array([basic_iteration(*q, *c[i], cyl.canonical, steps=6)[:3]
                             for q in ours])
        for p in theirs:
            assert np.linalg.norm(polished - p, axis=1).min() < 1e-7
    # and the true camera is always among ours (to the accuracy of an unrefined quartic)
    est, found = grunert_nearest(cosines_from_bearings(B), C, cyl.canonical)
    assert found.all() and np.abs(est - C).max() < 1e-4


def test_grunert_with_lock_locks_exactly_on_the_cylinder():
    points = points_on_circle()
    cyl = DangerCylinder(points)
    phi = np.linspace(-3.0, 3.0, 50)
    C = np.stack([np.cos(phi), np.sin(phi), np.linspace(1.0, 4.0, 50)], axis=1)
    prev = C * np.array([1.01, 1.01, 1.0])
    cos = cosines_from_bearings(exact_bearings(points, cyl.to_world(C)))
    est, locked = grunert_with_lock(cos, prev, cyl.canonical)
    assert locked.all() and np.abs(est - C).max() < 1e-6
    _, mismatch = lock_points(cos, 1.0, cyl.canonical)
    assert mismatch.max() <= COSTOL
    far = C * np.array([1.2, 1.2, 1.0])  # previous estimate beyond CLOSE: no locking
    _, locked = grunert_with_lock(cos, far, cyl.canonical)
    assert not locked.any()


def test_tracks_grunert_with_locking_is_the_papers_with_the_lock_refined():
    # track.baselines.SolverTracker(lock=True) against this package's Grunert with locking fed
    # the refined lock point: the same lock decisions and points; elsewhere the same solution,
    # track's Newton-polished, the paper's not
    points = points_on_circle()
    cyl = DangerCylinder(points)
    k = cyl.canonical
    rng = np.random.default_rng(6)
    prev = sample_band(rng, 4000, band=0.01)
    C = sample_near(rng, prev, 0.5, distance=(0.0, 0.02))
    B = exact_bearings(points, canonical_to_world(cyl, C))
    cos = cosines_from_bearings(B)
    j = np.nonzero(np.abs(cylinder_distance(prev)) <= 0.03)[0]
    refined = lock_points(cos[j], np.where(prev[j, 2] >= 0, 1.0, -1.0), k, refine_steps=1)
    est, locked = grunert_with_lock(cos, prev, k, lock=(j, *refined))
    tracked = grunert_tracker(points, canonical_to_world(cyl, prev), B)
    assert 0 < locked.sum() < len(locked)
    np.testing.assert_array_equal(tracked.state == "locked", locked)
    ours = canonical_to_world(cyl, est)
    np.testing.assert_allclose(tracked.C_world[locked], ours[locked], rtol=0, atol=1e-12)
    err_t = np.linalg.norm(tracked.C_world - canonical_to_world(cyl, C), axis=1) / cyl.radius
    err_p = np.linalg.norm(est - C, axis=1)
    assert np.abs(err_t - err_p).max() < 1e-2  # an unpolished pick near a double root
    assert np.mean(err_t) == pytest.approx(np.mean(err_p), rel=1e-6)


def test_each_module_of_the_package_is_small_and_imports_none_that_imports_it():
    import ast
    from pathlib import Path

    import eval.simulate

    folder = Path(eval.simulate.__file__).parent
    deps = {}
    for path in folder.glob("*.py"):
        assert len(path.read_text().splitlines()) <= 500, path.name
        tree = ast.parse(path.read_text())
        deps[path.stem] = {n.module for n in ast.walk(tree)
                           if isinstance(n, ast.ImportFrom) and n.level == 1 and n.module}
    assert {"sampling", "study", "tables", "figures"} <= set(deps)

    def reaches(a, b, seen=()):
        return any(d == b or (d not in seen and reaches(d, b, (*seen, d)))
                   for d in deps.get(a, ()))

    assert not [m for m in deps if reaches(m, m)]


def test_cli_prints_the_table_and_writes_the_outputs(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--trials", "2000", "--seed", "1", "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "ours" in text and "paper" in text and "2000 trials" in text and "simulation" in text
    doc = json.loads((out / "simulate.json").read_text())
    assert doc["trials"] == 2000 and doc["seed"] == 1
    assert (out / "fig5_lockings.png").exists()


def test_cli_rejects_a_bad_trial_count_in_one_line(capsys):
    assert main(["simulate", "--trials", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("p3p simulate: error:") and "\n" not in err


def test_bad_arguments_raise_the_eval_error():
    with pytest.raises(EvalError, match="positive integer"):
        simulate(trials=-5, progress=False)
    with pytest.raises(EvalError, match="seed"):
        simulate(trials=10, seed=-1, progress=False)


def test_help_explains_the_command():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    text = sub.choices["simulate"].format_help()
    for word in ("Rieck", "--trials", "--seed", "--out", "500,000", "simulate.json", "COSTOL"):
        assert word in text


def test_tiny_runs_leave_empty_bins_as_nan_not_errors():
    result = simulate(trials=5, seed=0, progress=False)
    assert all(isinstance(r["ours"], float) for r in result["rows"])
    assert any(math.isnan(r["ours"]) for r in result["rows"])


def test_the_papers_own_frame_locks_exactly_on_the_cylinder_too():
    points = points_on_circle()  # world frame = the paper's frame, t = (4.3, -4.0, -0.3)
    k = paper_frame_constants()
    assert (k.t1, k.t2, k.t3) == (4.3, -4.0, -0.3)
    np.testing.assert_allclose([[k.x1, k.y1], [k.x2, k.y2], [k.x3, k.y3]], points[:, :2],
                               atol=1e-12)
    phi = np.linspace(-3.0, 3.0, 40)
    C = np.stack([np.cos(phi), np.sin(phi), np.linspace(1.0, 4.0, 40)], axis=1)
    cos = cosines_from_bearings(exact_bearings(points, C))
    pts, mismatch = lock_points(cos, 1.0, k)
    assert np.abs(pts - C).max() < 1e-6 and mismatch.max() <= COSTOL


def test_canonical_to_world_is_the_cylinders_own_transform():
    cyl = DangerCylinder(points_on_circle(radius=2.5, center=(0.3, -1.0, 0.7)))
    X = sample_band(np.random.default_rng(2), 1000)
    np.testing.assert_allclose(canonical_to_world(cyl, X), cyl.to_world(X), atol=1e-12)
