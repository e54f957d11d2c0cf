"""The filter's compiled kernels (track/tracker/_kernels.py) called directly and compared with
independent computations: the cosines from the bearings' geometry, their Jacobian from finite
differences, and the linear algebra (solves, inverses, the Gauss-Newton steps, the profile's
steps in a plane, the Kalman update) from numpy's, to the bit where the kernels promise
numpy's bits.

The file also runs with ``NUMBA_DISABLE_JIT=1``, as ``./dev.sh mutate`` runs these kernels: the
LLVM fma intrinsic cannot run in Python, so a correctly rounded fma stands in for it there
(tests/track/conftest.py).
"""

import math

import numba
import numpy as np
import pytest

from track import DangerCylinder
from track.testing import points_on_circle
from track.tracker import _kernels


@pytest.fixture(scope="module")
def cyl():
    return DangerCylinder(points_on_circle(radius=2.0))


@pytest.fixture(scope="module")
def k(cyl):
    return cyl.canonical


@pytest.fixture(scope="module")
def kc(k):
    return _kernels.constants(k)


def _positions(rng, n):
    """Canonical positions off the danger cylinder (|rho - 1| > 0.2), above the plane."""
    phi = rng.uniform(-np.pi, np.pi, n)
    rho = np.where(rng.uniform(size=n) < 0.5, rng.uniform(0.2, 0.8, n), rng.uniform(1.2, 2.0, n))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(0.5, 3.0, n)], axis=1)


def _geometric_cosines(p, k):
    """c_j = cos of the angle at p between the bearings to the two control points other than j."""
    P = np.array([[k.x1, k.y1, 0.0], [k.x2, k.y2, 0.0], [k.x3, k.y3, 0.0]])
    b = P[None, :, :] - np.asarray(p)[:, None, :]
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([np.sum(b[:, 1] * b[:, 2], -1), np.sum(b[:, 2] * b[:, 0], -1),
                     np.sum(b[:, 0] * b[:, 1], -1)], axis=-1)


def _cost(q, c_meas, W, prior, Pinv, k):
    e, d = c_meas - _geometric_cosines(q, k), q - prior
    return np.einsum("mi,mij,mj->m", e, W, e) + np.einsum("mi,mij,mj->m", d, Pinv, d)


def _spd(rng, n, dim, scale):
    L = rng.normal(size=(n, dim, dim))
    return scale * (L @ np.swapaxes(L, -1, -2) + dim * np.eye(dim))


def _measurement(p, kc):
    """c and H = dc/dp from the measurement kernel (checked on its own below)."""
    p = np.ascontiguousarray(p, dtype=float).reshape(-1, 3)
    c, H = np.empty_like(p), np.empty((len(p), 3, 3))
    _kernels.cosines_jacobian_rows(p, kc, c, H)
    return c, H


# --- the small helpers ---------------------------------------------------------------------

def test_constants_are_the_canonical_points_fields_as_floats(k):
    kc = _kernels.constants(k)
    assert kc._fields == tuple(f for f in type(k).__dataclass_fields__)
    for name in kc._fields:
        assert type(getattr(kc, name)) is float and getattr(kc, name) == getattr(k, name)


def test_as_rows_gives_contiguous_float_rows():
    p = np.arange(24).reshape(2, 4, 3)
    rows = _kernels.as_rows(p)
    assert rows.shape == (8, 3) and rows.dtype == np.float64 and rows.flags.c_contiguous
    assert np.array_equal(rows, p.reshape(8, 3))
    t = np.arange(12.0).reshape(3, 4).T                      # not contiguous
    assert _kernels.as_rows(t).flags.c_contiguous and np.array_equal(_kernels.as_rows(t), t)


def test_drop_stale_cache_drops_only_this_modules_files(tmp_path):
    src, cache = tmp_path / "track", tmp_path / "cache"
    for name in _kernels.COMPILED_SOURCES:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        (src / name).write_text(name)
    assert not _kernels.drop_stale_cache(src, cache)
    mine, other = cache / "_kernels.update_rows-9.py311.nbc", cache / "grunert.f-1.py311.nbc"
    mine.write_text("x")
    other.write_text("x")
    assert not _kernels.drop_stale_cache(src, cache) and mine.exists()
    (src / "cosines.py").write_text("changed")
    assert _kernels.drop_stale_cache(src, cache)
    assert not mine.exists() and other.exists()


