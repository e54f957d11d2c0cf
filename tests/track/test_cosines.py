"""The weak direction: where one frame's cosines say least about the camera's position."""

import numpy as np

from track import DangerCylinder
from track.cosines import cosines, distances, weak_direction

from .conftest import triangle_with_min_angle


def _cosines_at(X, k):
    return np.array(cosines(*distances(*X, k), k))


def _numeric_jacobian(X, k, h=1e-6):
    """d(c1, c2, c3)/d(x, y, z) by central differences (independent of the analytic J)."""
    return np.stack([(_cosines_at(X + h * e, k) - _cosines_at(X - h * e, k)) / (2 * h)
                     for e in np.eye(3)], axis=1)


def _random_cases(n, seed, offset):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        cyl = DangerCylinder(triangle_with_min_angle(rng, 10.0))
        phi = rng.uniform(0, 2 * np.pi)
        rho = 1.0 + rng.uniform(-offset, offset)
        X = np.array([rho * np.cos(phi), rho * np.sin(phi), rng.choice([-1, 1]) * rng.uniform(0.3, 4)])
        yield cyl.canonical, X


def test_weak_direction_is_the_smallest_singular_vector_of_the_position_jacobian():
    # within 0.01 R of the cylinder (farther out, the adjugate's column drifts a little from the
    # singular vector: 0.99 alignment at 0.05 R)
    for k, X in _random_cases(300, 0, 0.01):
        ux, uy, uz, sigma = weak_direction(*X, k)
        u = np.array([ux, uy, uz])
        J = _numeric_jacobian(X, k)
        _, s, vt = np.linalg.svd(J)
        assert abs(u @ vt[-1]) > 0.999
        assert np.isclose(np.linalg.norm(u), 1.0)
        assert np.isclose(sigma, np.linalg.norm(J @ u), rtol=1e-4, atol=1e-8)  # |J_X u|


def test_on_the_cylinder_the_cosines_change_only_at_second_order_along_it():
    for k, X in _random_cases(200, 1, 0.0):
        ux, uy, uz, sigma = weak_direction(*X, k)
        assert sigma < 1e-9
        u = np.array([ux, uy, uz])
        c0 = _cosines_at(X, k)
        d1 = np.abs(_cosines_at(X + 1e-3 * u, k) - c0).max()
        d2 = np.abs(_cosines_at(X + 2e-3 * u, k) - c0).max()
        assert 3.5 < d2 / d1 < 4.5  # doubling the step quadruples the change
        # across it the change is first order
        w = np.cross(u, [0.3, -0.5, 0.8])
        w /= np.linalg.norm(w)
        e1 = np.abs(_cosines_at(X + 1e-3 * w, k) - c0).max()
        assert e1 > 50 * d1


def test_weak_direction_on_arrays_equals_the_float_version():
    cases = list(_random_cases(20, 2, 0.03))
    k = cases[0][0]
    X = np.array([c[1] for c in cases])
    arr = weak_direction(X[:, 0], X[:, 1], X[:, 2], k)
    for i in range(len(X)):
        one = weak_direction(*map(float, X[i]), k)
        assert np.allclose([a[i] for a in arr], one, rtol=1e-12, atol=1e-14)
