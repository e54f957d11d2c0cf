"""``p3p simulate --readings``: each open choice of the paper's text as a switch of the
simulation, checked on small seeded samples or against independent computations."""

import csv
import dataclasses
import math

import numpy as np
import pytest

from eval.cli import build_parser, main
from eval.errors import EvalError
from eval.simulate import (BAND, BASELINE, GRUNERT_MOVE, NUMBER_NAMES, PAPER_NUMBERS, SWITCHES,
                           Reading, canonical_to_world, cosine_mismatch, cylinder_distance,
                           exact_bearings, format_readings, grunert_with_lock, law_coefficients,
                           lock_height, lock_points, paper_frame_constants, parse_reading,
                           reading_lock_points, reading_of, readings_shown, sample_band,
                           sample_near, sample_trials, simulate, simulate_readings)
from track import DangerCylinder
from track.tracker._lock_generated import z_prime_fraction
from track.conventions import cosines_from_bearings
from track.testing import PAPER_T, points_on_circle

TRIALS = 6000
POINTS = points_on_circle()
CYL = DangerCylinder(POINTS)
K = CYL.canonical


def cameras(rng, n, d_lo, d_hi):
    """(n, 3) canonical cameras at |d| in [d_lo, d_hi] (either side), heights 1 to 4."""
    phi = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(d_lo, d_hi, n) * rng.choice([-1.0, 1.0], n)
    return np.stack([(1 + d) * np.cos(phi), (1 + d) * np.sin(phi), rng.uniform(1, 4, n)], 1)


def measured(C_can):
    return cosines_from_bearings(exact_bearings(POINTS, canonical_to_world(CYL, C_can)))


@pytest.fixture(scope="module")
def sweep():
    """Every switch at every level, the lock-point switches and the sampling at two levels
    each (the full sweep is what p3p simulate --readings runs)."""
    return simulate_readings(trials=TRIALS, seed=5, progress=False,
                             levels=dict(z=("least-squares", "printed", "laws 1-2", "previous"),
                                         move=("ball", "pairs"), heights=("both",),
                                         previous_band=(BAND,)))


def value(sweep, column, **switches):
    """One number of the sweep under the baseline reading with ``switches`` changed."""
    want = dataclasses.replace(BASELINE, **switches)
    names = list(sweep["switches"])
    idx = [sweep["switches"][n].index(getattr(want, n)) for n in names]
    sizes = [len(sweep["switches"][n]) for n in names]
    return sweep["values"][np.ravel_multi_index(idx, sizes)][NUMBER_NAMES.index(column)]


# -- the lock point's Z' ------------------------------------------------------------------------
def test_least_squares_z_is_the_trackers_generated_formula():
    rng = np.random.default_rng(0)
    E = [rng.uniform(0.1, 4.0, 200) for _ in range(3)]
    C = [rng.uniform(0.3, 0.99, 200) for _ in range(3)]
    num, den = z_prime_fraction(*E, K.D1, K.D2, K.D3, *C)
    np.testing.assert_allclose(lock_height(E, (K.D1, K.D2, K.D3), C), num / den, rtol=1e-9)


def test_the_printed_z_is_appendix_cs_formula_with_its_signs_restored():
    # Appendix C's Z' as printed, E_j = a_j^2 + b_j^2, minus signs put back where extraction
    # dropped them (each restored sign is the one that makes Z' exact on the cylinder).
    rng = np.random.default_rng(1)
    E1, E2, E3 = (rng.uniform(0.1, 4.0, 100) for _ in range(3))
    C1, C2, C3 = (rng.uniform(0.3, 0.99, 100) for _ in range(3))
    D1, D2, D3 = K.D1, K.D2, K.D3
    num = ((2 * E1 + E2 + E3 - D2 - D3) * (E2 - E3 + D2 - D3) * C1
           - (E1 + 2 * E2 + E3 - D1 - D3) * (E1 - E3 + D1 - D3) * C2
           + 4 * (E1 - E2) * E3 * C1 * C2
           + (E1 + E2 + 2 * E3 - D1 - D2) * (E1 - E2 + D1 - D2) * C3
           - 4 * E2 * (E1 - E3) * C1 * C3 + 4 * E1 * (E2 - E3) * C2 * C3)
    den = 4 * ((E2 - E3 + D2 - D3) * C1 - (E1 - E3 + D1 - D3) * C2 + (E1 - E2) * C1 * C2
               + (E1 - E2 + D1 - D2) * C3 - (E1 - E3) * C1 * C3 + (E2 - E3) * C2 * C3)
    got = lock_height([E1, E2, E3], (D1, D2, D3), [C1, C2, C3], "printed")
    np.testing.assert_allclose(got, -num / den, rtol=1e-9)


