"""lock-onto-cylinder (Rieck, Appendix C) and its generated formulas."""

import importlib.util
import math
import warnings
import sys

import numpy as np
import pytest

from track.tracker import _lock_generated
from track.cosines import cosines, distances
from track.cylinder import DangerCylinder
from track.tracker.lock import (_polish_on_cylinder, follow_on_cylinder, lock_onto_cylinder,
                                refine_on_cylinder)
from track.theorem import corollary3_gh, mu_nu

from .conftest import triangle_with_min_angle



def _sympy():
    """sympy, for the tests that run the derivation; those alone skip without it."""
    return pytest.importorskip("sympy", reason="the derivation needs sympy (a dev dependency)")


def test_generated_module_matches_the_derivation(tmp_path):
    sympy = _sympy()
    from track.derive import lock_onto_cylinder as derive

    out = tmp_path / "regenerated.py"
    derive.main(["--out", str(out)])
    fresh = out.read_text()
    committed = open(_lock_generated.__file__).read()
    if f"sympy {sympy.__version__}" in committed.splitlines()[0]:
        assert fresh == committed, "rerun python -m track.derive.lock_onto_cylinder"
    # With another sympy the text may differ in form; the formulas must still agree.
    spec = importlib.util.spec_from_file_location("regenerated", out)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.normal(size=4)
        for name in ("t_prime_fraction", "t_prime_fraction_flipped"):
            n1, d1 = getattr(mod, name)(*a)
            n2, d2 = getattr(_lock_generated, name)(*a)
            assert math.isclose(n1 * d2, n2 * d1, rel_tol=1e-9, abs_tol=1e-9)
        b = rng.uniform(0.1, 2, size=9)
        n1, d1 = mod.z_prime_fraction(*b)
        n2, d2 = _lock_generated.z_prime_fraction(*b)
        assert math.isclose(n1 * d2, n2 * d1, rel_tol=1e-9, abs_tol=1e-12)


def test_t_prime_is_the_common_root_of_corollary_3_at_W_0():
    """Independent check of the elimination: brute-force the common root on a fine circle."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        cyl = DangerCylinder(triangle_with_min_angle(rng, 20))
        k = cyl.canonical
        phi = rng.uniform(-2.5, 2.5)
        mu, nu = corollary3_gh(math.cos(phi), math.sin(phi), 0.0, k)
        N, D = _lock_generated.t_prime_fraction(mu, nu, k.t_pi, k.t_sigma)
        grid = np.linspace(-np.pi, np.pi, 200001)
        g, h = corollary3_gh(np.cos(grid), np.sin(grid), 0.0, k)
        best = grid[np.argmin((g - mu) ** 2 + (h - nu) ** 2)]
        assert abs(math.atan2(math.sin(best - 2 * math.atan2(N, D)),
                              math.cos(best - 2 * math.atan2(N, D)))) < 1e-3


def cameras_on_cylinder(n, seed, min_angle=5.0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        cyl = DangerCylinder(triangle_with_min_angle(rng, min_angle))
        phi, h = rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 5.0) * rng.choice([-1, 1])
        yield cyl, np.array([math.cos(phi), math.sin(phi), h])


def test_lock_is_exact_on_the_cylinder():
    worst = 0.0
    for cyl, X in cameras_on_cylinder(3000, 2):
        k = cyl.canonical
        c = cosines(*distances(*X, k), k)
        (x, y, z), r, c_lock, Z = lock_onto_cylinder(*c, k, side=math.copysign(1, X[2]))
        worst = max(worst, float(np.linalg.norm(np.array([x, y, z]) - X)))
        assert abs(x * x + y * y - 1) < 1e-12
    assert worst <= 1e-9


def test_closed_form_alone_is_exact_for_well_shaped_layouts():
    """The paper's formula without the refinement step, where it is well conditioned."""
    errs = []
    for cyl, X in cameras_on_cylinder(1000, 3, min_angle=30.0):
        k = cyl.canonical
        c = cosines(*distances(*X, k), k)
        (x, y, z), *_ = lock_onto_cylinder(*c, k, side=math.copysign(1, X[2]), refine_steps=0)
        errs.append(np.linalg.norm(np.array([x, y, z]) - X))
    assert np.median(errs) < 1e-10
    assert np.quantile(errs, 0.95) < 1e-6