def test_matmul_helpers_are_numpy_matmul_to_the_bit():
    rng = np.random.default_rng(10)
    out = np.empty((3, 3))
    for _ in range(20):
        A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        _kernels._matmul3(A, B, out)
        assert np.array_equal(out, A @ B)
        _kernels._matmul3_at(A, B, out)
        assert np.array_equal(out, A.T @ B)
        x = rng.normal(size=3)
        assert [_kernels._matvec3(A, *x, i) for i in range(3)] == list(np.einsum("ij,j->i", A, x))
    for shape in ((6, 6, 6), (3, 6, 3), (6, 3, 3)):
        A, B = rng.normal(size=shape[:2]), rng.normal(size=shape[1:])
        out = np.empty((shape[0], shape[2]))
        _kernels._matmul(A, B, out)
        assert np.array_equal(out, A @ B)


def test_np_maximum_and_minimum_are_numpys_nan_included():
    for a, b in ((1.0, 2.0), (2.0, 1.0), (3.0, 3.0), (math.nan, 1.0), (1.0, math.nan)):
        for ours, theirs in ((_kernels._np_maximum, np.maximum), (_kernels._np_minimum, np.minimum)):
            assert np.array_equal(ours(a, b), theirs(a, b), equal_nan=True), (ours, a, b)


# --- the solves and inverses ---------------------------------------------------------------

#: 3 x 3 matrices that take each of the LU's pivoting branches, ties included.
PIVOTING = [
    [[4.0, 1.0, 2.0], [1.0, 3.0, 0.5], [2.0, 0.5, 5.0]],     # no exchange
    [[1.0, 2.0, 3.0], [-5.0, 1.0, 2.0], [2.0, 7.0, 1.0]],    # row 1 first
    [[1.0, 2.0, 3.0], [2.0, 1.0, 2.0], [-5.0, 7.0, 1.0]],    # row 2 first
    [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [-4.0, 7.0, 1.0]],    # rows 1 and 2 tie: row 1
    [[4.0, 2.0, 3.0], [4.0, 5.0, 6.0], [1.0, 7.0, 1.0]],     # rows 0 and 1 tie: row 0
    [[4.0, 2.0, 3.0], [1.0, 5.0, 6.0], [4.0, 7.0, 1.0]],     # rows 0 and 2 tie: row 0
    [[1.0, 2.0, 3.0], [1.0, 2.0, 7.0], [1.0, 5.0, 1.0]],     # second pivot from row 2
    [[2.0, 1.0, 3.0], [1.0, 3.0, 7.0], [1.0, -2.5, 1.0]],    # second pivots tie: row 1
    [[0.0, 1.0, 2.0], [1.0, 0.0, 0.0], [0.0, 3.0, 1.0]],     # zero leading entry
]


def _matrices(seed, n=60):
    rng = np.random.default_rng(seed)
    ties = []   # the second pivots tie (|4| = |-4|, |0.85 - 0.15| = |-0.85 - 0.15| ...): row 1 stays
    for r in rng.normal(size=(8, 3)):
        ties += [np.array([[4.0, 2.0, r[0]], [2.0, 5.0, r[1]], [1.0, -3.5, r[2]]]),
                 np.array([[1.75, 0.25, r[0]], [0.875, 1.125, r[1]], [0.4375, -0.875, r[2]]])]
    return [np.array(A) for A in PIVOTING] + ties + list(rng.normal(size=(n, 3, 3)))


def _tiny_first_column(rng, n, dim):
    """Matrices whose first pivot lies between 1 / DBL_MAX and LAPACK's safe minimum."""
    A = rng.normal(size=(n, dim, dim))
    A[:, :, 0] *= 1e-308 / np.abs(A[:, :, 0]).max(axis=1, keepdims=True)
    return A


def test_solve3_is_numpys_solve_to_the_bit():
    rng = np.random.default_rng(11)
    x = np.empty(3)
    for A in _matrices(12):
        b = rng.normal(size=3)
        _kernels._solve3(A, b, x)
        assert np.array_equal(x, np.linalg.solve(A, b)), A


