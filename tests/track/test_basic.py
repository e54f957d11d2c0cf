"""basic-iteration (Rieck, Appendix B), checked against finite differences and numpy's solver."""

import numpy as np

from track.basic import basic_iteration, newton_delta
from track.cosines import cosines, distances, jacobian, jacobian_scalar, position_from_distances
from track.cylinder import DangerCylinder

from .conftest import triangle_with_min_angle


def numeric_jacobian(r, k, h=1e-6):
    J = np.zeros((3, 3))
    for j in range(3):
        rp, rm = np.array(r, float), np.array(r, float)
        rp[j] += h
        rm[j] -= h
        J[:, j] = (np.array(cosines(*rp, k)) - np.array(cosines(*rm, k))) / (2 * h)
    return J


def setups(n, seed, min_dist=0.1):
    rng = np.random.default_rng(seed)
    while n:
        cyl = DangerCylinder(triangle_with_min_angle(rng, 15))
        rho = rng.uniform(0.1, 3)
        if abs(rho - 1) < min_dist:
            continue
        phi, h = rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 4)
        n -= 1
        yield cyl.canonical, np.array([rho * np.cos(phi), rho * np.sin(phi), h])


def test_jacobian_entries_match_finite_differences():
    for k, X in setups(200, 0):
        r = distances(*X, k)
        a12, a13, a21, a23, a31, a32 = jacobian(*r, k)
        J = np.array([[0, a12, a13], [a21, 0, a23], [a31, a32, 0]])
        assert np.allclose(J, numeric_jacobian(r, k), rtol=1e-6, atol=1e-8)


def test_appendix_b_J_is_the_scaled_determinant():
    for k, X in setups(200, 1, min_dist=0.0):
        r = distances(*X, k)
        det = np.linalg.det(numeric_jacobian(r, k))
        JB = jacobian_scalar(*r, k)
        assert np.isclose(JB / (4 * np.prod(r) ** 3), det, rtol=1e-5, atol=1e-9)


def test_J_vanishes_on_the_danger_cylinder():
    for k, X in setups(100, 2, min_dist=0.0):
        on = X.copy()
        on[:2] /= np.hypot(*X[:2])
        r = distances(*on, k)
        assert abs(jacobian_scalar(*r, k)) < 1e-12 * max(1.0, max(r) ** 4)


def test_newton_step_equals_solving_the_linear_system():
    for k, X in setups(200, 3):
        r = np.array(distances(*X, k)) + 0.01
        c_hat = np.array(cosines(*distances(*X, k), k))
        J = numeric_jacobian(r, k)
        expected = np.linalg.solve(J, c_hat - np.array(cosines(*r, k)))
        got = newton_delta(*r, *c_hat, k, 1e-50)
        assert np.allclose(got, expected, rtol=1e-5, atol=1e-9)


def test_system_2_inverts_exactly():
    for k, X in setups(100, 4, min_dist=0.0):
        r = np.array(distances(*X, k))
        x, y, Z = position_from_distances(*(r ** 2), k)
        assert np.allclose([x, y, np.sqrt(Z)], X, atol=1e-10)


def test_converges_to_1e_10_R_in_at_most_6_steps_from_within_0_05_R():
    rng = np.random.default_rng(5)
    worst_steps = 0
    for k, X in setups(2000, 6):
        c_hat = cosines(*distances(*X, k), k)
        v = rng.normal(size=3)
        start = X + v / np.linalg.norm(v) * rng.uniform(0, 0.05)
        p = start
        for n in range(1, 7):
            x, y, z, *_ = basic_iteration(*p, *c_hat, k, 1e-50, 1)
            p = np.array([x, y, z])
            if np.linalg.norm(p - X) <= 1e-10:
                break
        assert np.linalg.norm(p - X) <= 1e-10, (X, start, p)
        worst_steps = max(worst_steps, n)
    assert worst_steps <= 6


def test_batched_and_scalar_kernels_agree():
    rows = list(setups(64, 7))
    k = rows[0][0]
    X = np.array([x for _, x in rows])
    c = np.array([cosines(*distances(*x, k), k) for x in X])
    start = X + 0.02
    batch = basic_iteration(start[:, 0], start[:, 1], start[:, 2], c[:, 0], c[:, 1], c[:, 2], k)
    for i in range(len(X)):
        one = basic_iteration(*start[i], *c[i], k)
        assert np.allclose([one[0], one[1], one[2]], [batch[0][i], batch[1][i], batch[2][i]],
                           rtol=0, atol=1e-13)
