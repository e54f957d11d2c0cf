"""Rieck's Theorem 1, Lemma 2 and Corollary 3 on random configurations.

The left-hand sides are computed from the geometry with plain vectors (angles at the camera from
dot products), independently of track.cosines and the tracker's code path.
"""

import math

import numpy as np

from track.cosines import distances, eta_squared
from track.theorem import (corollary3_gh, mu_appendix_c, mu_nu, theorem1_AB,
                           theorem1_left_sides)
from track.cylinder import DangerCylinder

from .conftest import triangle_with_min_angle


def geometric_cosines(P, X):
    """c_j = cos of the angle at X between the rays to the two points other than P_j."""
    u = (P - X) / np.linalg.norm(P - X, axis=1, keepdims=True)
    return np.array([u[1] @ u[2], u[2] @ u[0], u[0] @ u[1]])


def random_setups(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        cyl = DangerCylinder(triangle_with_min_angle(rng, 10))
        Pc = cyl.to_canonical(cyl.points_world)
        rho, phi, h = rng.uniform(0.1, 3), rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 5)
        X = np.array([rho * np.cos(phi), rho * np.sin(phi), h * rng.choice([-1, 1])])
        yield cyl, Pc, X


def test_theorem1_holds_for_all_three_cyclic_instances():
    for cyl, Pc, X in random_setups(500, 0):
        c = geometric_cosines(Pc, X)
        s2 = 1 - c**2
        e2 = 1 - c @ c + 2 * np.prod(c)
        d2 = [np.sum((Pc[1] - Pc[2])**2), np.sum((Pc[2] - Pc[0])**2), np.sum((Pc[0] - Pc[1])**2)]
        x, y, z = X
        W = (1 - x * x - y * y) / (z * z)
        phi = cyl.phi
        for a, b, cc in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            lhs = (d2[a] * s2[b] - d2[b] * s2[a]) / e2
            A, B = theorem1_AB(phi[a], phi[b], phi[cc], x, y)
            assert math.isclose(lhs, A + B * W, rel_tol=1e-7, abs_tol=1e-7 * (1 + abs(lhs)))


def test_theorem1_left_sides_from_cosines_match_geometry():
    for cyl, Pc, X in random_setups(200, 1):
        c = geometric_cosines(Pc, X)
        k = cyl.canonical
        L = theorem1_left_sides(*c, k)
        x, y, z = X
        W = (1 - x * x - y * y) / (z * z)
        for L_i, (a, b, cc) in zip(L, ((0, 1, 2), (1, 2, 0), (2, 0, 1))):
            A, B = theorem1_AB(cyl.phi[a], cyl.phi[b], cyl.phi[cc], x, y)
            assert math.isclose(L_i, A + B * W, rel_tol=1e-7, abs_tol=1e-7)


def test_lemma2_volume_identity():
    # r1 r2 r3 eta = d1 d2 d3 |z| / 2 in the radius-1 frame.
    for cyl, Pc, X in random_setups(500, 2):
        r = np.linalg.norm(Pc - X, axis=1)
        eta = math.sqrt(eta_squared(*geometric_cosines(Pc, X)))
        d = [np.linalg.norm(Pc[1] - Pc[2]), np.linalg.norm(Pc[2] - Pc[0]),
             np.linalg.norm(Pc[0] - Pc[1])]
        assert math.isclose(np.prod(r) * eta, np.prod(d) * abs(X[2]) / 2, rel_tol=1e-9)


def test_corollary3_g_and_h_match_their_definition_through_f():
    for cyl, Pc, X in random_setups(300, 3):
        k = cyl.canonical
        x, y, z = X
        W = (1 - x * x - y * y) / (z * z)
        t = k.t
        f = []
        for a, b, cc in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            A, B = theorem1_AB(cyl.phi[a], cyl.phi[b], cyl.phi[cc], x, y)
            f.append((t[a] - t[b]) * (1 + t[cc] ** 2) * (A + B * W))
        g_def = sum(f) / 3
        h_def = (t[2] * f[0] + t[0] * f[1] + t[1] * f[2]) / k.t_sigma
        g, h = corollary3_gh(x, y, W, k)
        scale = 1 + abs(g_def) + abs(h_def)
        assert abs(g - g_def) < 1e-7 * scale and abs(h - h_def) < 1e-7 * scale
        # ... and mu, nu computed from the cosines alone give the same values.
        mu, nu = mu_nu(*geometric_cosines(Pc, X), k)
        assert abs(mu - g_def) < 1e-7 * scale and abs(nu - h_def) < 1e-7 * scale


def test_appendix_c_mu_formula_agrees_with_the_definition():
    for cyl, Pc, X in random_setups(300, 4):
        c = geometric_cosines(Pc, X)
        mu, _ = mu_nu(*c, cyl.canonical)
        assert math.isclose(mu_appendix_c(*c, cyl.canonical), mu, rel_tol=1e-9, abs_tol=1e-9)


def test_system_2_distances_match_geometry():
    for cyl, Pc, X in random_setups(50, 5):
        r = distances(*X, cyl.canonical)
        assert np.allclose(r, np.linalg.norm(Pc - X, axis=1), rtol=1e-12)