def test_solve2_is_numpys_solve_to_the_bit():
    rng = np.random.default_rng(13)
    mats = [[[1.0, 2.0], [3.0, 4.0]], [[3.0, 4.0], [1.0, 2.0]], [[-3.0, 1.0], [3.0, 2.0]],
            [[0.0, 1.0], [2.0, 5.0]]]
    for A in [np.array(A) for A in mats] + list(rng.normal(size=(60, 2, 2))):
        b = rng.normal(size=2)
        x = np.array(_kernels._solve2(A, b[0], b[1]))
        assert np.array_equal(x, np.linalg.solve(A, b)), A


def test_tiny_pivots_go_to_lapack():
    tiny = 1e-310
    x = np.empty(3)
    for A in (np.diag([tiny, 2.0, 4.0]), np.diag([2.0, tiny, 4.0]), np.diag([2.0, 4.0, tiny])):
        b = np.diag(A) * np.array([1.0, 0.5, 2.0])
        _kernels._solve3(A, b, x)
        assert np.array_equal(x, np.linalg.solve(A, b))
        out = np.empty((3, 3))
        assert all(math.isnan(u) for u in _kernels._inv3(A, out))
        assert np.array_equal(out, np.linalg.inv(A), equal_nan=True)
        assert _kernels._inv3_slogdet(A, out) == np.linalg.slogdet(A)[1]
    for A in (np.diag([tiny, 2.0]), np.diag([2.0, tiny])):
        b = np.diag(A) * np.array([1.0, 2.0])
        x2 = np.array(_kernels._solve2(A, b[0], b[1]))
        assert np.array_equal(x2, np.linalg.solve(A, b))
    rng = np.random.default_rng(16)     # a first pivot whose reciprocal is finite: still LAPACK
    for A in _tiny_first_column(rng, 10, 3):
        b = A @ rng.normal(size=3)
        _kernels._solve3(A, b, x)
        assert np.array_equal(x, np.linalg.solve(A, b))
    for A in _tiny_first_column(rng, 10, 2):
        b = A @ rng.normal(size=2)
        assert np.array_equal(np.array(_kernels._solve2(A, b[0], b[1])), np.linalg.solve(A, b))


def test_a_pivot_of_exactly_the_safe_minimum_solves_as_numpy_does():
    tiny = np.finfo(float).tiny             # 2^-1022: its reciprocal is exact
    e = 2.0 ** -1000
    rng = np.random.default_rng(17)
    x, out = np.empty(3), np.empty((3, 3))
    for r in rng.normal(size=(6, 6)):       # u00, u11, u22 in turn exactly +-tiny
        sign = 1.0 if r[5] > 0 else -1.0
        for A, j in ((np.array([[sign * tiny, r[0], r[1]], [0.5 * tiny, r[2], r[3]],
                                [0.25 * tiny, r[4], 1.0]]), 0),
                     (np.array([[2.0, e, r[0]], [1.0, 0.5 * e + sign * tiny, r[1]],
                                [0.5, 0.25 * e, r[2]]]), 1),
                     (np.array([[2.0, 1.0, e], [1.0, 3.0, r[0]],
                                [0.5, 0.25, 0.25 * e + sign * tiny]]), 2)):
            u = _kernels._lu3(A)[0]
            assert abs((u[0], u[3], u[5])[j]) == tiny
            b = rng.normal(size=3)
            _kernels._solve3(A, b, x)
            assert np.array_equal(x, np.linalg.solve(A, b))
            assert _kernels._inv3_slogdet(A, out) == np.linalg.slogdet(A)[1]
            assert np.array_equal(out, np.linalg.inv(A))
    for A in (np.array([[tiny, 1.5], [0.5 * tiny, 0.7]]),
              np.array([[1.5, e], [0.75, 0.5 * e + tiny]])):   # a00, then u11 exactly tiny
        b = rng.normal(size=2)
        assert np.array_equal(np.array(_kernels._solve2(A, b[0], b[1])), np.linalg.solve(A, b))