def test_lock_batched_equals_scalar():
    cyl = DangerCylinder(triangle_with_min_angle(np.random.default_rng(4), 20))
    k = cyl.canonical
    rng = np.random.default_rng(5)
    X = np.stack([np.cos(a := rng.uniform(-3, 3, 40)) * 1.01, np.sin(a) * 1.01,
                  rng.uniform(0.5, 3, 40)], axis=1)
    c = np.array([cosines(*distances(*x, k), k) for x in X])
    (bx, by, bz), *_ = lock_onto_cylinder(c[:, 0], c[:, 1], c[:, 2], k, np.ones(40))
    for i in range(40):
        (x, y, z), *_ = lock_onto_cylinder(*c[i], k, 1.0)
        assert np.allclose([x, y, z], [bx[i], by[i], bz[i]], atol=1e-13)


def test_mu_nu_vectorises():
    cyl = DangerCylinder(triangle_with_min_angle(np.random.default_rng(6), 20))
    c = np.array([[0.9, 0.8, 0.85], [0.95, 0.9, 0.92]])
    mu, nu = mu_nu(c[:, 0], c[:, 1], c[:, 2], cyl.canonical)
    for i in range(2):
        assert np.allclose(mu_nu(*c[i], cyl.canonical), (mu[i], nu[i]))


if __name__ == "__main__":
    sys.exit(pytest.main([__file__]))


def on_cylinder_cosines(k, phi, z):
    return cosines(*distances(math.cos(phi), math.sin(phi), z, k), k)


def test_refine_on_cylinder_is_a_gauss_newton_step_in_phi_and_z():
    """Against the normal equations with a finite-difference Jacobian of c(phi, z)."""
    for cyl, X in cameras_on_cylinder(100, 6, min_angle=15.0):
        k = cyl.canonical
        c_hat = np.array(cosines(*distances(*X, k), k))
        phi0 = math.atan2(X[1], X[0]) + 0.02
        z0 = X[2] + 0.03
        J = np.zeros((3, 2))
        h = 1e-6
        for j, (dp, dz) in enumerate(((h, 0.0), (0.0, h))):
            J[:, j] = (np.array(on_cylinder_cosines(k, phi0 + dp, z0 + dz))
                       - np.array(on_cylinder_cosines(k, phi0 - dp, z0 - dz))) / (2 * h)
        e = c_hat - np.array(on_cylinder_cosines(k, phi0, z0))
        dphi, dz = np.linalg.solve(J.T @ J, J.T @ e)
        x, y, z = refine_on_cylinder(math.cos(phi0), math.sin(phi0), z0, *c_hat, k)
        assert abs(x * x + y * y - 1.0) < 1e-14
        assert np.allclose([math.atan2(y, x) - phi0, z - z0], [dphi, dz], rtol=1e-5, atol=1e-9)