@pytest.mark.parametrize("z", ["least-squares", "printed", "laws 1-2", "laws 2-3", "laws 3-1"])
def test_every_z_is_exact_on_the_cylinder_and_they_differ_off_it(z):
    rng = np.random.default_rng(2)
    on = cameras(rng, 100, 0.0, 0.0)
    pts, lc = reading_lock_points(measured(on), 1.0, K, z)
    assert np.abs(pts - on).max() < 1e-6
    off = cameras(rng, 300, 0.02, 0.04)
    cos = measured(off)
    ours, _ = reading_lock_points(cos, 1.0, K, z)
    base, _ = reading_lock_points(cos, 1.0, K, "least-squares")
    if z != "least-squares":
        assert np.median(np.abs(ours[:, 2] - base[:, 2])) > 1e-5
    # the heights differ, the points on the circle (t') do not
    np.testing.assert_allclose(ours[:, :2], base[:, :2], atol=1e-12)


def test_the_previous_z_keeps_the_previous_estimates_height():
    rng = np.random.default_rng(3)
    C = cameras(rng, 50, 0.0, 0.02)
    prev_z = rng.uniform(1.0, 4.0, 50)
    pts, _ = reading_lock_points(measured(C), 1.0, K, "previous", Z_previous=prev_z ** 2)
    np.testing.assert_allclose(pts[:, 2], prev_z, rtol=1e-12)
    with pytest.raises(EvalError, match="previous estimate's Z"):
        reading_lock_points(measured(C), 1.0, K, "previous")


def test_law_coefficients_vanish_at_the_cameras_height():
    rng = np.random.default_rng(4)
    C = cameras(rng, 100, 0.0, 0.04)
    c = measured(C)
    E = [(C[:, 0] - x) ** 2 + (C[:, 1] - y) ** 2 for x, y in ((K.x1, K.y1), (K.x2, K.y2),
                                                               (K.x3, K.y3))]
    Z = C[:, 2] ** 2
    for a, b, g in zip(*law_coefficients(E, (K.D1, K.D2, K.D3), [c[:, j] ** 2 for j in range(3)])):
        assert np.abs(a * Z * Z + b * Z + g).max() < 1e-9 * np.abs(g).max()


# -- the frame ----------------------------------------------------------------------------------
def test_a_cyclic_relabelling_of_the_papers_frame_only_swaps_the_pairwise_z():
    t = np.array(PAPER_T)
    k = paper_frame_constants(t)
    k_cycled = paper_frame_constants(np.roll(t, -1))  # points 2, 3, 1 become 1, 2, 3
    rng = np.random.default_rng(5)
    C = cameras(rng, 200, 0.01, 0.04)
    cos = cosines_from_bearings(exact_bearings(points_on_circle(t), C))
    cos_cycled = np.roll(cos, -1, axis=1)
    for z, z_cycled in (("least-squares", "least-squares"), ("printed", "printed"),
                        ("laws 2-3", "laws 1-2"), ("laws 3-1", "laws 2-3")):
        a, _ = reading_lock_points(cos, 1.0, k, z)
        b, _ = reading_lock_points(cos_cycled, 1.0, k_cycled, z_cycled)
        np.testing.assert_allclose(a, b, atol=1e-8)


