"""Gao & Chen's solution counts (sections 4.1, 4.2, Theorem 4) against the solver's own count
of distinct positive solutions."""

import numpy as np

from track.testing import bearings_with_cosines
from track import solve_p3p
from track.solvers.classify import count_equilateral, count_equilateral_as_listed, count_isosceles, \
    theorem4


def problem(p, q, r, a, b, c, rng):
    B = bearings_with_cosines(np.array([p]), np.array([q]), np.array([r]), rng)[0]
    x3 = (b * b + c * c - a * a) / (2 * c)
    P = np.array([[0, 0, 0], [c, 0, 0], [x3, np.sqrt(b * b - x3 * x3), 0.0]]) + [1.0, -2.0, 0.5]
    return B, P


def n_solutions(p, q, r, a, b, c, rng):
    return len(solve_p3p(*problem(p, q, r, a, b, c, rng)))


def batch_counts(rows, rng):
    """Solver counts for many (p, q, r, a, b, c) at once (the batched path)."""
    probs = [problem(*row, rng) for row in rows]
    sol = solve_p3p(np.array([b for b, _ in probs]), np.array([P for _, P in probs]))
    return sol.count


def gram_ok(p, q, r, margin=1e-3):
    G = np.array([[1, r, q], [r, 1, p], [q, p, 1.0]])
    return np.linalg.eigvalsh(G).min() > margin


def far_from(values, p, tol=2e-3):
    return all(abs(p - v) > tol for v in values if np.isfinite(v))


def test_equilateral_counts_match_the_solver_on_a_dense_grid():
    rng = np.random.default_rng(0)
    rows = []
    for q in np.linspace(-0.97, 0.97, 57):
        for p in np.linspace(-0.97, 0.97, 57):
            with np.errstate(divide="ignore"):
                bounds = [0.5, (1 + q * q) / 2, 2 * q * q - 1, 1.5 - 1 / (2 * q * q)]
            if gram_ok(p, q, q) and far_from(bounds, p) and \
                    far_from([0, 0.5, np.sqrt(0.5), np.sqrt(0.75), -np.sqrt(0.75)], q):
                rows.append((p, q, q, 1, 1, 1))
    assert len(rows) > 1500
    n = batch_counts(rows, rng)
    expected = np.array([count_equilateral(r[0], r[1]) for r in rows])
    bad = np.nonzero(n != expected)[0]
    assert len(bad) == 0, [rows[i][:2] for i in bad[:5]]
    assert {1, 2, 3, 4} <= set(expected.tolist())


def test_section_41_list_is_es1_plus_es2():
    p, q = np.meshgrid(np.linspace(-0.99, 0.99, 301), np.linspace(-0.99, 0.99, 301))
    assert np.array_equal(count_equilateral(p, q), count_equilateral_as_listed(p, q))
    assert set(np.unique(count_equilateral(p, q))) == {0, 1, 2, 3, 4}


def test_isosceles_counts_match_the_solver_and_the_printed_bounds_do_not():
    rng = np.random.default_rng(1)
    rows = []
    for cA in (-0.6, -0.2, 0.2, 0.5, 0.7, 0.85):
        a = np.sqrt(2 - 2 * cA)
        for q in np.linspace(-0.95, 0.95, 29):
            for p in np.linspace(-0.95, 0.95, 29):
                with np.errstate(divide="ignore"):
                    bounds = [cA, cA + q * q * (1 - cA), 2 - cA - (1 - cA) / (q * q),
                              2 * q * q - 1, cA + q * q / 2, 2 - cA + (cA - 1) / (2 * q * q)]
                if gram_ok(p, q, q) and far_from(bounds, p) and \
                        far_from([0, np.sqrt((1 - cA) / 2)], q):
                    rows.append((p, q, q, a, 1, 1, cA))
    assert len(rows) > 2000
    n = batch_counts([r[:6] for r in rows], rng)
    derived = np.array([count_isosceles(r[0], r[1], r[6]) for r in rows])
    printed = np.array([count_isosceles(r[0], r[1], r[6], printed=True) for r in rows])
    bad = np.nonzero(n != derived)[0]
    assert len(bad) == 0, [rows[i] for i in bad[:5]]
    assert np.sum(n != printed) > 0  # the bounds as printed differ from the solver


def test_isosceles_reduces_to_equilateral_at_cos_A_one_half():
    p, q = np.meshgrid(np.linspace(-0.99, 0.99, 201), np.linspace(-0.99, 0.99, 201))
    assert np.array_equal(count_isosceles(p, q, 0.5), count_equilateral(p, q))
    # ES4's printed bound (cos A - 1)/(2 q^2) does not even reduce to 4.1's -1/(2 q^2)
    assert not np.array_equal(count_isosceles(p, q, 0.5, printed=True), count_equilateral(p, q))


def test_theorem_4_all_obtuse_angles_give_at_most_one_solution():
    rng = np.random.default_rng(2)
    seen = exactly = 0
    while seen < 300:
        p, q, r = rng.uniform(-0.99, -0.01, 3)
        if not gram_ok(p, q, r, 1e-4):
            continue
        P = rng.normal(size=(3, 3))
        sides = np.linalg.norm(P[[1, 2, 0]] - P[[2, 0, 1]], axis=1)
        a, b, c = sides
        B, Pw = problem(p, q, r, a, b, c, rng)
        n = len(solve_p3p(B, Pw))
        tri = np.array([np.arccos((b * b + c * c - a * a) / (2 * b * c)),
                        np.arccos((c * c + a * a - b * b) / (2 * c * a)),
                        np.arccos((a * a + b * b - c * c) / (2 * a * b))])
        at_most_one, one = theorem4(p, q, r, tri)
        assert at_most_one and n <= 1
        if one:
            assert n == 1
            exactly += 1
        seen += 1
    assert exactly > 0