def test_follow_on_cylinder_projects_then_takes_gauss_newton_steps():
    for cyl, X in cameras_on_cylinder(60, 7, min_angle=15.0):
        k = cyl.canonical
        c_hat = cosines(*distances(*X, k), k)
        phi = math.atan2(X[1], X[0]) + 0.05
        start = (1.3 * math.cos(phi), 1.3 * math.sin(phi), X[2] - 0.04)
        p = (math.cos(phi), math.sin(phi), start[2])
        for _ in range(2):
            q = refine_on_cylinder(*p, *c_hat, k)
            last = math.dist(p, q)
            p = q
        (x, y, z), res, moved = follow_on_cylinder(*start, *c_hat, k, steps=2)
        assert np.allclose((x, y, z), p, rtol=0, atol=1e-10) and moved == pytest.approx(last, rel=1e-6)
        c = cosines(*distances(x, y, z, k), k)
        assert res == pytest.approx(sum((a - b) ** 2 for a, b in zip(c, c_hat)), rel=1e-9, abs=1e-30)
        # Converged: polished to the camera itself (exact bearings); otherwise left where it is.
        near = (1.3 * math.cos(phi - 0.04), 1.3 * math.sin(phi - 0.04), X[2] - 0.005)
        (x, y, z), *_ = follow_on_cylinder(*near, *c_hat, k, steps=3, converged=1.0)
        assert math.dist((x, y, z), X) < 1e-11
        (xs, ys, zs), *_ = follow_on_cylinder(*start, *c_hat, k, steps=1, converged=1e-12)
        assert (xs, ys, zs) == pytest.approx(refine_on_cylinder(math.cos(phi), math.sin(phi),
                                                                start[2], *c_hat, k), abs=1e-11)
    # A start on the axis has no direction to project along; it must still give a number.
    (x, y, z), res, _ = follow_on_cylinder(0.0, 0.0, 2.0, *c_hat, k, steps=1)
    assert all(math.isfinite(v) for v in (x, y, z, res))
    assert (x, y, z) == follow_on_cylinder(1.0, 0.0, 2.0, *c_hat, k, steps=1)[0]
    # no step: the start projected radially, and no move
    (x, y, z), res, moved = follow_on_cylinder(3.0, 4.0, 2.0, *c_hat, k, steps=0)
    assert (x, y, z) == pytest.approx((0.6, 0.8, 2.0), abs=1e-15) and moved == 0.0
    (x, y, z), res, _ = follow_on_cylinder(np.array([0.0, 0.6]), np.array([0.0, 0.8]),
                                           np.array([2.0, 2.0]), *c_hat, k, steps=1)
    assert np.all(np.isfinite([x, y, z, res])) and np.allclose(x * x + y * y, 1.0)


def test_polish_moves_only_the_rows_that_go_and_stops_each_at_exact():
    cyl, X = next(cameras_on_cylinder(1, 8, min_angle=20.0))
    k = cyl.canonical
    phi = math.atan2(X[1], X[0]) + np.array([0.01, 0.02, 0.03, 0.0, -0.03, -0.01])
    x, y, z = np.cos(phi), np.sin(phi), X[2] + np.array([0.01, 0.0, -0.02, 0.0, 0.02, -0.01])
    c_hat = cosines(*distances(*X, k), k)
    going = np.array([True, False, True, True, True, True])
    px, py, pz = _polish_on_cylinder(x, y, z, *c_hat, k, going, 1e-13, 20)
    assert (px[1], py[1], pz[1]) == (x[1], y[1], z[1])
    for i in (0, 2, 4, 5):
        assert math.dist((px[i], py[i], pz[i]), X) < 1e-12
    assert np.allclose((px[3], py[3], pz[3]), X, rtol=0, atol=1e-15)  # already there: no step
    one = _polish_on_cylinder(float(x[0]), float(y[0]), float(z[0]), *c_hat, k, True, 1e-13, 20)
    assert all(type(v) is float for v in one) and math.dist(one, X) < 1e-12
    few = _polish_on_cylinder(x, y, z, *c_hat, k, going, 1e-13, 1)
    assert math.dist((few[0][2], few[1][2], few[2][2]), X) > 1e-12  # one step is not enough
    # integer coordinates are polished in floating point
    ints = _polish_on_cylinder(np.array([1, 0]), np.array([0, 1]), np.array([2, 2]), *c_hat, k,
                               True, 1e-13, 2)
    floats = _polish_on_cylinder(np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([2.0, 2.0]),
                                 *c_hat, k, True, 1e-13, 2)
    assert np.allclose(ints, floats, rtol=0, atol=1e-15) and not np.allclose(floats[2], 2.0)


def test_lock_defaults_and_what_it_returns():
    """One refinement step on the camera's side by default; r', c', Z' describe the point."""
    for cyl, X in cameras_on_cylinder(30, 9, min_angle=15.0):
        k = cyl.canonical
        off = X * [1.03, 1.03, 1.0]   # off the cylinder: the refinement moves the point
        c = cosines(*distances(*off, k), k)
        default = lock_onto_cylinder(*c, k)
        explicit = lock_onto_cylinder(*c, k, side=1.0, refine_steps=1)
        assert default[0] == explicit[0]
        assert default[0] != lock_onto_cylinder(*c, k, 1.0, 2)[0]
        (x, y, z), r, c_lock, Z = default
        assert z > 0 and Z == pytest.approx(z * z, rel=1e-15)
        assert np.allclose(r, distances(x, y, z, k), rtol=0, atol=1e-15)
        assert np.allclose(c_lock, cosines(*r, k), rtol=0, atol=1e-15)


