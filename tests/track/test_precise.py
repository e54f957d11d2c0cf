"""track.solvers.precise: the double-double arithmetic of the polish next to a repeated root, exact
against rational arithmetic, and the same bits in the compiled kernel as in numpy."""

from fractions import Fraction

import numpy as np
import pytest

from track.solvers import precise as pc


def _exact(h, l):
    return Fraction(float(h)) + Fraction(float(l))


def test_error_free_transformations_are_exact():
    rng = np.random.default_rng(0)
    a = rng.normal(size=200) * 10.0 ** rng.integers(-8, 8, 200)
    b = rng.normal(size=200) * 10.0 ** rng.integers(-8, 8, 200)
    s, e = pc.two_sum(a, b)
    p, f = pc.two_prod(a, b)
    for i in range(len(a)):
        assert _exact(s[i], e[i]) == Fraction(a[i]) + Fraction(b[i])
        assert _exact(p[i], f[i]) == Fraction(a[i]) * Fraction(b[i])


def test_cosines_squared_distances_and_residuals_to_about_32_digits():
    rng = np.random.default_rng(1)
    for _ in range(50):
        u, v = rng.normal(size=3), rng.normal(size=3)
        U, V = [Fraction(x) for x in u], [Fraction(x) for x in v]
        dot = sum(x * y for x, y in zip(U, V))
        nu, nv = sum(x * x for x in U), sum(x * x for x in V)
        c = _exact(*pc.dd_cosine(*u, *v))
        # compare squares, which are rational: c^2 nu nv = dot^2 (c has the sign of dot)
        assert abs(float(c * c * nu * nv / (dot * dot)) - 1) < 1e-30
        assert (c > 0) == (dot > 0)
        scale = abs(rng.normal()) + 0.1
        d2 = _exact(*pc.dd_squared_distance(*u, *v, scale))
        exact = sum((x - y) ** 2 for x, y in zip(U, V)) / Fraction(scale) ** 2
        assert abs(float(d2 / exact) - 1) < 1e-30
        # a residual of system (1) at double distances for pair parameters
        x, y, z = rng.uniform(0.5, 2, 3)
        prm = [pc.dd_cosine(*rng.normal(size=6)) for _ in range(3)] + \
            [pc.dd_squared_distance(*rng.normal(size=6), 1.0) for _ in range(3)]
        flat = [w for pair in prm for w in pair]
        F = pc.dd_residual(x, y, z, *flat)
        (ph, pl), (qh, ql), (rh, rl), (ah, al), (bh, bl), (ch, cl) = prm
        X, Y, Z = Fraction(x), Fraction(y), Fraction(z)
        exact = [Y * Y + Z * Z - 2 * Y * Z * _exact(ph, pl) - _exact(ah, al),
                 Z * Z + X * X - 2 * Z * X * _exact(qh, ql) - _exact(bh, bl),
                 X * X + Y * Y - 2 * X * Y * _exact(rh, rl) - _exact(ch, cl)]
        for f, e in zip(F, exact):
            assert abs(Fraction(f) - e) <= 1e-30 * 16 + abs(e) * 2.0 ** -52


def test_the_kernel_computes_the_same_bits():
    import track.solvers._kernel_finish as k

    rng = np.random.default_rng(2)
    B = rng.normal(size=(20, 3, 3))
    B /= np.linalg.norm(B, axis=-1, keepdims=True)
    P = rng.normal(size=(20, 3, 3))
    scale = rng.uniform(0.5, 2, 20)
    numpy_ = np.array([f(*[b[:, i, c] for c in range(3)], *[b[:, j, c] for c in range(3)],
                         *extra)[h]
                       for f, b, extra in ((pc.dd_cosine, B, ()),
                                           (pc.dd_squared_distance, P, (scale,)))
                       for i, j in ((1, 2), (2, 0), (0, 1)) for h in (0, 1)]).T
    x = rng.uniform(0.5, 3, (20, 3))
    F = np.array(pc.dd_residual(x[:, 0], x[:, 1], x[:, 2], *numpy_.T)).T
    S = pc.singularity(x[:, 0], x[:, 1], x[:, 2], numpy_[:, 0], numpy_[:, 2], numpy_[:, 4])
    pp = np.empty(12)
    for i in range(20):
        k._precise_parameters(B[i], P[i], scale[i], pp)
        assert np.array_equal(pp, numpy_[i])
        assert np.array_equal(np.array(k._dd_residual(*x[i], *pp)), F[i])
        assert k._singularity(*x[i], pp[0], pp[2], pp[4]) == S[i]


def test_the_polish_converges_to_the_root_of_the_inputs_where_double_precision_cannot():
    # A camera 1e-6 circumradii from the danger cylinder: the true solution and its partner are
    # about 1e-6 apart, and the rounding of p, q, r, a^2, b^2, c^2 alone moves them by 1e-9 ..
    # 1e-5 (median 2e-9 and one problem in four further than 1e-8, without the polish).
    # Polished, the solution agrees with the truth to the inputs' own rounding.
    from track.testing import danger_cylinder_problems
    from track.solvers.checks import check_problem
    from track.solvers.front import _solve
    from track.solvers.problem import sides_of

    prob = danger_cylinder_problems(40, seed=5, offset=1e-6)
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    with np.errstate(all="ignore"):
        sol = _solve("gao-chen", B, P, True)
    scale = sides_of(P).max(axis=1)
    truth = np.linalg.norm(P - prob.C_world[:, None], axis=-1) / scale[:, None]
    d = np.abs(sol.distances / scale[:, None, None] - truth[:, None]).max(-1)
    nearest = np.where(sol.valid, d, np.inf).min(axis=1)
    assert np.median(nearest) < 5e-10
    assert np.mean(nearest < 1e-8) > 0.9 and nearest.max() < 1e-6