def test_the_papers_frame_moves_the_lock_point_off_the_cylinder_only():
    rng = np.random.default_rng(6)
    C = cameras(rng, 300, 0.02, 0.04)
    C_w = canonical_to_world(CYL, C)
    cos = cosines_from_bearings(exact_bearings(POINTS, C_w))
    ours, _ = reading_lock_points(cos, 1.0, K)
    paper, _ = reading_lock_points(cos, np.sign(C_w[:, 2]), paper_frame_constants())
    moved = np.linalg.norm(canonical_to_world(CYL, ours) - paper, axis=1)
    assert np.median(moved) > 1e-4


# -- refinement ---------------------------------------------------------------------------------
def test_refining_the_lock_lowers_the_cosine_mismatch_and_raises_the_locked_error(sweep):
    rng = np.random.default_rng(7)
    C = cameras(rng, 400, 0.01, 0.04)
    cos = measured(C)
    _, lc0 = reading_lock_points(cos, 1.0, K, refine=0)
    _, lc1 = reading_lock_points(cos, 1.0, K, refine=1)
    assert np.mean(cosine_mismatch(cos, lc1) < cosine_mismatch(cos, lc0)) > 0.9
    # the least-squares point in the cosines is farther from the camera than the closed form's
    assert value(sweep, "error far", refine=1) > 1.1 * value(sweep, "error far")
    assert value(sweep, "lock % far", refine=1) > value(sweep, "lock % far")


# -- what COSTOL bounds -------------------------------------------------------------------------
def test_each_bound_is_its_formula_on_a_hand_example():
    c_hat = np.array([[0.5, 0.6, 0.7]])
    c = np.array([[0.5 + 1e-3, 0.6 - 2e-3, 0.7]])
    assert cosine_mismatch(c_hat, c, "squares")[0] == pytest.approx(5e-6)
    assert cosine_mismatch(c_hat, c, "sum")[0] == pytest.approx(3e-3)
    assert cosine_mismatch(c_hat, c, "max")[0] == pytest.approx(2e-3)
    ang = (math.acos(0.501) - math.acos(0.5)) ** 2 + (math.acos(0.598) - math.acos(0.6)) ** 2
    assert cosine_mismatch(c_hat, c, "angles")[0] == pytest.approx(ang)
    with pytest.raises(EvalError, match="bounds must be one of"):
        cosine_mismatch(c_hat, c, "cubes")


def test_at_one_tolerance_the_sum_locks_least_then_the_max_then_the_squares(sweep):
    # sum_j |e_j| >= max_j |e_j|, and max_j |e_j| <= 5e-4 gives sum_j e_j^2 <= 7.5e-7 < 5e-4
    rates = [value(sweep, "lock % far", bounds=b) for b in ("sum", "max", "squares")]
    assert rates == sorted(rates) and rates[0] < rates[2] - 10
    # angles differ from cosines by 1 / sin(theta) > 1: a tighter bound
    assert value(sweep, "lock % far", bounds="angles") <= rates[2]


# -- the sampling -------------------------------------------------------------------------------
def test_each_move_shape_puts_the_camera_where_it_says():
    rng = np.random.default_rng(8)
    for move, check in (("ball", lambda s: s.max() <= 0.1),
                        ("sphere", lambda s: np.allclose(s, 0.1)),
                        ("cube", lambda s: s.max() > 0.1)):
        P0, C1 = sample_trials(rng, 4000, 0.1, Reading(move=move))
        step = np.linalg.norm(C1 - P0, axis=1)
        assert check(step), move
        assert np.abs(C1 - P0).max() <= 0.1 + 1e-12
        assert np.abs(cylinder_distance(C1)).max() <= BAND + 1e-12
    # the default draws exactly as simulate() does
    a = sample_trials(np.random.default_rng(9), 100, 0.1)
    b_rng = np.random.default_rng(9)
    P0 = sample_band(b_rng, 100)
    np.testing.assert_array_equal(a[1], sample_near(b_rng, P0, 0.1))