def test_refine_on_cylinder_ends_exactly_on_the_circle_and_stays_in_the_plane():
    """The step's normalisation puts its result on the unit circle whatever the start's radius
    (it removes the drift of repeated rotations), and in the points' plane (z = 0, where
    dc/dz = 0 and the normal equations are singular) the point does not move."""
    for cyl, X in cameras_on_cylinder(40, 10, min_angle=15.0):
        k = cyl.canonical
        c_hat = cosines(*distances(*X, k), k)
        phi = math.atan2(X[1], X[0]) + 0.03
        for rho in (0.7, 1.3):
            x, y, z = refine_on_cylinder(rho * math.cos(phi), rho * math.sin(phi), X[2] + 0.02,
                                         *c_hat, k)
            assert abs(math.hypot(x, y) - 1.0) < 1e-14
        start = (math.cos(phi), math.sin(phi), 0.0)
        with np.errstate(all="raise"):
            moved = refine_on_cylinder(*(np.array([v]) for v in start), *c_hat, k)
        assert np.allclose(np.ravel(moved), start, rtol=0, atol=1e-15)
        assert refine_on_cylinder(*start, *c_hat, k) == pytest.approx(start, abs=1e-15)


def test_follow_on_cylinder_on_the_axis_and_without_steps_keeps_to_floats():
    """One track is computed in Python floats (track._ops): a start on the axis or on the
    y axis, with or without steps, gives floats and no floating-point warning."""
    cyl, X = next(cameras_on_cylinder(1, 11, min_angle=20.0))
    k = cyl.canonical
    c_hat = tuple(float(c) for c in cosines(*distances(*X, k), k))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for start, steps, expect in (((0.0, 0.0, 2.0), 0, (1.0, 0.0, 2.0)),
                                     ((0.0, 5.0, 2.0), 0, (0.0, 1.0, 2.0)),
                                     ((0.0, 0.0, 2.0), 2, None)):
            (x, y, z), res, moved = follow_on_cylinder(*start, *c_hat, k, steps=steps)
            assert all(type(v) is float for v in (x, y, z, res, moved))
            if expect is not None:
                assert (x, y, z) == expect and moved == 0.0
        (x, y, z), res, moved = follow_on_cylinder(np.zeros(2), np.zeros(2), np.full(2, 2.0),
                                                   *c_hat, k, steps=1)
        assert np.all(np.isfinite([x, y, z, res, moved]))


def test_polish_stops_after_the_first_step_shorter_than_exact():
    """The stopping rule with the step's length as the Euclidean distance between iterates:
    with ``exact`` just above the second step's length the polish ends at the second iterate,
    and with it just below the first step's length it does not end at the first."""
    for cyl, X in cameras_on_cylinder(20, 12, min_angle=20.0):
        k = cyl.canonical
        c_hat = cosines(*distances(*X, k), k)
        phi = math.atan2(X[1], X[0]) + 0.08
        p = [(math.cos(phi), math.sin(phi), X[2] - 0.06)]
        for _ in range(3):
            p.append(refine_on_cylinder(*p[-1], *c_hat, k))
        s1, s2, s3 = (math.dist(a, b) for a, b in zip(p, p[1:]))
        assert s1 > 2 * s2 > 4 * s3 > 0   # converging, every iterate distinct
        ends = _polish_on_cylinder(*p[0], *c_hat, k, True, s2 * (1 + 1e-6), 5)
        assert ends == pytest.approx(p[2], abs=1e-15)
        ends = _polish_on_cylinder(*p[0], *c_hat, k, True, s1 * (1 - 1e-6), 5)
        assert ends == pytest.approx(p[2], abs=1e-15) and ends != pytest.approx(p[1], abs=1e-12)
