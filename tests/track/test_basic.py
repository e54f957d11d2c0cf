"""basic-iteration (Rieck, Appendix B), checked against finite differences and numpy's solver."""

import numpy as np

from track.tracker.basic import basic_iteration, newton_delta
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


def far_starts(n, seed):
    """(k, X, start): a camera X and a start 0.2-0.5 R away from it, above the points' plane."""
    rng = np.random.default_rng(seed)
    for k, X in setups(n, seed):
        v = rng.normal(size=3)
        start = X + v / np.linalg.norm(v) * rng.uniform(0.2, 0.5)
        start[2] = abs(start[2]) + 0.05
        yield k, X, [float(s) for s in start]


def test_the_defaults_are_one_paper_step_with_its_jclip_and_full_output():
    """Defaults: JCLIP = 1e-50 (Appendix B), one step per frame, distances and cosines returned."""
    for k, X, start in far_starts(50, 11):
        on = [X[0] / np.hypot(*X[:2]) * 1.001, X[1] / np.hypot(*X[:2]) * 1.001, float(X[2])]
        r = distances(*on, k)
        assert 1e-50 < abs(jacobian_scalar(*r, k)) < 1.0   # a larger JCLIP would change the step
        c_hat = cosines(*distances(*X, k), k)
        for p in (start, on):
            default = basic_iteration(*p, *c_hat, k)
            explicit = basic_iteration(*p, *c_hat, k, jclip=1e-50, steps=1, max_step=None, full=True)
            assert np.allclose(default[:3], explicit[:3], rtol=0, atol=1e-12)
            assert np.allclose(default[3], explicit[3]) and np.allclose(default[4], explicit[4])
        two = basic_iteration(*start, *c_hat, k, steps=2)
        assert not np.allclose(two[:3], basic_iteration(*start, *c_hat, k)[:3], rtol=0, atol=1e-9)


def test_full_output_describes_the_returned_point():
    """r' and c' are the distances and cosines of (x', y', z'); full=False returns the same point."""
    clamped = 0
    for k, X, start in far_starts(200, 12):
        c_hat = cosines(*distances(*X, k), k)
        for steps in (1, 3):
            x, y, z, r, c, Z = basic_iteration(*start, *c_hat, k, steps=steps)
            assert np.allclose(r, distances(x, y, z, k), rtol=0, atol=1e-12)
            assert np.allclose(c, cosines(*distances(x, y, z, k), k), rtol=0, atol=1e-12)
            short = basic_iteration(*start, *c_hat, k, steps=steps, full=False)
            assert short[3] is None and short[4] is None
            assert np.allclose(short[:3], (x, y, z), rtol=0, atol=1e-12) and short[5] == Z
            if steps == 1:
                clamped += Z < 0
    # Where a step leaves no real point (Z' < 0) the next step must start from the clamped point's
    # own distances, with or without the full output: the sample must hold such steps.
    assert clamped > 0


def test_the_step_mirrors_below_the_control_points_plane():
    """z' keeps the sign of z: from (x, y, -z) the step gives the mirror image of the step from z."""
    for k, X, start in far_starts(50, 13):
        c_hat = cosines(*distances(*X, k), k)
        up = basic_iteration(*start, *c_hat, k, steps=2)
        down = basic_iteration(start[0], start[1], -start[2], *c_hat, k, steps=2)
        assert np.allclose(down[:3], (up[0], up[1], -up[2]), rtol=0, atol=1e-12)
        assert down[2] < 0
        # A point clamped onto the plane from below (z = -0.0) stays below.
        on_plane = basic_iteration(start[0], start[1], -0.0, *c_hat, k)
        assert np.signbit(on_plane[2])
        assert np.allclose(on_plane[:3], np.array(basic_iteration(start[0], start[1], 0.0, *c_hat, k)[:3])
                           * [1, 1, -1], rtol=0, atol=1e-12)


def test_max_step_scales_the_step_down_to_the_cap_and_keeps_its_direction():
    """Expected: r + Delta r * min(1, cap / max|Delta r|) through system (2)."""
    below_one = 0
    for k, X, start in far_starts(100, 14):
        c_hat = cosines(*distances(*X, k), k)
        r0 = np.array(distances(*start, k))
        dr = np.array(newton_delta(*r0, *c_hat, k, 1e-50))
        big = np.abs(dr).max()
        assert big > 0.0
        below_one += big < 1.0   # where a cap of max|Delta r| itself would differ from the cap's
        for cap in (0.2 * big, 0.7 * big, 1.5 * big):
            x, y, z, r, c, Z = basic_iteration(*start, *c_hat, k, max_step=float(cap))
            expected = r0 + dr * min(1.0, cap / big)
            xe, ye, Ze = position_from_distances(*(expected ** 2), k)
            assert np.allclose((x, y, z), (xe, ye, np.sqrt(max(Ze, 0.0))), rtol=0, atol=1e-10)
    assert below_one > 0
    # The same in a batch: each row is capped by its own largest change.
    rows = list(far_starts(20, 15))
    k = rows[0][0]
    starts = np.array([s for _, _, s in rows])
    c_hat = np.array([cosines(*distances(*X, k), k) for _, X, _ in rows])
    batch = basic_iteration(*starts.T, *c_hat.T, k, max_step=0.05)
    for i in range(len(rows)):
        one = basic_iteration(*starts[i], *c_hat[i], k, max_step=0.05)
        assert np.allclose([b[i] for b in batch[:3]], one[:3], rtol=0, atol=1e-12)


def test_a_zero_step_with_a_cap_stays_put():
    """At the measured position the step is exactly zero; the cap must not divide by it."""
    for k, X in setups(20, 16):
        p = [float(v) for v in X]
        c_hat = cosines(*distances(*p, k), k)
        x, y, z, *_ = basic_iteration(*p, *c_hat, k, max_step=0.1)
        assert np.allclose((x, y, z), p, rtol=0, atol=1e-12)