def test_inv3_is_numpys_inv_and_returns_the_pivots():
    for A in _matrices(14):
        out = np.empty((3, 3))
        u = _kernels._inv3(A, out)
        assert np.array_equal(out, np.linalg.inv(A)), A
        assert math.isclose(abs(u[0] * u[1] * u[2]), abs(np.linalg.det(A)), rel_tol=1e-12)
        logdet = _kernels._inv3_slogdet(A, out)
        assert math.isclose(logdet, np.linalg.slogdet(A)[1], rel_tol=1e-13, abs_tol=1e-14)
    A = np.stack(_matrices(15, 20))
    out = np.empty_like(A)
    _kernels.inv_rows(A, out)
    assert np.array_equal(out, np.linalg.inv(A))


# --- the measurement and the cost -----------------------------------------------------------

def test_cosines_rows_are_the_bearings_cosines(k, kc):
    p = _positions(np.random.default_rng(20), 200)
    c = np.empty_like(p)
    _kernels.cosines_rows(p, kc, c)
    np.testing.assert_allclose(c, _geometric_cosines(p, k), rtol=0, atol=1e-14)
    c2, _ = _measurement(p, kc)
    assert np.array_equal(c2, c)


def test_the_jacobian_is_the_cosines_finite_differences(k, kc):
    p = _positions(np.random.default_rng(21), 40)
    _, H = _measurement(p, kc)
    h = 1e-6
    for j in range(3):
        dp = np.zeros(3)
        dp[j] = h
        fd = (_geometric_cosines(p + dp, k) - _geometric_cosines(p - dp, k)) / (2 * h)
        np.testing.assert_allclose(H[:, :, j], fd, rtol=0, atol=1e-8)


def test_map_cost_rows_are_the_two_quadratic_forms(k, kc):
    rng = np.random.default_rng(22)
    q, prior = _positions(rng, 50), _positions(rng, 50)
    c_meas, W, Pinv = rng.uniform(0.5, 1, (50, 3)), rng.normal(size=(50, 3, 3)), \
        rng.normal(size=(50, 3, 3))
    f = np.empty(50)
    _kernels.map_cost_rows(q, kc, c_meas, W, prior, Pinv, f)
    np.testing.assert_allclose(f, _cost(q, c_meas, W, prior, Pinv, k), rtol=1e-12, atol=1e-14)


# --- Gauss-Newton: the MAP position and the profile ------------------------------------------

def _gauss_newton_system(q, m, c_meas, W, prior, Pinv, kc):
    """A = H^T W H + Pinv and g = H^T W r - Pinv d at q for row m, in numpy."""
    c, H = _measurement(q, kc)
    HtW = H[0].T @ W[m]
    A = HtW @ H[0] + Pinv[m]
    g = np.einsum("ij,j->i", HtW, c_meas[m] - c[0]) - np.einsum("ij,j->i", Pinv[m], q - prior[m])
    return A, g


def _map_reference(p, prior, Pinv, c_meas, W, kc, iterations):
    """The documented iteration, row by row in numpy: steps capped at 0.25 and halved up to four
    times until the cost does not rise, stopping once every row's step is below 1e-12."""
    p = p.copy()
    f = np.empty(len(p))
    _kernels.map_cost_rows(p, kc, c_meas, W, prior, Pinv, f)
    cost = np.empty(1)
    for _ in range(iterations):
        converged = True
        for m in range(len(p)):
            A, g = _gauss_newton_system(p[m], m, c_meas, W, prior, Pinv, kc)
            step = np.linalg.solve(A, g)
            n = math.sqrt((step[0] * step[0] + step[1] * step[1]) + step[2] * step[2])
            step = step * min(1.0, 0.25 / max(n, 1e-300))
            for t in (1.0, 0.5, 0.25, 0.125):
                q = p[m] + t * step
                _kernels.map_cost_rows(q[None], kc, c_meas[m:m + 1], W[m:m + 1],
                                       prior[m:m + 1], Pinv[m:m + 1], cost)
                if cost[0] <= f[m]:
                    p[m], f[m] = q, cost[0]
                    break
            converged &= n < 1e-12
        if converged:
            break
    return p, f


def _map_problem(rng, k, kc, M, noise, prior_scale):
    truth = _positions(rng, M)
    c_meas = _geometric_cosines(truth, k) + noise * rng.normal(size=(M, 3))
    W = _spd(rng, M, 3, 1e5)
    prior = truth + 0.05 * rng.normal(size=(M, 3))
    Pinv = _spd(rng, M, 3, prior_scale)
    return truth, c_meas, W, prior, Pinv


