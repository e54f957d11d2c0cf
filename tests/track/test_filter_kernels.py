"""The filter's compiled kernels (track/tracker/_kernels.py): the measurement from
track.cosines' own formulas, the MAP cost, the small solves and inverses, and their disk cache."""

import numpy as np
import pytest

from track import DangerCylinder
from track.cosines import cosines, distances, jacobian
from track.testing import points_on_circle
from track.tracker import _kernels
from track.tracker.update import cosines_and_jacobian, cosines_at, inv3, map_position


@pytest.fixture
def k():
    return DangerCylinder(points_on_circle(radius=2.0)).canonical


def _positions(rng, n):
    phi = rng.uniform(-np.pi, np.pi, n)
    rho = rng.uniform(0.2, 2.0, n)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(0.5, 4.0, n)], axis=1)


def test_compiled_cosines_are_track_cosines_to_the_bit(k):
    p = _positions(np.random.default_rng(0), 2000)
    r = distances(p[:, 0], p[:, 1], p[:, 2], k)
    want = np.stack(cosines(*r, k), axis=-1)
    assert np.array_equal(cosines_at(p, k), want)
    c, H = cosines_and_jacobian(p.reshape(40, 50, 3), k)
    assert c.shape == (40, 50, 3) and H.shape == (40, 50, 3, 3)
    assert np.array_equal(c.reshape(-1, 3), want)


def test_compiled_jacobian_is_dc_dr_times_dr_dp(k):
    p = _positions(np.random.default_rng(1), 500)
    x, y, z = p.T
    r1, r2, r3 = distances(x, y, z, k)
    a12, a13, a21, a23, a31, a32 = jacobian(r1, r2, r3, k)
    zero = np.zeros_like(a12)
    J = np.stack([np.stack([zero, a12, a13], -1), np.stack([a21, zero, a23], -1),
                  np.stack([a31, a32, zero], -1)], axis=-2)
    G = np.stack([np.stack([(x - px) / r, (y - py) / r, z / r], -1)
                  for px, py, r in ((k.x1, k.y1, r1), (k.x2, k.y2, r2), (k.x3, k.y3, r3))],
                 axis=-2)
    _, H = cosines_and_jacobian(p, k)
    np.testing.assert_allclose(H, J @ G, rtol=1e-13, atol=1e-15)


def test_compiled_map_cost_is_the_two_quadratic_forms(k):
    rng = np.random.default_rng(2)
    q, prior, c_meas = _positions(rng, 300), _positions(rng, 300), rng.uniform(0.5, 1, (300, 3))
    W, Pinv = rng.normal(size=(300, 3, 3)), rng.normal(size=(300, 3, 3))
    f = np.empty(300)
    _kernels.map_cost_rows(q, _kernels.constants(k), c_meas, W, prior, Pinv, f)
    e, d = c_meas - cosines_at(q, k), q - prior
    want = np.einsum("mi,mij,mj->m", e, W, e) + np.einsum("mi,mij,mj->m", d, Pinv, d)
    np.testing.assert_allclose(f, want, rtol=1e-13, atol=1e-13)


def test_map_position_with_a_flat_prior_finds_the_camera_from_exact_cosines(k):
    rng = np.random.default_rng(3)
    p = _positions(rng, 50) * np.array([1.0, 1.0, 1.0]) + np.array([0.0, 0.0, 0.5])
    far = np.abs(np.hypot(p[:, 0], p[:, 1]) - 1.0) > 0.2
    p = p[far]
    c = cosines_at(p, k)
    W = np.broadcast_to(np.eye(3) * 1e8, (len(p), 3, 3)).copy()
    Pinv = np.broadcast_to(np.eye(3) * 1e-6, (len(p), 3, 3)).copy()
    p_hat, f = map_position(p + 0.01, p, Pinv, c, W, k, 20)
    np.testing.assert_allclose(p_hat, p, atol=1e-8)
    assert np.all(f < 1e-9)


def test_the_small_solves_pivot_and_solve():
    rng = np.random.default_rng(4)
    mats = [np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 0.0], [0.0, 3.0, 1.0]]),   # zero leading entry
            np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 7.0], [1.0, 5.0, 1.0]])]   # zero second pivot
    mats += list(rng.normal(size=(200, 3, 3)))
    x = np.empty(3)
    for A in mats:
        b = rng.normal(size=3)
        _kernels._solve3(A, b, x)
        np.testing.assert_allclose(A @ x, b, atol=1e-9 * np.abs(A).sum() * np.abs(x).max())
        A2 = A[1:, :2] if abs(np.linalg.det(A[:2, :2])) < 1e-9 else A[:2, :2]
        x2 = np.array(_kernels._solve2(np.ascontiguousarray(A2), b[0], b[1]))
        np.testing.assert_allclose(A2 @ x2, b[:2], atol=1e-9 * np.abs(A2).sum() * np.abs(x2).max())


def test_inv3_inverts_over_leading_axes():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(7, 4, 3, 3)) + 3.0 * np.eye(3)
    Ai = inv3(A)
    assert Ai.shape == A.shape
    np.testing.assert_allclose(A @ Ai, np.broadcast_to(np.eye(3), A.shape), atol=1e-12)
    view = np.zeros((5, 6, 6))
    view[:, :3, :3] = A[0, :1] + np.zeros((5, 1, 1))
    np.testing.assert_allclose(inv3(view[:, :3, :3]), np.linalg.inv(view[:, :3, :3]), rtol=1e-12)


def test_a_pivot_below_lapacks_safe_minimum_goes_to_lapack():
    A = np.diag([1e-310, 2.0, 4.0])
    b = np.array([1e-310, 1.0, 1.0])
    x = np.empty(3)
    _kernels._solve3(A, b, x)
    assert np.array_equal(x, np.linalg.solve(A, b))
    assert np.array_equal(inv3(A[None])[0], np.linalg.inv(A), equal_nan=True)
    with pytest.raises(np.linalg.LinAlgError):
        inv3(np.zeros((1, 3, 3)))


def test_a_changed_source_drops_the_kernels_disk_cache(tmp_path):
    src, cache = tmp_path / "track", tmp_path / "cache"
    for name in _kernels.COMPILED_SOURCES:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        (src / name).write_text("one")
    assert not _kernels.drop_stale_cache(src, cache)          # first fingerprint, nothing to drop
    stale = cache / "_kernels.map_position_rows-1.py311.nbi"
    stale.write_text("index")
    assert not _kernels.drop_stale_cache(src, cache) and stale.exists()   # sources unchanged
    (src / _kernels.COMPILED_SOURCES[1]).write_text("two")
    assert _kernels.drop_stale_cache(src, cache) and not stale.exists()
