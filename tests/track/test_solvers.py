"""solve_p3p: ground truth on PoseLib's benchmark problems, agreement with the peers, the batch
path against the scalar path, repeated roots on the danger cylinder, and bad input."""

import numpy as np
import pytest

import track.solvers.solutions as sol
from track import Pose, TrackError, solve_p3p
from track.conventions import cosines_from_bearings
from track.solvers.checks import check_problem
from track.solvers.front import _solve
from track.solvers.grunert import grunert_quartic
from track.solvers.problem import Problem, sides_of
from track.solvers._kernel_roots import _roots
from track.solvers.tolerances import TOLERANCES
from track.testing import danger_cylinder_problems, ground_truth_found, poselib_problems

from ..stats import fewest_events, most_events


def _check_random(n, seed, method):
    prob = poselib_problems(n, seed=seed)
    sol = solve_p3p(prob.bearings, prob.points_world, method=method)
    found = ground_truth_found(sol, prob)
    return found.mean(), np.nanmax(sol.error), sol


@pytest.mark.parametrize("method", ["gao-chen", "grunert"])
def test_ground_truth_found_on_10000_poselib_problems(method):
    rate, worst, _ = _check_random(10_000, 1, method)
    assert rate >= 0.9999
    assert worst < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("method", ["gao-chen", "grunert"])
def test_ground_truth_found_on_100000_poselib_problems(method):
    rate, worst, _ = _check_random(100_000, 2, method)
    assert rate >= 0.9999
    assert worst < 1e-6


def test_solutions_agree_with_poselib_as_sets():
    prob = poselib_problems(400, seed=5)
    ours = solve_p3p(prob.bearings, prob.points_world, method="gao-chen")
    theirs = solve_p3p(prob.bearings, prob.points_world, method="poselib")
    mismatched = 0
    for i in range(len(prob)):
        a = ours.C_world[i][ours.valid[i]]
        b = theirs.C_world[i][theirs.valid[i]]
        if len(a) != len(b):
            mismatched += 1
            continue
        d = np.linalg.norm(a[:, None] - b[None], axis=-1)
        if not (np.all(d.min(1) < 1e-6) and np.all(d.min(0) < 1e-6)):
            mismatched += 1
    assert mismatched <= 1  # a near-repeated root may be resolved differently


def test_gao_chen_and_grunert_find_the_same_solutions():
    prob = poselib_problems(1000, seed=6)
    g = solve_p3p(prob.bearings, prob.points_world, method="gao-chen")
    h = solve_p3p(prob.bearings, prob.points_world, method="grunert")
    assert np.mean(g.count == h.count) > 0.998


def test_batch_path_gives_the_scalar_answers():
    prob = poselib_problems(60, seed=7)
    for method in ("gao-chen", "grunert"):
        batch = solve_p3p(prob.bearings, prob.points_world, method=method)
        for i in range(len(prob)):
            poses = solve_p3p(prob.bearings[i], prob.points_world[i], method=method)
            assert len(poses) == batch.count[i]
            for k, pose in enumerate(poses):
                assert isinstance(pose, Pose)
                assert np.allclose(pose.C_world, batch.C_world[i, k], atol=1e-12)
                assert np.allclose(pose.R_world_cam, batch.R_world_cam[i, k], atol=1e-12)


def test_returned_poses_are_rotations_with_points_in_front():
    _, _, sol = _check_random(500, 8, "gao-chen")
    R = sol.R_world_cam[sol.valid]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-10)
    assert np.allclose(np.linalg.det(R), 1, atol=1e-10)
    assert np.all(sol.distances[sol.valid] > 0)


def test_on_the_danger_cylinder_the_double_root_is_returned_once_with_a_flag():
    prob = danger_cylinder_problems(200, seed=3, offset=0.0)
    n = len(prob)
    sol = solve_p3p(prob.bearings, prob.points_world, method="gao-chen")
    # A repeated root is known to about the square root of the working precision, worse where
    # the cylinder meets near-degenerate I2 I3 I4: ask for 1e-4. Model: each problem's truth is
    # found with probability >= 0.99 and, found, its solution flagged with probability >= 0.98
    # (measured on seeds 101-103: 600 of 600 found, 597 of 600 flagged).
    found = ground_truth_found(sol, prob, tol=1e-4)
    assert found.sum() >= fewest_events(n, 0.99)
    # the true solution is a repeated root there: the solution nearest the truth is flagged
    d = np.linalg.norm(sol.C_world - prob.C_world[:, None], axis=-1)
    d = np.where(sol.valid, d, np.inf)
    nearest = np.argmin(d, axis=1)
    flagged = sol.double_root[np.arange(n), nearest]
    assert flagged[found].sum() >= fewest_events(int(found.sum()), 0.98)
    # and once: copies merge into one solution, and so do the two roots into which round-off
    # in the inputs splits the repeated root when they are within TOLERANCES.dedup (normalised
    # units, as the solver compares them). Split further apart (1e-7 to 5e-7), both are kept: two
    # solutions near the truth, on about 6 % of these problems (seeds 101-103: 35 of 600),
    # never three.
    scale = sides_of(prob.points_world).max(axis=1)
    for i in range(n):
        D = sol.distances[i][sol.valid[i]] / scale[i]
        gaps = np.abs(D[:, None] - D[None]).max(-1) + np.eye(len(D))
        assert np.all(gaps > TOLERANCES.dedup), i
    near_truth = (d / scale[:, None] < 1e-4).sum(axis=1)
    assert np.all(near_truth[found] <= 2)
    assert (near_truth[found] == 2).sum() <= most_events(int(found.sum()), 35 / 600)