def test_map_position_rows_follow_the_documented_iteration(k, kc):
    rng = np.random.default_rng(30)
    truth, c_meas, W, prior, Pinv = _map_problem(rng, k, kc, 6, 1e-3, 10.0)
    start = truth + np.array([0.6, -0.5, 0.4])                   # far: capped, halved steps
    for iterations in (0, 1, 2, 30):
        p, f = start.copy(), np.empty(len(start))
        _kernels.map_position_rows(p, prior, Pinv, c_meas, W, kc, iterations, f)
        want_p, want_f = _map_reference(start, prior, Pinv, c_meas, W, kc, iterations)
        assert np.array_equal(p, want_p) and np.array_equal(f, want_f), iterations
    assert np.all(np.linalg.norm(_map_reference(start, prior, Pinv, c_meas, W, kc, 1)[0] - start,
                                 axis=1) <= 0.25 + 1e-12)


def test_map_position_rows_reach_the_costs_minimum(k, kc):
    rng = np.random.default_rng(31)
    truth, c_meas, W, prior, Pinv = _map_problem(rng, k, kc, 5, 1e-3, 10.0)
    p, f = truth + 0.02, np.empty(5)
    _kernels.map_position_rows(p, prior, Pinv, c_meas, W, kc, 40, f)
    np.testing.assert_allclose(f, _cost(p, c_meas, W, prior, Pinv, k), rtol=1e-10)
    h = 1e-6
    for j in range(3):                                  # the cost's gradient vanishes there
        dp = np.zeros(3)
        dp[j] = h
        grad = (_cost(p + dp, c_meas, W, prior, Pinv, k)
                - _cost(p - dp, c_meas, W, prior, Pinv, k)) / (2 * h)
        assert np.all(np.abs(grad) < 1e-4 * (1 + f)), grad


def test_map_position_rows_stop_when_every_step_is_tiny(k, kc):
    rng = np.random.default_rng(32)
    truth = _positions(rng, 3)
    c_meas = _geometric_cosines(truth, k)
    W, Pinv = _spd(rng, 3, 3, 1e4), _spd(rng, 3, 3, 1.0)
    p, f = truth.copy(), np.empty(3)                    # at the minimum: no step to take
    _kernels.map_position_rows(p, truth, Pinv, c_meas, W, kc, 5, f)
    np.testing.assert_allclose(p, truth, rtol=0, atol=1e-13)
    assert np.all(f < 1e-20)


def test_the_iterations_stop_once_every_rows_step_is_below_1e12(k, kc):
    rng = np.random.default_rng(35)
    M = 6
    truth = _positions(rng, M)
    c_meas, W, Pinv = _geometric_cosines(truth, k), _spd(rng, M, 3, 1e5), _spd(rng, M, 3, 1.0)
    start = truth + 1e-13 * rng.normal(size=(M, 3))      # steps below 1e-12 from the first
    once, more, f = start.copy(), start.copy(), np.empty(M)
    _kernels.map_position_rows(once, truth, Pinv, c_meas, W, kc, 1, f)
    again = once.copy()
    _kernels.map_position_rows(again, truth, Pinv, c_meas, W, kc, 1, f)
    _kernels.map_position_rows(more, truth, Pinv, c_meas, W, kc, 5, f)
    assert np.all(np.linalg.norm(once - start, axis=1) < 1e-12)
    assert not np.array_equal(again, once)      # a second iteration would still move them ...
    assert np.array_equal(more, once)           # ... but the first one was the last
    # beside a row whose step is exactly 1e-12 (a flat measurement, a unit prior) they go on
    c_meas2 = np.concatenate([c_meas, _geometric_cosines([[0.0, 0.0, 1.0]], k)])
    W2 = np.concatenate([W, np.zeros((1, 3, 3))])
    prior2 = np.concatenate([truth, [[0.0, 0.0, 1.0]]])
    Pinv2 = np.concatenate([Pinv, np.eye(3)[None]])
    start2 = np.concatenate([start, [[1e-12, 0.0, 1.0]]])
    both, f2 = start2.copy(), np.empty(M + 1)
    _kernels.map_position_rows(both, prior2, Pinv2, c_meas2, W2, kc, 5, f2)
    want_p, want_f = _map_reference(start2, prior2, Pinv2, c_meas2, W2, kc, 5)
    assert np.array_equal(both, want_p) and np.array_equal(f2, want_f)
    assert not np.array_equal(both[:M], once) and np.array_equal(both[M], [0.0, 0.0, 1.0])


