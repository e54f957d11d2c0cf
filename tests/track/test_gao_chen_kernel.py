"""The compiled Gao & Chen (track/solvers/gao_chen_kernel.py) against ground truth: the known
pose of random, degenerate and danger-cylinder problems, every solution that two independent
solvers (Grunert's, PoseLib's) agree on and no other, well-formed padded output, no row left to
the fallback; the same source run without compilation; the tolerances it reads; the input checks.

Counts of problems are held to a binomial model (tests/stats.py): a stated rate per problem,
and any count Bin(n, rate) does not make rarer than ALPHA."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from track import TrackError, solve_p3p
from track.solvers.checks import check_problem
from track.solvers.front import _solve
from track.solvers.gao_chen_kernel import solve_batch
from track.solvers.problem import sides_of
from track.solvers.tolerances import TOLERANCES
from track.testing import DEGENERATE_FAMILIES, danger_cylinder_problems, \
    degenerate_problems, ground_truth_found, poselib_problems

from ..stats import fewest_events, most_events

ROOT = Path(__file__).resolve().parents[2]

#: The rate at which a solver may miss the true pose of a random or degenerate problem (PoseLib's
#: criterion, track.testing.ground_truth_found), or a solution two other solvers agree on;
#: Lambda Twist misses about 1 in 10^6 (seeds 11, 21: none of 40,000).
MISS_RATE = 1e-4


def _solve_checked(prob, refine=True):
    """(solutions, rows the kernel flagged) for Problems, through the kernel alone."""
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    return solve_batch(B, P, refine)


def assert_well_formed(sol, prob):
    """Valid solutions first, each within the acceptance test, NaN padding, flags only on
    solutions, and no two solutions of a problem within ``dedup`` of each other (normalised
    units) unless both are flagged (two distinct roots of a nearly repeated root)."""
    v = sol.valid
    assert np.all(v[:, :-1] | ~v[:, 1:])
    assert np.all(sol.error[v] <= TOLERANCES.accept) and np.all(np.isnan(sol.error[~v]))
    assert np.all(np.isnan(sol.R_world_cam[~v])) and np.all(np.isnan(sol.C_world[~v]))
    assert np.all(np.isnan(sol.distances[~v])) and not np.any(sol.double_root[~v])
    assert np.all(sol.distances[v] > 0)
    R = sol.R_world_cam[v]
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-9)
    scale = sides_of(prob.points_world).max(axis=1)
    d = np.abs(sol.distances[:, :, None] - sol.distances[:, None]).max(-1) / scale[:, None, None]
    pair = v[:, :, None] & v[:, None] & ~np.eye(4, dtype=bool)
    close = pair & (d <= TOLERANCES.dedup)
    flagged = sol.double_root[:, :, None] & sol.double_root[:, None]
    assert not np.any(close & ~flagged)


def has_every_solution_of(a, b, tol=1e-6):
    """(N,) bool: every solution of b has a solution of a within tol (camera centres)."""
    d = np.linalg.norm(b.C_world[:, :, None] - a.C_world[:, None], axis=-1)
    d = np.where(b.valid[:, :, None] & a.valid[:, None], d, np.inf)
    return ~(b.valid & ~(d.min(2) < tol)).any(1)


def assert_truth_found(sol, prob, rate=MISS_RATE):
    missed = ~ground_truth_found(sol, prob)
    assert missed.sum() <= most_events(len(prob), rate), np.nonzero(missed)[0]


def test_random_problems_give_the_truth_and_exactly_the_solutions_other_solvers_agree_on():
    prob = poselib_problems(20_000, seed=11)
    ours, full = _solve_checked(prob)
    assert not full.any()
    assert_well_formed(ours, prob)
    assert_truth_found(ours, prob)
    grunert = solve_p3p(prob.bearings, prob.points_world, method="grunert")
    poselib = solve_p3p(prob.bearings, prob.points_world, method="poselib")
    agreed = has_every_solution_of(grunert, poselib) & has_every_solution_of(poselib, grunert)
    assert agreed.mean() > 0.999  # the two references themselves agree almost everywhere
    # every solution they agree on is ours, and we return none that neither has
    missing = agreed & ~has_every_solution_of(ours, grunert)
    extra = ~has_every_solution_of(grunert, ours) & ~has_every_solution_of(poselib, ours)
    assert missing.sum() <= most_events(len(prob), MISS_RATE), np.nonzero(missing)[0]
    assert extra.sum() <= most_events(len(prob), MISS_RATE), np.nonzero(extra)[0]


def test_unrefined_solutions_pass_the_acceptance_test_and_are_solutions():
    # Unrefined, a solution's bearing error is the round-off of f1's coefficients magnified by
    # the quartic's conditioning: some fail the acceptance test (seeds 12, 22: 92 % and 94 %
    # of the refined solutions pass it, the truth among them on 95 % and 96 % of problems), but
    # every one returned is one of the refined solutions.
    prob = poselib_problems(3000, seed=12)
    raw, full = _solve_checked(prob, refine=False)
    refined, _ = _solve_checked(prob)
    assert not full.any()
    assert_well_formed(raw, prob)
    assert has_every_solution_of(refined, raw).all()
    assert has_every_solution_of(raw, refined).mean() > 0.9
    assert ground_truth_found(raw, prob).mean() > 0.93


@pytest.mark.parametrize("family", DEGENERATE_FAMILIES)
def test_degenerate_families_give_the_truth_on_every_problem(family):
    prob = degenerate_problems(family, 150, seed=13)
    ours, full = _solve_checked(prob)
    assert not full.any()
    assert_well_formed(ours, prob)
    assert ground_truth_found(ours, prob).all()


def _flagged_nearest_truth(sol, prob):
    d = np.linalg.norm(sol.C_world - prob.C_world[:, None], axis=-1)
    return sol.double_root[np.arange(len(prob)), np.argmin(np.where(sol.valid, d, np.inf), 1)]


@pytest.mark.parametrize("offset,flagged", [(0.0, 0.99), (1e-6, 0.95), (1e-3, 0.7)])
def test_on_and_next_to_the_danger_cylinder_the_truth_is_found_as_a_flagged_double_root(
        offset, flagged):
    # On the cylinder two solutions merge: the one nearest the truth is returned flagged as a
    # repeated root (seeds 14, 24: 99.75 % on it, 98-99 % at 1e-6 R, 81-84 % at 1e-3 R, where
    # the partner is still within ``dedup`` on most problems); the truth is found to 1e-4
    # (1200 of 1200 on each seed).
    prob = danger_cylinder_problems(400, seed=14, offset=offset)
    ours, full = _solve_checked(prob)
    assert not full.any()
    assert_well_formed(ours, prob)
    found = ground_truth_found(ours, prob, tol=1e-4)
    assert found.sum() >= fewest_events(len(prob), 0.999)
    assert _flagged_nearest_truth(ours, prob)[found].mean() >= flagged


def test_the_source_run_without_compilation_gives_the_same_solutions(tmp_path):
    # NUMBA_DISABLE_JIT runs the kernel's own source as Python: compilation changes nothing but
    # the rounding of powers (x ** 3 by multiplications), so the solutions agree to round-off
    # (seed 18: 1e-13 or closer) and so does their number.
    prob = poselib_problems(40, seed=18)
    fam = degenerate_problems("I3=0", 10, seed=18)
    cyl = danger_cylinder_problems(10, seed=18, offset=1e-3)
    B = np.concatenate([prob.bearings, fam.bearings, cyl.bearings])
    P = np.concatenate([prob.points_world, fam.points_world, cyl.points_world])
    np.savez(tmp_path / "in.npz", B=B, P=P)
    code = ("import numpy as np, sys; from track.solvers.gao_chen_kernel import solve_batch; "
            "d = np.load(sys.argv[1]); s, full = solve_batch(d['B'], d['P']); "
            "np.savez(sys.argv[2], C=s.C_world, V=s.valid, D=s.double_root, full=full)")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "in.npz"),
                    str(tmp_path / "out.npz")], cwd=ROOT, env=env, check=True, timeout=600)
    plain = np.load(tmp_path / "out.npz")
    compiled, full = solve_batch(B, P)
    assert not full.any() and not plain["full"].any()
    assert np.array_equal(plain["V"].sum(1), compiled.count)
    # the same solutions as sets (two with errors at round-off may swap places), each with the
    # same flag off the cylinder rows, where whether a partner came within ``dedup`` (the flag)
    # is decided by the last bits
    d = np.linalg.norm(compiled.C_world[:, :, None] - plain["C"][:, None], axis=-1)
    d = np.where(compiled.valid[:, :, None] & plain["V"][:, None], d, np.inf)
    j = np.argmin(d, axis=2)
    v = compiled.valid
    assert np.all(np.take_along_axis(d, j[..., None], 2)[..., 0][v] < 1e-9)
    assert len(np.unique(j[v] + 4 * np.nonzero(v)[0])) == v.sum()  # one to one
    same_flag = np.take_along_axis(plain["D"], j, 1) == compiled.double_root
    assert np.all(same_flag[:50][v[:50]])


def test_importing_track_loads_no_compiled_solver():
    # the solvers' compiled modules load (and compile, or read the disk cache) on the first
    # solve, not on import
    mods = ("track.solvers.gao_chen_kernel", "track.solvers.gao_chen",
            "track.solvers._kernel_roots", "track.solvers._kernel_finish",
            "track.solvers._kernel_checks", "track.solvers.grunert")
    code = f"import sys, track; print(sorted(set({mods!r}) & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("n", [1, 400])
@pytest.mark.parametrize("bad,match", [
    ("collinear", r"points_world\[{i}\]: the control points are collinear"),
    ("coincide", r"points_world\[{i}\]: two control points coincide"),
    ("identical", r"bearings_cam\[{i}\]: two bearings are identical"),
])
def test_batches_report_the_first_bad_row(bad, match, n):
    prob = poselib_problems(n, seed=15)
    B, P = prob.bearings.copy(), prob.points_world.copy()
    i = n * 3 // 4
    for row in (i, n - 1):  # the first bad row is named
        if bad == "collinear":
            P[row, 2] = 2 * P[row, 1] - P[row, 0]
        elif bad == "coincide":
            P[row, 2] = P[row, 1]
        else:
            B[row, 2] = B[row, 1]
    with pytest.raises(TrackError, match=match.format(i=i)):
        solve_p3p(B, P)
    if n == 1:  # the scalar call names no row
        with pytest.raises(TrackError, match=match.replace(r"\[{i}\]", "")):
            solve_p3p(B[0], P[0])


def test_bad_points_are_reported_before_bad_bearings():
    prob = poselib_problems(10, seed=19)
    B, P = prob.bearings.copy(), prob.points_world.copy()
    B[2, 2] = B[2, 1]
    P[7, 2] = P[7, 1]
    with pytest.raises(TrackError, match=r"points_world\[7\]: two control points coincide"):
        solve_p3p(B, P)


def test_the_kernel_takes_its_tolerances_from_the_one_structure():
    # the acceptance test and the deduplication read TOLERANCES' fields by name: another value
    # changes what the kernel returns, without a second compiled kernel
    prob = poselib_problems(200, seed=17)
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    base, _ = solve_batch(B, P)
    assert ground_truth_found(base, prob).all()
    none, _ = solve_batch(B, P, tol=TOLERANCES._replace(accept=1e-300))
    assert not none.valid.any()
    # distances of one problem's solutions differ by less than 10 (the longest side is 1): with
    # dedup = 10 every problem keeps one solution, flagged as a repeated root where there were more
    one, _ = solve_batch(B, P, tol=TOLERANCES._replace(dedup=10.0))
    assert (base.count > 1).mean() > 0.3 and np.all(one.count == 1)
    assert np.all(one.double_root[base.count > 1, 0])
    assert len(solve_batch.__globals__["_kernel"].signatures) == 1


def test_flagged_rows_take_grunerts_solver(monkeypatch):
    import track.solvers.gao_chen_kernel as k
    real = k.solve_batch

    def flag_every_seventh(B, P, refine=True):
        out, full = real(B, P, refine)
        full[::7] = True
        out.R_world_cam[::7] = 0.0  # what the kernel leaves there must not survive
        out.valid[::7] = False
        return out, full

    prob = poselib_problems(700, seed=16)
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    with np.errstate(all="ignore"):
        grunert = _solve("grunert", B[::7], P[::7], True)
        alone = _solve("gao-chen", B, P, True)
        monkeypatch.setattr(k, "solve_batch", flag_every_seventh)
        mixed = _solve("gao-chen", B, P, True)
    for f in ("R_world_cam", "C_world", "distances", "valid", "double_root", "error"):
        assert np.array_equal(getattr(mixed, f)[::7], getattr(grunert, f), equal_nan=True)
        rest = np.ones(len(B), bool)
        rest[::7] = False
        assert np.array_equal(getattr(mixed, f)[rest], getattr(alone, f)[rest], equal_nan=True)
    assert ground_truth_found(mixed, prob).all()


def test_the_disk_cache_is_dropped_when_a_compiled_source_changes(tmp_path):
    from track.solvers.gao_chen_kernel import COMPILED_SOURCES, drop_stale_cache

    src, cache = tmp_path / "src", tmp_path / "cache"
    src.mkdir()
    for name in COMPILED_SOURCES:
        (src / name).write_text(f"# {name}\n")
    cache.mkdir()
    (cache / "gao_chen_kernel._kernel-1.py311.nbi").write_text("index")
    (cache / "other_module._f-3.py311.nbi").write_text("someone else's")
    assert drop_stale_cache(src, cache)  # no fingerprint yet: the cache is not trusted
    assert not (cache / "gao_chen_kernel._kernel-1.py311.nbi").exists()
    assert (cache / "other_module._f-3.py311.nbi").exists()
    (cache / "gao_chen_kernel._kernel-1.py311.nbi").write_text("rebuilt")
    assert not drop_stale_cache(src, cache)  # sources unchanged: kept
    assert (cache / "gao_chen_kernel._kernel-1.py311.nbi").exists()
    for name in COMPILED_SOURCES[1:]:  # each compiled source counts
        (src / name).write_text("# edited\n")
        assert drop_stale_cache(src, cache)
        assert not (cache / "gao_chen_kernel._kernel-1.py311.nbi").exists()
        (cache / "gao_chen_kernel._kernel-1.py311.nbi").write_text("rebuilt")
        assert not drop_stale_cache(src, cache)
    assert {"gao_chen.py", "_kernel_roots.py", "_kernel_finish.py", "precise.py",
            "_gao_chen_generated.py", "grunert.py", "problem.py"} <= set(COMPILED_SOURCES)