def test_uniform_pairs_favour_previous_estimates_with_room_around_them():
    # A previous estimate at distance d from the cylinder has, within 0.1 of it and inside the
    # band |d'| <= 0.04, about w(d) = pi (0.0008 - (2 0.04^3 + 6 0.04 d^2) / 3) of room (a ball
    # cut by a slab, curvature ignored). Jointly uniform pairs weigh previous estimates by w:
    # mean |d| = int d w / int w = 0.01940 over [0, 0.04], against 0.02 for the uniform band.
    d = {}
    for move in ("ball", "pairs"):
        P0, C1 = sample_trials(np.random.default_rng(10), 40000, 0.1, Reading(move=move))
        d[move] = np.mean(np.abs(cylinder_distance(P0)))
        assert np.linalg.norm(C1 - P0, axis=1).max() <= 0.1
    # standard error of each mean: 0.04 / sqrt(12 * 40000) = 5.8e-5
    assert d["ball"] == pytest.approx(0.02, abs=2.5e-4)
    assert d["pairs"] == pytest.approx(0.01940, abs=2.5e-4)


def test_the_height_limit_and_the_previous_band_apply_where_they_say():
    rng = np.random.default_rng(11)
    P0, C1 = sample_trials(rng, 20000, 0.1, Reading(heights="previous", previous_band=0.1))
    assert P0[:, 2].min() >= 1.0 and P0[:, 2].max() <= 4.0
    assert C1[:, 2].min() < 1.0 and C1[:, 2].max() > 4.0
    assert np.abs(cylinder_distance(P0)).max() > 0.09
    assert np.abs(cylinder_distance(C1)).max() <= BAND
    P0, C1 = sample_trials(rng, 20000, 0.1)
    assert C1[:, 2].min() >= 1.0 and C1[:, 2].max() <= 4.0


# -- what is averaged ---------------------------------------------------------------------------
def test_rates_over_every_trial_are_lower_and_rms_is_no_less_than_the_mean(sweep):
    for col in ("lock % near", "lock % far"):
        assert value(sweep, col, rates_over="all") < value(sweep, col) - 5
    for col in ("error near", "error far", "Grunert", "Grunert+lock"):
        assert value(sweep, col, statistic="rms") >= value(sweep, col)


def test_errors_over_every_trial_take_in_basic_iterations_larger_errors(sweep):
    assert value(sweep, "error far", errors_over="all") > value(sweep, "error far")


# -- Grunert with locking -----------------------------------------------------------------------
def test_grunert_lock_switches_move_its_error_the_expected_way(sweep):
    base = value(sweep, "Grunert+lock")
    # the locked trials only: estimates on the cylinder, within about the camera's distance
    # (<= 0.02) plus the lock's own error; the others include Grunert's wrong picks
    assert value(sweep, "Grunert+lock", grunert_errors_over="locked") < base
    assert value(sweep, "Grunert+lock", grunert_near="new") != base
    assert value(sweep, "Grunert", grunert_near="new") == value(sweep, "Grunert")


def test_grunert_lock_costol_is_grunert_with_locks_own_tolerance(sweep):
    # the sweep's Grunert with locking against eval.simulate.grunert_with_lock on the same
    # trials, at each COSTOL (baseline lock: least-squares Z', no refinement, sum of squares)
    _, _, rng_g = (np.random.default_rng(s) for s in np.random.SeedSequence(5).spawn(3))
    G0 = sample_band(rng_g, TRIALS)
    G1 = sample_near(rng_g, G0, GRUNERT_MOVE)
    m = (np.abs(cylinder_distance(G0)) <= 0.01) & (np.abs(cylinder_distance(G1)) <= 0.02)
    got = []
    for costol in (1e-6, 5e-4):
        est, _ = grunert_with_lock(measured(G1[m]), G0[m], K, costol=costol)
        want = np.mean(np.linalg.norm(est - G1[m], axis=1))
        got.append(value(sweep, "Grunert+lock", grunert_costol=costol))
        assert got[-1] == pytest.approx(want, rel=1e-9)
    assert got[0] != got[1]