def test_a_step_that_leaves_the_cost_unchanged_is_taken(k, kc):
    # a flat measurement and a prior so weak that the cost underflows to zero everywhere
    p, prior = np.array([[0.3, 0.2, 1.5]]), np.array([[0.301, 0.199, 1.5005]])
    c_meas, W, Pinv = _geometric_cosines(prior, k), np.zeros((1, 3, 3)), 1e-320 * np.eye(3)[None]
    q, f = p.copy(), np.empty(1)
    _kernels.map_position_rows(q, prior, Pinv, c_meas, W, kc, 1, f)
    want_p, want_f = _map_reference(p, prior, Pinv, c_meas, W, kc, 1)
    assert f[0] == 0.0 and np.array_equal(q, want_p) and np.array_equal(f, want_f)
    assert np.linalg.norm(q - p) > 1e-4                 # it moved, towards the prior
    assert np.linalg.norm(q - prior) < np.linalg.norm(p - prior)


def _profile_reference(p_hat, u, E, alpha, prior, Pinv, c_meas, W, kc, sweeps):
    """Each grid point moved by Gauss-Newton steps within the plane of E's rows, in numpy."""
    M, G = alpha.shape
    q, f = np.empty((M, G, 3)), np.empty((M, G))
    for m in range(M):
        for gi in range(G):
            x = p_hat[m] + alpha[m, gi] * u[m]
            for _ in range(sweeps):
                A, g = _gauss_newton_system(x, m, c_meas, W, prior, Pinv, kc)
                A2, g2 = (E[m] @ A) @ E[m].T, np.einsum("ij,j->i", E[m], g)
                beta = np.linalg.solve(A2, g2)
                x = x + (E[m, 0] * beta[0] + E[m, 1] * beta[1])
            q[m, gi] = x
    _kernels.map_cost_rows(q.reshape(-1, 3), kc, np.repeat(c_meas, G, 0), np.repeat(W, G, 0),
                           np.repeat(prior, G, 0), np.repeat(Pinv, G, 0), f.reshape(-1))
    return q, f


def test_profile_rows_step_within_the_plane_across_u(k, kc):
    rng = np.random.default_rng(40)
    M, G = 4, 5
    truth, c_meas, W, prior, Pinv = _map_problem(rng, k, kc, M, 1e-3, 10.0)
    _, H = _measurement(truth, kc)
    Vt = np.linalg.svd(H)[2]
    u, E = np.ascontiguousarray(Vt[:, 2]), np.ascontiguousarray(Vt[:, :2])
    alpha = np.linspace(-1.0, 1.0, G)[None, :] * np.array([0.05, 0.1, 0.2, 0.15])[:, None]
    for sweeps in (0, 1, 3):
        q, f = np.empty((M, G, 3)), np.empty((M, G))
        _kernels.profile_rows(truth, u, E, alpha, prior, Pinv, c_meas, W, kc, sweeps, q, f)
        want_q, want_f = _profile_reference(truth, u, E, alpha, prior, Pinv, c_meas, W, kc, sweeps)
        np.testing.assert_allclose(q, want_q, rtol=0, atol=1e-14)
        np.testing.assert_allclose(f, want_f, rtol=1e-13)
        # along u each point keeps its offset; f is the cost there
        np.testing.assert_allclose(np.einsum("mgi,mi->mg", q - truth[:, None], u), alpha,
                                   atol=1e-12)
        np.testing.assert_allclose(f.reshape(-1), _cost(
            q.reshape(-1, 3), np.repeat(c_meas, G, 0), np.repeat(W, G, 0), np.repeat(prior, G, 0),
            np.repeat(Pinv, G, 0), k), rtol=1e-10)


# --- the Kalman update ---------------------------------------------------------------------