def _crowded(prob, slots=8):
    """(solutions with four slots, with ``slots``) by the compiled Gao & Chen."""
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    with np.errstate(all="ignore"):
        four = _solve("gao-chen", B, P, True)
        # the kernels' outputs read the slot count
        sol.MAX_SOLUTIONS = slots
        try:
            more = _solve("gao-chen", B, P, True)
        finally:
            sol.MAX_SOLUTIONS = 4
    return four, more


@pytest.mark.parametrize("offset", [0.0, 1e-6])
def test_next_to_the_cylinder_more_than_four_candidates_merge_pairwise(offset):
    # Next to a repeated root more than four candidates can survive deduplication (a copy of
    # the repeated root that is known too poorly to be merged, or one stalled between two
    # roots); P3P has at most four solutions, so the extras are merged into their nearest
    # neighbours, not the worst-ranked dropped (which was, on about one problem in a hundred,
    # a solution far from the others: the true one, say).
    prob = danger_cylinder_problems(300, seed=20, offset=offset)
    four, more = _crowded(prob)
    scale = sides_of(prob.points_world).max(axis=1)
    crowded = np.nonzero(more.count > 4)[0]
    assert len(crowded)  # the case this test is about occurs
    assert np.all(four.count <= 4) and np.all(four.count[crowded] == 4)
    for i in crowded:
        a = more.distances[i][more.valid[i]] / scale[i]
        b = four.distances[i][four.valid[i]] / scale[i]
        # each of the four is one of the candidates, and every candidate has a neighbour
        # among them
        assert np.all(np.abs(b[:, None] - a[None]).max(-1).min(1) == 0)
        assert np.abs(a[:, None] - b[None]).max(-1).min(1).max() < 1e-3
    # a problem with four slots or fewer is not touched
    rest = np.nonzero(more.count <= 4)[0]
    assert np.array_equal(four.valid[rest], more.valid[rest, :4])
    assert np.array_equal(four.distances[rest], more.distances[rest, :4], equal_nan=True)
    # and the truth, where found, stays found
    assert not np.any(ground_truth_found(more, prob) & ~ground_truth_found(four, prob))


@pytest.mark.parametrize("offset,rate", [(0.0, 0.9963), (1e-6, 0.9913), (1e-3, 0.999)])
def test_next_to_the_cylinder_the_truth_is_found_to_1e_6(offset, rate):
    # Model: each problem's truth is found with probability ``rate`` (measured on seeds 101-103,
    # 3000 solves per offset, a numpy and the compiled implementation pooled: 99.63 %, 99.13 %,
    # and 100 %, taken as 99.9 %);
    # the count over these 500 problems is then accepted unless Bin(500, rate) makes it rarer
    # than ALPHA (tests/stats.py).
    # Polished against the inputs themselves (double-double residuals), the solutions next to
    # the cylinder are those of the inputs as given; what is left is the inputs' own rounding
    # (on the cylinder it moves the repeated root by about 1e-8, which can be 1e-6 in pose).
    # Before the polish: 91 %, 92 %, 98.5 %.
    prob = danger_cylinder_problems(500, seed=21, offset=offset)
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    with np.errstate(all="ignore"):
        sol = _solve("gao-chen", B, P, True)
    assert ground_truth_found(sol, prob).sum() >= fewest_events(len(prob), rate)


def test_scalar_call_flags_double_roots():
    prob = danger_cylinder_problems(20, seed=4, offset=0.0)
    flags = [p.flags for i in range(20) for p in solve_p3p(prob.bearings[i],
                                                           prob.points_world[i])]
    assert any("double_root" in f for f in flags)


def real_quartic_roots(coeffs):
    """The kernels' roots (track.solvers._kernel_roots._roots) of quartics (M, 5): roots, real,
    imag (M, 4)."""
    c = np.asarray(coeffs, float)
    roots, real, imag = np.empty((len(c), 4)), np.empty((len(c), 4), bool), np.empty((len(c), 4))
    H, ev = np.empty((4, 4)), np.empty((2, 4))
    for i, ci in enumerate(c):
        assert _roots(*ci, TOLERANCES, H, ev, roots[i], real[i], imag[i])
    return roots, real, imag