# -- the sweep ----------------------------------------------------------------------------------
@pytest.mark.parametrize("reading", [Reading(), BASELINE], ids=["default", "baseline"])
def test_a_reading_gives_simulates_own_numbers_under_it(reading):
    sw = simulate_readings(trials=3000, seed=2, progress=False,
                           levels={n: (getattr(reading, n),) for n in SWITCHES})
    assert len(sw["values"]) == 1
    assert sw["default" if reading == Reading() else "baseline"] == 0
    res = simulate(trials=3000, seed=2, progress=False, reading=reading)
    rows = {r["quantity"]: r["ours"] for r in res["rows"]}
    starts = ("COSTOL 5e-4: lockings %, cam 0.00-0.01, prev",
              "COSTOL 5e-4: mean error of those lockings, cam 0.00-0.01",
              "COSTOL 5e-4: lockings %, cam 0.03-0.04, prev",
              "COSTOL 5e-4: mean error of those lockings, cam 0.03-0.04",
              "Grunert (nearest prev)", "Grunert with locking: mean")
    want = [next(v for q, v in rows.items() if q.startswith(s)) for s in starts]
    np.testing.assert_allclose(sw["values"][0], want, rtol=1e-12)
    assert res["reading"] == reading.label()


def test_the_baseline_reading_keeps_the_earlier_numbers():
    # the rows as computed before the readings (the tracker's own lock kernel at COSTOL 5e-4,
    # Grunert with the tracker's lock at COSTOL 1e-6 over the whole comparison)
    n, seed = 3000, 4
    res = simulate(trials=n, seed=seed, progress=False, reading=BASELINE)
    rng_main, _, rng_g = (np.random.default_rng(s)
                          for s in np.random.SeedSequence(seed).spawn(3))
    P0 = sample_band(rng_main, n)
    C1 = sample_near(rng_main, P0, 0.1)
    d_prev, d_cam = np.abs(cylinder_distance(P0)), np.abs(cylinder_distance(C1))
    near = (d_prev <= 0.03) & (d_cam < 0.01)
    _, mis = lock_points(measured(C1[near]), 1.0, K)
    rows = {r["quantity"]: r["ours"] for r in res["rows"]}
    assert rows["COSTOL 5e-4: lockings %, cam 0.00-0.01, prev <= 0.03"] == pytest.approx(
        100 * np.mean(mis <= 5e-4), rel=1e-12)
    G0 = sample_band(rng_g, n)
    G1 = sample_near(rng_g, G0, GRUNERT_MOVE)
    est, _ = grunert_with_lock(measured(G1), G0, K)
    m = (np.abs(cylinder_distance(G0)) <= 0.01) & (np.abs(cylinder_distance(G1)) <= 0.02)
    got = next(v for q, v in rows.items() if q.startswith("Grunert with locking: mean"))
    assert got == pytest.approx(np.mean(np.linalg.norm(est - G1, axis=1)[m]), rel=1e-12)


def test_parse_reading_takes_switch_level_pairs_and_says_what_is_wrong():
    assert parse_reading("") == Reading()
    r = parse_reading("z=least-squares, refine=0,grunert_costol=5e-4, previous_band=0.1")
    assert (r.z, r.refine, r.grunert_costol, r.previous_band) == ("least-squares", 0, 5e-4, 0.1)
    assert r.bounds == Reading().bounds
    with pytest.raises(EvalError, match="switch=level pairs .* got 'colour=red'"):
        parse_reading("colour=red")
    with pytest.raises(EvalError, match="switch=level pairs"):
        parse_reading("refine")
    with pytest.raises(EvalError, match="reading switch refine must be one of 0, 1; got '2'"):
        parse_reading("refine=2")