def test_update_rows_are_the_joseph_form_kalman_update(k, kc):
    rng = np.random.default_rng(50)
    M = 4
    p_hat = _positions(rng, M)
    prior_m = np.concatenate([p_hat + 0.01 * rng.normal(size=(M, 3)), rng.normal(size=(M, 3))], 1)
    prior_P = _spd(rng, M, 6, 1e-3)
    S_c = _spd(rng, M, 3, 1e-7)
    c_meas = _geometric_cosines(p_hat, k) + 1e-3 * rng.normal(size=(M, 3))
    f = rng.uniform(0.0, 3.0, M)
    mean, P, loglik, Hp = np.empty((M, 6)), np.empty((M, 6, 6)), np.empty(M), np.empty((M, 3, 3))
    _kernels.update_rows(p_hat, f, prior_m, prior_P, c_meas, S_c, kc, mean, P, loglik, Hp)

    c, H = _measurement(p_hat, kc)
    He = np.concatenate([H, np.zeros((M, 3, 3))], axis=2)
    S = H @ prior_P[:, :3, :3] @ np.swapaxes(H, 1, 2) + S_c
    K = prior_P @ np.swapaxes(He, 1, 2) @ np.linalg.inv(S)
    e = c_meas - c + np.einsum("mij,mj->mi", H, p_hat - prior_m[:, :3])
    want_mean = prior_m + np.einsum("mij,mj->mi", K, e)
    want_mean[:, :3] = p_hat
    IKH = np.eye(6) - K @ He
    Q = IKH @ prior_P @ np.swapaxes(IKH, 1, 2) + K @ S_c @ np.swapaxes(K, 1, 2)
    assert np.array_equal(Hp, H)
    assert np.array_equal(mean, want_mean)
    assert np.array_equal(P, 0.5 * (Q + np.swapaxes(Q, 1, 2)))
    np.testing.assert_allclose(loglik, -0.5 * f - 0.5 * np.linalg.slogdet(S)[1], rtol=1e-14)
    assert np.array_equal(P, np.swapaxes(P, 1, 2))


def test_a_vanishing_information_goes_to_lapack_in_the_profile_and_the_update(k, kc):
    rng = np.random.default_rng(51)
    M, G = 2, 3
    p_hat = _positions(rng, M)
    c_meas, W = _geometric_cosines(p_hat, k), np.zeros((M, 3, 3))
    Pinv = np.broadcast_to(1e-308 * np.eye(3), (M, 3, 3)).copy()    # E A E^T below 2.2e-308
    Vt = np.linalg.svd(_measurement(p_hat, kc)[1])[2]
    u, E = np.ascontiguousarray(Vt[:, 2]), np.ascontiguousarray(Vt[:, :2])
    alpha = np.linspace(-0.1, 0.1, G)[None, :] * np.ones((M, 1))
    prior = p_hat + 0.01
    q, f = np.empty((M, G, 3)), np.empty((M, G))
    _kernels.profile_rows(p_hat, u, E, alpha, prior, Pinv, c_meas, W, kc, 1, q, f)
    want_q, want_f = _profile_reference(p_hat, u, E, alpha, prior, Pinv, c_meas, W, kc, 1)
    assert np.array_equal(q, want_q) and np.array_equal(f, want_f)

    prior_m = np.concatenate([p_hat, rng.normal(size=(M, 3))], 1)
    prior_P = np.zeros((M, 6, 6))           # the position known exactly ...
    prior_P[:, 3:, 3:] = _spd(rng, M, 3, 1.0)
    S_c = np.broadcast_to(np.diag([1e-308, 1e-6, 1e-6]), (M, 3, 3)).copy()   # ... and S tiny
    fm = np.array([0.5, 1.5])
    mean, P, loglik, Hp = np.empty((M, 6)), np.empty((M, 6, 6)), np.empty(M), np.empty((M, 3, 3))
    _kernels.update_rows(p_hat, fm, prior_m, prior_P, c_meas, S_c, kc, mean, P, loglik, Hp)
    assert np.array_equal(mean, prior_m) and np.array_equal(P, prior_P)
    np.testing.assert_allclose(loglik, -0.5 * fm - 0.5 * np.linalg.slogdet(S_c)[1], rtol=1e-14)
