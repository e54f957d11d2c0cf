"""Grunert's compiled solver (track/solvers/grunert.py) against ground truth: the true distances
and pose of random and near-cylinder problems (track.testing), candidates that solve system (1),
a problem with no usable quartic, and its numba disk cache."""

import numpy as np
import pytest

from track import solve_p3p
from track.conventions import cosines_from_bearings
from track.solvers.grunert import COMPILED_SOURCES, drop_stale_cache, grunert_distances
from track.solvers.problem import Problem, law_of_cosines_residual, sides_of
from track.testing import danger_cylinder_problems, ground_truth_found, poselib_problems

from ..stats import fewest_events


def _problem(prob):
    return Problem.from_cosines_and_sides(cosines_from_bearings(prob.bearings),
                                          sides_of(prob.points_world))


def _true_distances(prob):
    """(N, 3) distances from the true camera centre to P1, P2, P3 (world units)."""
    Xc = np.einsum("nij,nkj->nki", prob.R_cam_world, prob.points_world) + prob.t_cam[:, None]
    return np.linalg.norm(Xc, axis=-1)


def test_unrefined_candidates_contain_the_true_distances():
    # Model: the truth is among the unrefined candidates to 1e-6 (relative) on each problem with
    # probability >= 0.999 (seed 31: 2000 of 2000).
    prob = poselib_problems(2000, seed=31)
    P = _problem(prob)
    dist, ok, _ = grunert_distances(P)
    assert dist.shape == (2000, 4, 3) and ok.shape == (2000, 4)
    truth = _true_distances(prob) / P.scale[:, None]
    rel = np.abs(dist - truth[:, None]).max(-1) / truth.max(-1)[:, None]
    found = np.where(ok, rel, np.inf).min(1) < 1e-6
    assert found.sum() >= fewest_events(len(prob), 0.999)
    # every accepted candidate solves system (1) (normalised units), not the truth alone
    F = np.abs(law_of_cosines_residual(dist, P)).max(-1)
    assert np.all(F[ok] < 1e-6)
    assert np.all(dist[ok][:, [0, 2]] > 0)  # s1 and s3 = v s1 (v > 0); s2 = u s1 may be < 0


def test_solutions_are_the_true_pose_and_distances():
    prob = poselib_problems(3000, seed=32)
    sol = solve_p3p(prob.bearings, prob.points_world, method="grunert")
    assert ground_truth_found(sol, prob).all()
    truth = _true_distances(prob)
    d = np.abs(sol.distances - truth[:, None]).max(-1) / truth.max(-1)[:, None]
    assert np.all(np.nanmin(np.where(sol.valid, d, np.nan), axis=1) < 1e-9)
    assert np.all(sol.error[sol.valid] < 1e-6)


@pytest.mark.parametrize("refine", [True, False])
def test_one_problem_and_a_batch_agree(refine):
    prob = poselib_problems(50, seed=33)
    batch = solve_p3p(prob.bearings, prob.points_world, method="grunert", refine=refine)
    for i in range(len(prob)):
        poses = solve_p3p(prob.bearings[i], prob.points_world[i], method="grunert", refine=refine)
        assert len(poses) == batch.count[i]
        for k, pose in enumerate(poses):
            assert np.allclose(pose.C_world, batch.C_world[i, k], rtol=0, atol=1e-12)


def test_near_the_cylinder_the_truth_is_found():
    # 1e-3 R outside the danger cylinder (no repeated root): the truth on each problem with
    # probability >= 0.97 (seed 2: 974 of 1000)
    prob = danger_cylinder_problems(500, seed=34, offset=1e-3)
    sol = solve_p3p(prob.bearings, prob.points_world, method="grunert")
    assert ground_truth_found(sol, prob).sum() >= fewest_events(len(prob), 0.97)


def test_a_problem_without_a_usable_quartic_yields_nothing():
    prob = _problem(poselib_problems(3, seed=35))
    prob.p[1] = np.nan
    dist, ok, _ = grunert_distances(prob)
    assert not ok[1].any() and ok[[0, 2]].any()


def test_a_problem_without_a_usable_quartic_has_no_solution_and_the_others_the_truth():
    from track.solvers import grunert

    prob = poselib_problems(3, seed=35)
    P = _problem(prob)
    P.p[1] = np.nan
    sol = grunert.solve_batch(P, prob.bearings, prob.points_world)
    assert not sol.valid[1].any() and np.isnan(sol.error[1]).all()
    assert ground_truth_found(sol, prob)[[0, 2]].all()


@pytest.mark.parametrize("width", [2, 6])
def test_solutions_are_padded_to_max_solutions(monkeypatch, width):
    from track.solvers import solutions

    monkeypatch.setattr(solutions, "MAX_SOLUTIONS", width)
    prob = poselib_problems(200, seed=36)
    sol = solve_p3p(prob.bearings, prob.points_world, method="grunert")
    assert sol.valid.shape == (200, width) and sol.R_world_cam.shape == (200, width, 3, 3)
    assert np.all(np.sort(~sol.valid, axis=1, kind="stable") == ~sol.valid)  # valid first
    assert np.isnan(sol.C_world[~sol.valid]).all() and not sol.double_root[~sol.valid].any()
    assert sol.count.max() <= min(width, 4)
    if width == 6:  # wider than any solution count: every truth is there
        assert ground_truth_found(sol, prob).all()


def test_the_disk_cache_is_dropped_when_a_compiled_source_changes(tmp_path):
    src, cache = tmp_path / "src", tmp_path / "cache"
    src.mkdir()
    cache.mkdir()
    for name in COMPILED_SOURCES:
        (src / name).write_text(f"# {name}\n")
    entry = cache / "grunert._candidates_kernel-1.py311.nbi"
    other = cache / "gao_chen_kernel._kernel-1.py311.nbi"
    entry.write_text("index")
    other.write_text("the other kernel's")
    assert drop_stale_cache(src, cache)  # no fingerprint yet
    assert not entry.exists() and other.exists()
    for name in COMPILED_SOURCES:
        entry.write_text("rebuilt")
        assert not drop_stale_cache(src, cache)
        (src / name).write_text("# edited\n")
        assert drop_stale_cache(src, cache) and not entry.exists()
    assert {"grunert.py", "_kernel_roots.py", "_kernel_finish.py", "precise.py",
            "problem.py"} <= set(COMPILED_SOURCES)