def test_every_reading_is_a_row_and_the_marks_are_the_15_percent_cells(sweep):
    sizes = [len(v) for v in sweep["switches"].values()]
    assert len(sweep["values"]) == int(np.prod(sizes)) == len(sweep["levels"])
    # a number is missing only where no trial counts: Grunert with locking over its locked
    # trials when none locks (COSTOL 1e-6 on an unsquared bound)
    missing = ~np.isfinite(sweep["values"])
    assert not missing[:, :5].any()
    for r in np.nonzero(missing[:, 5])[0]:
        reading = reading_of(sweep, r)
        assert reading.grunert_errors_over == "locked" and reading.bounds in ("sum", "max")
        assert reading.grunert_costol == 1e-6
    best = sweep["best"]
    assert sweep["hits"][best] == sweep["hits"].max()
    assert sweep["hits"][sweep["order"][0]] >= sweep["hits"][sweep["order"][-1]]
    assert sweep["changes"][sweep["baseline"]] == 0
    assert sweep["changes"][sweep["default"]] == Reading().changes() == 4
    text = format_readings(sweep, [sweep["default"], sweep["baseline"], best])
    lines = text.splitlines()
    heads = [lines[0].index(n) for n in NUMBER_NAMES]
    assert heads == sorted(heads) and lines[0].endswith("within")
    assert lines[3].startswith(Reading().label() + " [default]")
    assert lines[4].startswith("baseline ")
    for line, r in zip(lines[3:], (sweep["default"], sweep["baseline"], best)):
        cells = line.split()[-7:-1]
        marked = [c.endswith("*") for c in cells]
        ratio = np.asarray(sweep["values"][r]) / np.asarray(PAPER_NUMBERS)
        assert marked == list(np.abs(ratio - 1) <= 0.15)
        assert line.endswith(f"{sum(marked)}/6")
    assert reading_of(sweep, sweep["default"]) == Reading()
    assert reading_of(sweep, sweep["baseline"]) == BASELINE


def test_the_shown_rows_are_the_default_each_single_switch_and_the_closest(sweep):
    rows = readings_shown(sweep, top=3)
    sizes = [len(v) for v in sweep["switches"].values()]
    assert rows[:2] == [sweep["default"], sweep["baseline"]] and len(set(rows)) == len(rows)
    default = Reading()
    single = [reading_of(sweep, r) for r in rows[2:] if r not in sweep["order"][:3]]
    assert len(single) >= sum(s - 1 for s in sizes) - 1  # one may be the baseline, shown above
    for r in single:
        assert sum(getattr(r, n) != getattr(default, n) for n in SWITCHES) == 1
    assert set(sweep["order"][:3]) <= set(rows)


def test_a_bad_reading_or_switch_level_is_a_clear_error():
    with pytest.raises(EvalError, match="reading switch bounds must be one of squares"):
        Reading(bounds="cubes")
    with pytest.raises(EvalError, match="unknown reading switch 'colour'"):
        simulate_readings(trials=10, progress=False, levels={"colour": ("red",)})
    with pytest.raises(EvalError, match="levels of move must be some of ball"):
        simulate_readings(trials=10, progress=False, levels={"move": ("teleport",)})
    with pytest.raises(EvalError, match="positive integer"):
        simulate_readings(trials=0, progress=False)


# -- the command line ---------------------------------------------------------------------------
def test_cli_readings_prints_the_table_the_time_and_writes_every_reading(tmp_path, capsys,
                                                                         monkeypatch):
    import eval.simulate as sim

    real = sim.simulate_readings

    def small(**kw):  # the full sweep, but only two levels of the lock-point switches
        return real(levels=dict(z=("least-squares", "printed"), move=("ball",),
                                heights=("both",), previous_band=(BAND,)), **kw)

    monkeypatch.setattr(sim, "simulate_readings", small)
    out = tmp_path / "r"
    assert main(["simulate", "--readings", "--trials", "2000", "--top", "2", "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "lock % near" in text and "Grunert+lock" in text and "paper (section 5.4)" in text
    assert "sweep" in text and " s;" in text and "closest reading" in text
    assert "[default]" not in text and "baseline" in text  # the default's Z' was not swept
    assert "switches (first level: the baseline):" in text and "  bounds: squares, sum, max" in text
    with open(out / "readings.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * int(np.prod([len(v) for n, v in SWITCHES.items()
                                         if n not in ("z", "move", "heights",
                                                      "previous_band")]))
    assert set(rows[0]) >= {*SWITCHES, *NUMBER_NAMES, "within_15_percent"}


