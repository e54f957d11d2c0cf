"""The compiled Gao & Chen (track/solvers/gao_chen_kernel.py) against the numpy path it replaces:
the same solutions (as sets, to round-off), the same double-root flags, on random, degenerate and
danger-cylinder problems; each path finds the known true pose there on its own; the rows it
leaves to numpy are rare; the input screen of check_problem changes no error.

Counts of problems are held to a binomial model (tests/stats.py): a stated rate per problem,
and any count Bin(n, rate) does not make rarer than ALPHA."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from track.testing import DEGENERATE_FAMILIES, danger_cylinder_problems, \
    degenerate_problems, ground_truth_found, poselib_problems
from track import TrackError, solve_p3p
from track.solvers.gao_chen_kernel import solve_batch
from track.solvers.checks import check_problem
from track.solvers.front import _solve

from ..stats import fewest_events, most_events

ROOT = Path(__file__).resolve().parents[2]


def _both(prob, refine=True):
    """(compiled + full path, pure numpy, rows the kernel left to numpy) for Problems."""
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    with np.errstate(all="ignore"):
        compiled = _solve("gao-chen", B, P, refine)
        numpy_ = _solve("gao-chen", B, P, refine, compiled=False)
    _, full = solve_batch(B, P, refine)
    return compiled, numpy_, full


def rows_that_differ(a, b, tol=1e-9, flags=True):
    """(N,) bool: problems whose solution sets differ between a and b: another count, a
    solution of a with no solution of b within tol (centre, rotation, distances) or with
    another double-root flag (unless not ``flags``); the order within a problem does not
    matter."""
    d = np.linalg.norm(a.C_world[:, :, None] - b.C_world[:, None], axis=-1)
    d = np.where(a.valid[:, :, None] & b.valid[:, None], d, np.inf)
    j = np.argmin(d, axis=2)  # each solution of a against the nearest of b
    take = lambda x: np.take_along_axis(x, j.reshape(j.shape + (1,) * (x.ndim - 2)), 1)
    v = a.valid
    far = (np.abs(a.C_world - take(b.C_world)).max(-1) > tol) | \
        (np.abs(a.R_world_cam - take(b.R_world_cam)).max((-1, -2)) > tol) | \
        (np.abs(a.distances - take(b.distances)).max(-1) > tol) | \
        ((a.double_root != take(b.double_root)) & flags)
    jj = np.sort(np.where(v, j, -1 - np.arange(4)), axis=1)  # one-to-one: none of b twice
    return (a.valid.sum(1) != b.valid.sum(1)) | (v & far).any(1) | \
        (jj[:, 1:] == jj[:, :-1]).any(1)


def assert_well_formed(sol):
    v = sol.valid
    assert np.all(v[:, :-1] | ~v[:, 1:])  # valid solutions first
    assert np.all(sol.error[v] <= 1e-9) and np.all(np.isnan(sol.error[~v]))
    assert np.all(np.isnan(sol.R_world_cam[~v])) and np.all(np.isnan(sol.C_world[~v]))
    assert not np.any(sol.double_root[~v])


#: Next to a repeated root the numpy path's own answer changes when the input moves by one unit
#: in the last place, about one random problem in 20,000, and the compiled one rounds
#: differently: the rate at which the two paths may differ off the cylinder.
ULP_SENSITIVE = 1 / 20_000

#: The rate at which a solver may miss the true pose of a random or degenerate problem (PoseLib's
#: criterion, track.testing.ground_truth_found); Lambda Twist misses about 1 in 10^6.
MISS_RATE = 1e-4


def assert_same_solutions(compiled, numpy_):
    """The same solutions on all problems but those the binomial model at ULP_SENSITIVE allows."""
    assert_well_formed(compiled)
    differ = rows_that_differ(compiled, numpy_) | rows_that_differ(numpy_, compiled)
    assert differ.sum() <= most_events(len(differ), ULP_SENSITIVE), np.nonzero(differ)[0]


def assert_truth_found(sol, prob, what):
    """Ground truth, not one path against the other: each path finds the known true pose."""
    missed = ~ground_truth_found(sol, prob)
    assert missed.sum() <= most_events(len(prob), MISS_RATE), (what, np.nonzero(missed)[0])


def test_random_problems_match_the_numpy_path_and_stay_compiled():
    prob = poselib_problems(20_000, seed=11)
    compiled, numpy_, full = _both(prob)
    assert_same_solutions(compiled, numpy_)
    assert_truth_found(compiled, prob, "compiled")
    assert_truth_found(numpy_, prob, "numpy")
    # No random problem needs the numpy path today (it takes the rows whose quartic the
    # compiled companion-matrix solver fails on); about one in five takes a safeguard or a
    # degenerate component, and one in twenty the companion matrix, inside the kernel.
    assert full.mean() < 0.01


def test_unrefined_solutions_match_the_numpy_path_inside_the_acceptance_test():
    # Unrefined, a solution's bearing error is the round-off of f1's coefficients (a sum of
    # large terms that cancel: numpy's powers and the compiled ones differ in the last bit),
    # magnified by the quartic's conditioning; whether an error near ACCEPT_TOL passes then
    # differs between the two paths. Solutions clearly inside it agree.
    a, b, _ = _both(poselib_problems(3000, seed=12), refine=False)
    assert_well_formed(a)
    assert np.mean(np.all(a.valid == b.valid, axis=1)) > 0.95
    d = np.linalg.norm(a.C_world[:, :, None] - b.C_world[:, None], axis=-1)
    d = np.where(a.valid[:, :, None] & b.valid[:, None], d, np.inf)
    for sol, nearest in ((a, d.min(axis=2)), (b, d.min(axis=1))):
        alone = sol.valid & ~(nearest < 1e-6)
        assert np.all(sol.error[alone] > 1e-13)


@pytest.mark.parametrize("family", DEGENERATE_FAMILIES)
def test_degenerate_families_match_the_numpy_path(family):
    prob = degenerate_problems(family, 150, seed=13)
    compiled, numpy_, full = _both(prob)
    assert_same_solutions(compiled, numpy_)
    assert_truth_found(compiled, prob, "compiled")
    assert_truth_found(numpy_, prob, "numpy")
    assert not full.any()


def _flagged_nearest_truth(sol, prob):
    d = np.linalg.norm(sol.C_world - prob.C_world[:, None], axis=-1)
    return sol.double_root[np.arange(len(prob)), np.argmin(np.where(sol.valid, d, np.inf), 1)]


@pytest.mark.parametrize("offset,differ", [(0.0, None), (1e-6, 0.0667), (1e-3, 0.0025)])
def test_danger_cylinder_problems_match_the_numpy_path_statistically(offset, differ):
    # ``differ``: the rate at which the solutions themselves differ to 1e-9 between the paths
    # off the cylinder, measured on seeds 101-103 (1200 problems per offset: 80 and 3).
    # Next to the cylinder both paths polish the solutions against the inputs as given
    # (track.solvers.precise): they agree to 1e-9 where the solutions are resolved. On the cylinder
    # the repeated root is split by the inputs' own rounding (into two real roots or a complex
    # pair, known to about 1e-8, a stalled candidate between them) and the paths round
    # differently: the numpy path's own answer changes to 1e-9 on 88 % (offset 0), 27 % (1e-6)
    # and 0.5 % (1e-3) of these problems when one bearing moves by one unit in the last place,
    # and its count on 15 %, 0.5 % and none. Compare what that noise leaves alone.
    prob = danger_cylinder_problems(400, seed=14, offset=offset)
    compiled, numpy_, full = _both(prob)
    assert_well_formed(compiled)
    assert not full.any()
    found_c = ground_truth_found(compiled, prob, tol=1e-4)
    found_n = ground_truth_found(numpy_, prob, tol=1e-4)
    assert abs(found_c.mean() - found_n.mean()) <= 0.01
    # both find the truth with probability >= 0.999 (seeds 101-103: 1200 of 1200 per offset)
    assert found_c.sum() >= fewest_events(len(prob), 0.999)
    assert found_n.sum() >= fewest_events(len(prob), 0.999)
    flagged_c = _flagged_nearest_truth(compiled, prob)[found_c].mean()
    flagged_n = _flagged_nearest_truth(numpy_, prob)[found_n].mean()
    assert abs(flagged_c - flagged_n) <= 0.03
    # each solution has a counterpart in the other answer (up to the repeated root's
    # accuracy) on nearly every problem
    d = np.linalg.norm(compiled.C_world[:, :, None] - numpy_.C_world[:, None], axis=-1)
    d = np.where(compiled.valid[:, :, None] & numpy_.valid[:, None], d, np.inf)
    alone = (compiled.valid & ~(d.min(2) < 1e-4)).any(1) | \
        (numpy_.valid & ~(d.min(1) < 1e-4)).any(1)
    assert alone.mean() <= 0.01
    # off the cylinder the solutions themselves agree to 1e-9 (the double-root flags, which
    # say whether another candidate came within DEDUP_TOL, can differ)
    if differ is not None:
        rows = rows_that_differ(compiled, numpy_, flags=False) | \
            rows_that_differ(numpy_, compiled, flags=False)
        assert rows.sum() <= most_events(len(prob), differ)


def test_importing_track_compiles_nothing():
    code = "import sys, track; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=60)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("bad,match", [
    ("collinear", r"points_world\[300\]: the control points are collinear"),
    ("coincide", r"points_world\[300\]: two control points coincide"),
    ("identical", r"bearings_cam\[300\]: two bearings are identical"),
])
def test_large_batches_report_bad_rows_as_before(bad, match):
    prob = poselib_problems(400, seed=15)
    B, P = prob.bearings.copy(), prob.points_world.copy()
    if bad == "collinear":
        P[300, 2] = 2 * P[300, 1] - P[300, 0]
    elif bad == "coincide":
        P[300, 2] = P[300, 1]
    else:
        B[300, 2] = B[300, 1]
    with pytest.raises(TrackError, match=match):
        solve_p3p(B, P)


def test_the_kernel_takes_its_tolerances_from_the_one_structure():
    # the acceptance test and the degenerate components read TOLERANCES' fields by name:
    # another value changes what the kernel returns, without a second compiled kernel
    from track.solvers.tolerances import TOLERANCES

    prob = degenerate_problems("orthogonal", 50, seed=17)
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    base, _ = solve_batch(B, P)
    assert ground_truth_found(base, prob).all()
    none, _ = solve_batch(B, P, tol=TOLERANCES._replace(accept=1e-300))
    assert not none.valid.any()
    # distances of one problem's solutions differ by less than 10 (the longest side is 1): with
    # dedup = 10 every problem keeps one solution, flagged as a repeated root where there were more
    prob = poselib_problems(200, seed=17)
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    base, _ = solve_batch(B, P)
    one, _ = solve_batch(B, P, tol=TOLERANCES._replace(dedup=10.0))
    assert (base.count > 1).mean() > 0.3 and np.all(one.count == 1)
    assert np.all(one.double_root[base.count > 1, 0])
    assert len(solve_batch.__globals__["_kernel"].signatures) == 1


def test_flagged_rows_take_the_numpy_path(monkeypatch):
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
        numpy_ = _solve("gao-chen", B, P, True, compiled=False)
        monkeypatch.setattr(k, "solve_batch", flag_every_seventh)
        mixed = _solve("gao-chen", B, P, True)
    for f in ("R_world_cam", "C_world", "distances", "valid", "double_root", "error"):
        assert np.array_equal(getattr(mixed, f)[::7], getattr(numpy_, f)[::7], equal_nan=True)
    assert not rows_that_differ(mixed, numpy_).any()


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
    (src / "precise.py").write_text("# edited\n")
    assert drop_stale_cache(src, cache)
    assert not (cache / "gao_chen_kernel._kernel-1.py311.nbi").exists()
