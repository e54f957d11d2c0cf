"""eval.bench.motions: the motion generators, the metrics, and a tiny end-to-end run."""

import numpy as np
import pytest

from eval.bench import motions as M


def _cyl(C_can):
    """rho, phi, z of canonical positions (frames, 3)."""
    return np.hypot(C_can[:, 0], C_can[:, 1]), np.arctan2(C_can[:, 1], C_can[:, 0]), C_can[:, 2]


def _path(name, seed=3, frames=200):
    return M.motion_path(name, np.random.default_rng(seed), frames)


def _wrapped(dphi):
    return (dphi + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("name", M.MOTIONS)
def test_every_motion_has_its_shape_height_and_seed(name):
    C_can = _path(name)
    assert C_can.shape == (200, 3)
    assert np.all(np.isfinite(C_can))
    rho, _, z = _cyl(C_can)
    assert np.all((z >= 1.5 - 1e-12) & (z <= 3.5 + 1e-12))
    np.testing.assert_array_equal(C_can, _path(name))       # same seed, same path
    assert not np.array_equal(C_can, _path(name, seed=4))   # another seed, another path
    if name in ("along-arc", "weave", "random-walk", "rest-leave", "along-axis"):
        assert rho[0] == pytest.approx(1.0, abs=1e-12)  # these start on the cylinder


@pytest.mark.parametrize("seed", range(5))
def test_along_arc_stays_on_the_cylinder_at_half_a_degree_per_frame(seed):
    rho, phi, z = _cyl(_path("along-arc", seed))
    np.testing.assert_allclose(rho, 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(_wrapped(np.diff(phi))), np.radians(0.5), atol=1e-12)
    assert np.all(np.sign(_wrapped(np.diff(phi))) == np.sign(_wrapped(phi[1] - phi[0])))
    np.testing.assert_allclose(z, z[0], atol=0)


@pytest.mark.parametrize("seed", range(5))
def test_weave_weaves_through_the_cylinder(seed):
    rho, phi, z = _cyl(_path("weave", seed))
    assert rho[0] == pytest.approx(1.0, abs=1e-12)
    assert rho.max() == pytest.approx(1.05, abs=2e-3)
    assert rho.min() == pytest.approx(0.95, abs=2e-3)
    crossings = np.count_nonzero(np.diff(np.sign(rho[1:] - 1.0)) != 0)
    assert crossings >= 4  # 200 frames hold at least 2.5 periods of 40-80 frames
    rate = np.abs(_wrapped(np.diff(phi)))
    np.testing.assert_allclose(rate, rate[0], atol=1e-12)
    assert np.radians(0.3) <= rate[0] <= np.radians(0.7)
    np.testing.assert_allclose(z, z[0], atol=0)


@pytest.mark.parametrize("seed", range(5))
def test_random_walk_is_smooth_and_starts_on_the_cylinder(seed):
    C_can = _path("random-walk", seed)
    rho, _, _ = _cyl(C_can)
    assert rho[0] == pytest.approx(1.0, abs=1e-12)
    v = np.diff(C_can, axis=0)
    speed = np.linalg.norm(v, axis=1)
    assert 0.001 < np.sqrt(np.mean(speed ** 2)) < 0.012
    # smooth: consecutive velocities differ by far less than the velocity itself
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert np.median(dv) < 0.5 * np.median(speed)


@pytest.mark.parametrize("seed", range(6))
def test_rest_leave_rests_for_half_then_leaves_radially(seed):
    C_can = _path("rest-leave", seed)
    rho, phi, z = _cyl(C_can)
    np.testing.assert_array_equal(C_can[:100], np.broadcast_to(C_can[0], (100, 3)))
    np.testing.assert_allclose(rho[:100], 1.0, atol=1e-12)
    drho = np.diff(rho[99:])
    assert np.all(np.abs(drho) > 0)
    np.testing.assert_allclose(drho, drho[0], atol=1e-12)   # constant radial speed
    assert 0.005 <= abs(drho[0]) <= 0.01
    np.testing.assert_allclose(phi[100:], phi[0], atol=1e-12)  # radially: phi and z fixed
    np.testing.assert_allclose(z, z[0], atol=0)


def test_rest_leave_goes_both_ways_over_seeds():
    ways = {np.sign(_cyl(_path("rest-leave", s))[0][-1] - 1.0) for s in range(20)}
    assert ways == {-1.0, 1.0}


@pytest.mark.parametrize("seed", range(6))
def test_radial_slow_crosses_once_near_the_middle_at_0_01_R_per_frame(seed):
    C_can = _path("radial-slow", seed)
    rho, phi, z = _cyl(C_can)
    side = np.sign(rho - 1.0)
    changes = np.nonzero(np.diff(side) != 0)[0]
    assert len(changes) == 1
    assert abs(changes[0] - 99.5) <= 1.0
    step = np.linalg.norm(np.diff(C_can, axis=0), axis=1)
    np.testing.assert_allclose(step, 0.01, atol=1e-12)
    d = np.diff(C_can[:, :2], axis=0)
    radial = np.array([np.cos(phi[100]), np.sin(phi[100])])
    np.testing.assert_allclose(np.abs(d @ radial), 0.01, atol=1e-12)  # the move is radial
    np.testing.assert_allclose(z, z[0], atol=0)


@pytest.mark.parametrize("seed", range(6))
def test_along_axis_keeps_rho_and_phi(seed):
    rho, phi, z = _cyl(_path("along-axis", seed))
    np.testing.assert_allclose(rho, 1.0, atol=1e-12)
    np.testing.assert_allclose(phi, phi[0], atol=1e-12)
    dz = np.abs(np.diff(z))
    speed = np.max(dz)
    assert 0.005 <= speed <= 0.01
    # every frame moves at that speed except those that bounce at 1.5 R or 3.5 R
    assert np.count_nonzero(np.abs(dz - speed) > 1e-9) <= 2
    assert np.all(dz > 0)


@pytest.mark.parametrize("seed", range(6))
def test_oblique_fast_bounces_between_0_6_and_1_4_and_crosses_many_times(seed):
    C_can = _path("oblique-fast", seed)
    rho, phi, z = _cyl(C_can)
    assert rho.min() >= 0.6 - 1e-12 and rho.max() <= 1.4 + 1e-12
    crossings = np.count_nonzero(np.diff(np.sign(rho - 1.0)) != 0)
    assert crossings >= 7  # legs of 0.8 R at 0.03-0.052 R/frame radially: 7-13 in 200 frames
    step = np.linalg.norm(np.diff(C_can, axis=0), axis=1)
    drho = np.abs(np.diff(rho))
    inside = drho > np.max(drho) - 1e-9  # frames that do not bounce
    assert np.count_nonzero(~inside) <= crossings + 1  # one bounce between two crossings
    np.testing.assert_allclose(step[inside], 0.06, rtol=2e-3)  # chord of the spiral step
    angle = np.degrees(np.arccos(drho[inside] / step[inside]))
    assert np.all((angle > 29.0) & (angle < 61.0))
    np.testing.assert_allclose(z, z[0], atol=0)


def test_unknown_motion_is_refused():
    with pytest.raises(ValueError, match="unknown motion"):
        M.motion_path("spiral", np.random.default_rng(0), 10)


def test_reflect_folds_into_the_interval():
    np.testing.assert_allclose(M.reflect([0.5, 1.2, 1.6, 2.3, -0.3], 0.0, 1.0),
                               [0.5, 0.8, 0.4, 0.3, 0.3])


def test_random_layout_chords_and_plane():
    for seed in range(20):
        P = M.random_layout(np.random.default_rng(seed))
        from track import DangerCylinder
        cyl = DangerCylinder(P)
        chords = np.linalg.norm(P - P[[1, 2, 0]], axis=1)
        assert chords.min() >= 0.25 * cyl.radius - 1e-12
        assert 1.0 <= cyl.radius <= 2.0
        np.testing.assert_array_equal(P[:, 2], 0.0)


def test_noisy_bearings_are_unit_and_perturbed_by_sigma():
    P = M.random_layout(np.random.default_rng(0))
    C = np.array([[0.3, 0.2, 3.0]] * 2000)
    from track.testing import bearings, look_at
    R = look_at(C, P.mean(axis=0))
    B = M.noisy_bearings(P, C, R, 1e-3, np.random.default_rng(1))
    np.testing.assert_allclose(np.linalg.norm(B, axis=-1), 1.0, atol=1e-12)
    ang = np.arccos(np.clip(np.sum(B * bearings(P, C, R), axis=-1), -1, 1))
    # the angle of a 2-D isotropic deviation of sigma per axis: RMS sqrt(2) sigma
    assert np.sqrt(np.mean(ang ** 2)) == pytest.approx(np.sqrt(2) * 1e-3, rel=0.03)


# -- metrics -----------------------------------------------------------------------------------

def test_shares_on_a_hand_made_error_array():
    e = np.array([[0.0, 0.05, 0.2, 0.6],
                  [0.01, 0.02, 0.03, 0.04],
                  [0.11, np.inf, 0.1, 0.5]])
    assert M.share_frames_over(e, 0.1) == 5 / 12  # 0.2, 0.6, 0.11, inf, 0.5 (0.1 is not over)
    assert M.share_runs_over(e, 0.5) == 2 / 3          # rows 0 (0.6) and 2 (inf); 0.5 is not
    assert M.share_runs_over(e, 1.0) == 1 / 3          # only the inf
    assert M.error_quantile(np.array([1.0, 2.0, 3.0]), 0.5) == 2.0
    assert M.error_quantile(np.array([1.0, np.inf, np.inf]), 0.95) == np.inf
    assert M.error_quantile(np.array([1.0, 2.0, np.inf]), 0.5) == 2.0


def test_position_errors_in_R_and_non_finite_as_inf():
    C_true = np.zeros((2, 3))
    C_est = np.array([[0.0, 3.0, 4.0], [np.nan, 0.0, 0.0]])
    np.testing.assert_array_equal(M.position_errors(C_est, C_true, 2.0), [2.5, np.inf])


def test_mahalanobis_and_coverage_known_values():
    e = np.array([[1.0, 0.0, 0.0],     # Sigma = diag(1, 4, 9): 1
                  [0.0, 2.0, 0.0],     # 4 / 4 = 1
                  [0.0, 0.0, 9.0],     # 81 / 9 = 9  (> 7.8147)
                  [1.0, 1.0, 1.0],     # singular Sigma: inf
                  [1.0, 0.0, 0.0]])    # NaN Sigma: inf
    S = np.broadcast_to(np.diag([1.0, 4.0, 9.0]), (5, 3, 3)).copy()
    S[3] = np.diag([1.0, 0.0, 1.0])
    S[4] = np.nan
    d2 = M.mahalanobis_sq(e, S)
    np.testing.assert_allclose(d2, [1.0, 1.0, 9.0, np.inf, np.inf])
    assert M.coverage(d2) == 2 / 5
    assert M.coverage(np.array([1.0, 7.8147, 7.8148, np.nan])) == 2 / 4  # NaN: not covered
    assert M.coverage(np.full(4, np.nan)) is None
    assert M.coverage(np.array([])) is None


def test_mahalanobis_of_a_correlated_covariance():
    S = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    e = np.array([1.0, 1.0, 0.0])  # S e = 3 e, so e^T S^-1 e = |e|^2 / 3
    assert M.mahalanobis_sq(e, S) == pytest.approx(2.0 / 3.0, abs=1e-14)


def test_summarize_one_cell():
    e = np.array([[0.0, 0.2], [0.6, 0.0]])
    s = M.summarize(e, None)
    assert s == {"median_R": 0.1, "p95_R": pytest.approx(0.54, abs=1e-12), "frames_over_0.1R": 0.5,
                 "runs_over_0.5R": 0.5, "coverage95": None}


def test_split_groups_runs_evenly():
    assert M._split(50, 10) == [5] * 10
    assert M._split(7, 3) == [3, 2, 2]
    assert M._split(2, 10) == [1, 1]


# -- end to end --------------------------------------------------------------------------------

def test_tiny_benchmark_rows_and_table():
    rows = M.benchmark_rows(methods=["rieck-rules"], motions=["along-arc", "radial-slow"],
                            noise_rad=[1e-5], runs=2, frames=20, layouts=10, seed=1)
    assert [(r["motion"], r["method"]) for r in rows] == [
        ("along-arc", "rieck-rules"), ("radial-slow", "rieck-rules"), ("all", "rieck-rules")]
    for r in rows:
        assert r["noise_rad"] == 1e-5
        assert r["coverage95"] is None  # the rule-based tracker gives no covariance
        assert 0.0 <= r["median_R"] <= r["p95_R"]
        assert 0.0 <= r["frames_over_0.1R"] <= 1.0
    # the tracker starts at the truth and steps frame 0 on exact-but-for-1e-5-rad bearings
    assert rows[0]["median_R"] < 0.05
    assert rows[2]["runs_over_0.5R"] == max(rows[0]["runs_over_0.5R"], rows[1]["runs_over_0.5R"])
    worst = max(rows[:2], key=lambda r: r["runs_over_0.5R"])["motion"]
    assert rows[2]["worst_motion"] == worst
    assert rows == M.benchmark_rows(methods=["rieck-rules"], motions=["along-arc", "radial-slow"],
                                    noise_rad=[1e-5], runs=2, frames=20, layouts=10, seed=1)
    text = M.format_table(rows)
    assert text.count("rieck-rules") == 3
    assert "all" in text and "-" in text


def test_start_velocity_reaches_only_the_trackers_that_take_one(monkeypatch):
    import functools

    import eval.methods

    resets = []
    real = eval.methods.make_tracker

    def make(name, *args, **kwargs):
        trk = real(name, *args, **kwargs)
        reset = trk.reset

        @functools.wraps(reset)  # the spy keeps the tracker's own signature
        def spy(*a, **kw):
            resets.append((name, sorted(kw)))
            return reset(*a, **kw)

        trk.reset = spy
        return trk

    monkeypatch.setattr(eval.methods, "make_tracker", make)
    points = M.random_layout(np.random.default_rng(0))
    cyl = M.DangerCylinder(points)
    C_true = cyl.to_world(np.stack([_path("radial-slow", seed=s, frames=5) for s in (1, 2)]))
    R = M.look_at(C_true, points.mean(axis=0), cyl.axis_world)
    B = M.noisy_bearings(points, C_true, R, 1e-5, np.random.default_rng(1))
    M._track("rieck", points, C_true, B, 1e-5, start_velocity=True)
    M._track("rieck-rules", points, C_true, B, 1e-5, start_velocity=True)
    M._track("rieck", points, C_true, B, 1e-5)
    assert resets[0] == ("rieck", ["velocity_world"])
    assert all(r == ("rieck-rules", []) for r in resets[1:-1]) and len(resets) > 2
    assert resets[-1] == ("rieck", [])


def _frame(rho, phi, z):
    """The paper's layout (circumradius 1) and a camera at canonical (rho, phi, z) looking at
    the control points' centroid: points (3, 3), C (3,), R (3, 3)."""
    from track import DangerCylinder
    from track.testing import look_at, points_on_circle

    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    C = cyl.to_world(np.array([[rho * np.cos(phi), rho * np.sin(phi), z]]))[0]
    return P, C, look_at(C, P.mean(axis=0), cyl.axis_world)


def test_the_mirror_barrier_is_the_highest_cost_of_a_brute_force_valley():
    """0.08 R inside the cylinder, 3 R up: the frame's two solutions 0.1-0.4 R apart. Each point
    of the segment between them moved to the minimum of the cosine cost over a grid in the
    plane across the segment (three zooms of 41 x 41), the cost from the bearings' dot products:
    its highest value is mirror_barrier's, which Gauss-Newton finds a little lower."""
    from track import DangerCylinder
    from track.conventions import cosines_from_bearings
    from track.solvers import solve_p3p
    from track.testing import bearings
    from track.tracker.update import cosine_covariance

    sigma = 5e-5
    P, C, R = _frame(0.92, 0.7, 3.0)
    barrier, mirror_R = M.mirror_barrier(P, C, R, sigma)
    cyl = DangerCylinder(P)
    sols = np.array([s.C_world for s in solve_p3p(bearings(P, C, R), P)])
    order = np.argsort(np.linalg.norm(sols - C, axis=1))
    true, mirror = cyl.to_canonical(sols[order[:2]])
    assert mirror_R == pytest.approx(np.linalg.norm(mirror - true), rel=1e-12)
    assert 0.1 < mirror_R < 0.4
    Pc = cyl.to_canonical(P)

    def cosines(p):                                    # p (..., 3): c1 = b2.b3, c2, c3
        return cosines_from_bearings(bearings(Pc, p, np.eye(3)))

    c = cosines(cyl.to_canonical(C[None])[0])
    W = np.linalg.inv(cosine_covariance(c, sigma))
    u = (mirror - true) / np.linalg.norm(mirror - true)
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    highest = 0.0
    for a in np.linspace(0.0, 1.0, 41):
        centre, width = true + a * (mirror - true), 0.05
        for _ in range(3):
            g = np.linspace(-width, width, 41)
            q = centre + g[:, None, None] * e1 + g[None, :, None] * e2
            r = c - cosines(q)
            cost = np.einsum("abi,ij,abj->ab", r, W, r)
            i, j = np.unravel_index(np.argmin(cost), cost.shape)
            centre, width, best = q[i, j], 2.5 * width / 20, cost[i, j]
        highest = max(highest, best)
    assert barrier <= highest * (1 + 1e-6) + 1e-9
    assert barrier == pytest.approx(highest, rel=0.05)
    assert barrier > 0.0


def test_the_mirror_barrier_scales_with_one_over_sigma_squared_and_grows_off_the_cylinder():
    near = _frame(0.95, -1.2, 2.5)
    b1, d1 = M.mirror_barrier(*near, 1e-5)
    b5, d5 = M.mirror_barrier(*near, 5e-5)
    assert d1 == d5 and b1 == pytest.approx(25.0 * b5, rel=1e-6)
    far = _frame(0.6, -1.2, 2.5)
    assert M.mirror_barrier(*far, 5e-5)[0] > 100.0 * b5


def test_lost_runs_are_listed_at_every_noise_level_and_printed():
    """rieck-paper loses fast oblique crossings at both noise levels: each lost run is listed
    with its first frame off, its largest error and the barrier there, as many as the table's
    share says."""
    lost = []
    rows = M.benchmark_rows(methods=["rieck-paper"], motions=["oblique-fast"],
                            noise_rad=[1e-5, 5e-5], runs=2, frames=200, layouts=1, seed=0,
                            lost=lost)
    assert [r["runs_over_0.5R"] for r in rows] == [1.0, 1.0, 1.0, 1.0]
    assert [(r["noise_rad"], r["layout"], r["run"]) for r in lost] == [
        (1e-5, 0, 0), (1e-5, 0, 1), (5e-5, 0, 0), (5e-5, 0, 1)]
    for r in lost:
        assert r["motion"] == "oblique-fast" and r["method"] == "rieck-paper"
        assert 0 <= r["first_off"] < 200 and r["max_R"] > 0.5
        assert r["barrier"] >= 0.0 or np.isnan(r["barrier"])
    text = M.format_lost(lost)
    assert len(text.splitlines()) == 2 + 4 and "oblique-fast" in text


def test_the_lost_option_prints_the_lost_runs(capsys):
    assert M.main(["--methods", "rieck-paper", "--motions", "oblique-fast", "--runs", "1",
                   "--frames", "200", "--layouts", "1", "--noise", "1e-5", "--lost",
                   "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "Runs with a frame more than 0.5 R off (1)" in out
    lines = out.splitlines()
    assert "barrier" in lines[-4] and "oblique-fast" in lines[-2] and "rieck-paper" in lines[-2]