def test_cli_rejects_a_negative_top_in_one_line(capsys):
    assert main(["simulate", "--readings", "--top", "-1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--top must be 0 or more" in err and "-1" in err and "\n" not in err


def test_help_explains_readings():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    text = " ".join(sub.choices["simulate"].format_help().split())
    for word in ("--readings", "--top", "readings.csv", "15 %", "Z'", "COSTOL bounds", "CSV",
                 "--reading SWITCH=LEVEL", "default reading", "baseline", "bounds=squares"):
        assert word in text


# -- the figures' series ------------------------------------------------------------------------
def test_the_figures_series_are_csv_beside_the_pngs(tmp_path):
    res = simulate(trials=3000, seed=4, out_dir=tmp_path, progress=False)
    names = {"fig5_lockings", "fig6_unlocked", "fig7_two_iterations", "fig8_locked",
             "fig9_exit", "grunert_locking"}
    assert {p.stem for p in tmp_path.glob("*.csv")} == names
    assert sorted(res["series_files"]) == sorted(str(tmp_path / f"{n}.csv") for n in names)
    for n in names:
        assert (tmp_path / f"{n}.png").exists()
    curves = res["curves"]
    with open(tmp_path / "fig5_lockings.csv") as f:
        rows = list(csv.DictReader(f))
    series = curves["fig5"]["series"]
    assert len(rows) == 4 * len(series)
    for r in rows:
        s = series[r["series"]]
        i = int(round(float(r["camera_from_R"]) / 0.01))
        assert int(r["trials"]) == s["count"][i]
        assert float(r["lockings_percent"]) == pytest.approx(s["percent"][i], rel=1e-7)
    with open(tmp_path / "fig8_locked.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 8 * 4
    for r in rows:
        g = curves["fig8"][r["method"]]
        ix = int(round(float(r["previous_from_R"]) / 0.005))
        iy = int(round(float(r["camera_from_R"]) / 0.01))
        assert int(r["trials"]) == g["count"][iy][ix]
        if r["mean_error_R"]:
            assert float(r["mean_error_R"]) == pytest.approx(g["mean"][iy][ix], rel=1e-7)
        else:
            assert math.isnan(g["mean"][iy][ix])
    with open(tmp_path / "fig9_exit.csv") as f:
        header = next(csv.reader(f))
    assert header[-1] == "exit_percent" and "moved_camera_from_R" in header


def test_cli_reading_picks_the_reading_of_section_5_4s_rows(capsys):
    args = ["simulate", "--trials", "2000", "--seed", "3", "--no-progress"]
    assert main(args + ["--reading", "z=least-squares,refine=0,bounds=squares,"
                                     "grunert_errors_over=all"]) == 0
    baseline = capsys.readouterr().out
    assert "under the reading: baseline" in baseline
    assert main(args) == 0
    default = capsys.readouterr().out
    assert f"under the reading: {Reading().label()}" in default

    def grunert_lock(text):
        line = next(x for x in text.splitlines() if x.startswith("Grunert with locking: mean"))
        return float(line.split()[-2])

    # the default averages Grunert-with-locking over its locked trials: on the cylinder, within
    # about the camera's distance (<= 0.02); the baseline over the whole comparison
    assert grunert_lock(default) < grunert_lock(baseline)


@pytest.mark.parametrize("args, words", [
    (["--reading", "refine=2"], ("reading switch refine must be one of 0, 1", "'2'")),
    (["--reading", "colour=red"], ("switch=level pairs", "colour=red")),
    (["--readings", "--reading", "z=printed"], ("--reading picks one reading",)),
])
def test_cli_rejects_a_bad_reading_in_one_line(args, words, capsys):
    assert main(["simulate", "--trials", "100", "--no-progress", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("p3p simulate: error:") and "\n" not in err
    for w in words:
        assert w in err