def test_real_quartic_roots_match_numpy_roots():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(3000, 5))
    roots, real, imag = real_quartic_roots(c)
    for ci, ri, ki, ii in zip(c, roots, real, imag):
        ref = np.roots(ci)
        rr = np.sort(ref[np.abs(ref.imag) < 1e-7 * (1 + np.abs(ref))].real)
        assert np.allclose(np.sort(ri[ki]), rr, rtol=1e-6, atol=1e-8)
        cc = ref[np.abs(ref.imag) >= 1e-7 * (1 + np.abs(ref))]
        if len(cc):
            assert np.allclose(np.sort(np.abs(cc.imag)), np.sort(ii[~ki]), rtol=1e-5, atol=1e-8)


def test_real_quartic_roots_handle_a_vanishing_leading_coefficient():
    # (w - 1)(w - 2)(w - 3) with a tiny w^4 term: the finite roots survive
    c = np.array([[1e-18, 1, -6, 11, -6]])
    roots, real, _ = real_quartic_roots(c)
    finite = np.sort(roots[real & (np.abs(roots) < 1e6)])
    assert np.allclose(finite, [1, 2, 3], rtol=1e-9)


def test_grunert_quartic_vanishes_at_the_true_ratio():
    prob = poselib_problems(2000, seed=9)
    P = Problem.from_cosines_and_sides(cosines_from_bearings(prob.bearings),
                                       sides_of(prob.points_world))
    Xc = np.einsum("nij,nkj->nki", prob.R_cam_world, prob.points_world) + prob.t_cam[:, None]
    s = np.linalg.norm(Xc, axis=-1)
    v = s[:, 2] / s[:, 0]
    A = np.array(grunert_quartic(P.p, P.q, P.r, P.a2, P.b2, P.c2))
    f = sum(A[k] * v ** (4 - k) for k in range(5))  # Grunert's quartic at the true v
    near = sum(A[k] * (1.01 * v) ** (4 - k) for k in range(5))
    assert np.median(np.abs(f / near)) < 1e-10


@pytest.mark.parametrize("method", ["opencv-p3p", "opencv-ap3p", "poselib"])
def test_peers_behind_the_same_interface(method):
    prob = poselib_problems(200, seed=10)
    sol = solve_p3p(prob.bearings, prob.points_world, method=method)
    assert ground_truth_found(sol, prob).mean() > 0.97
    poses = solve_p3p(prob.bearings[0], prob.points_world[0], method=method)
    assert all(isinstance(p, Pose) for p in poses)


GOOD_B = poselib_problems(1, seed=0).bearings[0]
GOOD_P = poselib_problems(1, seed=0).points_world[0]


@pytest.mark.parametrize("bearings,points,match", [
    (GOOD_B, np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]]), "collinear"),
    (GOOD_B, np.array([[0, 0, 0], [0, 0, 0], [2, 2, 2.0]]), "coincide"),
    (np.array([[0, 0, 0], GOOD_B[1], GOOD_B[2]]), GOOD_P, "unit"),
    (np.array([[np.nan, 0, 1], GOOD_B[1], GOOD_B[2]]), GOOD_P, "NaN"),
    (GOOD_B[:2], GOOD_P, "shape"),
    (GOOD_B, GOOD_P[:2], "shape"),
    (np.array([GOOD_B[0], GOOD_B[0], GOOD_B[2]]), GOOD_P, "identical"),
    (np.stack([GOOD_B] * 4), np.stack([GOOD_P] * 3), "shape"),
])
def test_bad_input_raises_a_clear_error(bearings, points, match):
    with pytest.raises(TrackError, match=match):
        solve_p3p(bearings, points)


def test_unknown_method_names_the_choices():
    with pytest.raises(TrackError, match="gao-chen"):
        solve_p3p(GOOD_B, GOOD_P, method="lambda-twist")


def test_real_quartic_roots_keep_small_roots_when_roots_spread_widely():
    # f1 of a PoseLib problem (seed 2, #16738): roots 1311 +- 134i, 1.884 and 6.4e-7, where
    # Ferrari's depressing shift cancels the small roots; the companion matrix takes over
    c = np.array([[2.15347833e-08, -5.65093303e-05, 3.75088059e-02, -7.04824403e-02,
                   4.52443284e-08]])
    roots, real, _ = real_quartic_roots(c)
    ref = np.roots(c[0])
    ref = np.sort(ref[np.abs(ref.imag) < 1e-9].real)
    assert np.allclose(np.sort(roots[real]), ref, rtol=1e-8)
