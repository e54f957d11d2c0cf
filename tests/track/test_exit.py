"""exit-cylinder: candidates off the cylinder around a locked point."""

import math

import numpy as np

from track.cosines import cosines, distances
from track.cylinder import DangerCylinder
from track.tracker.exit import exit_cylinder, exit_points
from track.tracker.lock import lock_onto_cylinder
from track.testing import points_on_circle

from .conftest import triangle_with_min_angle


def moved_off(k, rng, delta):
    """A locked point Q (lock of a camera on the cylinder) and the camera P moved delta off it."""
    phi, h = rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 5.0)
    Q = np.array([math.cos(phi), math.sin(phi), h])
    (qx, qy, qz), *_ = lock_onto_cylinder(*cosines(*distances(*Q, k), k), k)
    # Off the cylinder: radially by delta, plus a move of up to delta along it.
    t = rng.normal(size=2) * delta / 2
    P = np.array([(1 + delta) * math.cos(phi + t[0]), (1 + delta) * math.sin(phi + t[0]),
                  h + t[1]])
    return np.array([qx, qy, qz]), P


def test_one_candidate_is_five_times_closer_than_the_locked_point():
    rng = np.random.default_rng(0)
    for layout in (points_on_circle(), triangle_with_min_angle(rng, 30),
                   triangle_with_min_angle(rng, 15)):
        k = DangerCylinder(layout).canonical
        ratios = []
        for _ in range(700):
            delta = rng.uniform(0.005, 0.05) * rng.choice([-1, 1])
            Q, P = moved_off(k, rng, delta)
            c = cosines(*distances(*P, k), k)
            plus, minus, _ = exit_cylinder(*Q, *c, k)
            best = min(np.linalg.norm(np.array(plus) - P), np.linalg.norm(np.array(minus) - P))
            ratios.append(np.linalg.norm(Q - P) / max(best, 1e-300))
        assert min(ratios) >= 5, np.sort(ratios)[:5]


def test_candidates_are_second_order_accurate():
    """Unpolished candidates: error falls like delta^2 as the camera nears the cylinder."""
    k = DangerCylinder(points_on_circle()).canonical
    phi, h = 0.7, 2.0
    errs = []
    for delta in (0.04, 0.02, 0.01):
        Q = np.array([math.cos(phi), math.sin(phi), h])
        P = np.array([(1 + delta) * math.cos(phi), (1 + delta) * math.sin(phi), h])
        c = cosines(*distances(*P, k), k)
        plus, minus, kappa = exit_points(*Q, *c, k)
        errs.append(min(np.linalg.norm(np.array(plus) - P), np.linalg.norm(np.array(minus) - P)))
        assert kappa > 0
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0


def test_the_nearer_candidate_explains_the_cosines():
    k = DangerCylinder(points_on_circle()).canonical
    rng = np.random.default_rng(1)
    for _ in range(200):
        Q, P = moved_off(k, rng, rng.uniform(0.02, 0.05) * rng.choice([-1, 1]))
        c = np.array(cosines(*distances(*P, k), k))
        plus, minus, kappa = exit_cylinder(*Q, *c, k, refine_steps=2)
        before = np.sum((np.array(cosines(*distances(*Q, k), k)) - c) ** 2)
        cand = min((plus, minus), key=lambda p: np.linalg.norm(np.subtract(p, P)))
        after = np.sum((np.array(cosines(*distances(*cand, k), k)) - c) ** 2)
        assert after < 1e-4 * before
        assert np.linalg.norm(np.subtract(plus, minus)) > 0.005


def test_exit_vectorises():
    k = DangerCylinder(points_on_circle()).canonical
    rng = np.random.default_rng(2)
    pairs = [moved_off(k, rng, 0.02) for _ in range(20)]
    Q = np.array([q for q, _ in pairs])
    c = np.array([cosines(*distances(*p, k), k) for _, p in pairs])
    plus, minus, _ = exit_cylinder(Q[:, 0], Q[:, 1], Q[:, 2], c[:, 0], c[:, 1], c[:, 2], k)
    for i in range(20):
        p1, m1, _ = exit_cylinder(*Q[i], *c[i], k)
        assert np.allclose(p1, [v[i] for v in plus], atol=1e-12)
        assert np.allclose(m1, [v[i] for v in minus], atol=1e-12)


def test_below_the_plane_the_candidates_are_the_mirror_images():
    rng = np.random.default_rng(7)
    k = DangerCylinder(triangle_with_min_angle(rng, 20)).canonical
    for _ in range(50):
        Q, P = moved_off(k, rng, rng.uniform(0.01, 0.04))
        c = cosines(*distances(*P, k), k)
        up = exit_cylinder(*Q, *c, k, refine_steps=2)
        down = exit_cylinder(Q[0], Q[1], -Q[2], *c, k, refine_steps=2)
        for a, b in zip(up[:2], down[:2]):
            assert np.allclose(b, (a[0], a[1], -a[2]), rtol=0, atol=1e-12) and np.signbit(b[2])
        assert down[2] == up[2]
    # Some of these candidates were clamped onto the plane (Z' < 0: z = -0.0 below it) before
    # polishing; they must stay on the locked point's side.


def test_refine_steps_are_basic_iteration_steps_from_the_candidates():
    """refine_steps = 0 gives exit_points' candidates; n gives n basic-iteration steps (capped
    by polish's max_step when one is given)."""
    from track.tracker.basic import basic_iteration
    from track.tracker.exit import polish

    rng = np.random.default_rng(8)
    k = DangerCylinder(points_on_circle()).canonical
    moved = 0
    for _ in range(50):
        Q, P = moved_off(k, rng, rng.uniform(0.01, 0.04))
        c = cosines(*distances(*P, k), k)
        raw = exit_points(*Q, *c, k)
        assert np.allclose(exit_cylinder(*Q, *c, k, refine_steps=0)[:2], raw[:2], rtol=0, atol=0)
        for steps in (1, 3):
            got = exit_cylinder(*Q, *c, k, jclip=1e-3, refine_steps=steps)
            for cand, g in zip(raw[:2], got[:2]):
                want = basic_iteration(*cand, *c, k, 1e-3, steps)[:3]
                assert np.allclose(g, want, rtol=0, atol=1e-14)
                moved += np.linalg.norm(np.subtract(g, cand)) > 1e-9
        assert np.allclose(exit_cylinder(*Q, *c, k)[:2], exit_cylinder(*Q, *c, k, 1e-50, 1)[:2])
        capped = polish(raw[0], *c, k, steps=1, max_step=1e-6)
        assert np.allclose(capped, basic_iteration(*raw[0], *c, k, 1e-50, 1, 1e-6)[:3], atol=1e-15)
    assert moved > 0


def test_the_candidates_fit_the_cosines_to_third_order():
    """The expansion is exact through second order (the Q(dr) term of J w' = Delta c - Q(dr)/2),
    so the cosine residual at the unpolished candidates falls like delta^3 as the camera nears
    the cylinder; without the second-order term it falls like delta^2."""
    from track.tracker.exit import exit_candidates

    rng = np.random.default_rng(9)
    for layout in (points_on_circle(), triangle_with_min_angle(rng, 25)):
        k = DangerCylinder(layout).canonical
        for phi, h in ((0.7, 2.0), (2.0, 1.0), (-1.0, 3.0)):
            res = []
            for delta in (0.01, 0.005, 0.0025):
                Q = np.array([math.cos(phi), math.sin(phi), h])
                P = Q * [1 + delta, 1 + delta, 1]
                c = cosines(*distances(*P, k), k)
                plus, minus, _ = exit_candidates(*distances(*Q, k), *c, k)
                res.append(max(np.linalg.norm(np.subtract(cosines(*r, k), c)) for r in (plus, minus)))
            order = np.log2(np.array(res[:-1]) / np.array(res[1:]))
            assert np.all(order > 2.5), order


def test_where_the_nearby_solutions_are_complex_the_two_candidates_are_one():
    """kappa < 0 (the cosines moved away from any real pair of solutions) is returned as 0, and
    the two candidates coincide; polish defaults to one paper step (JCLIP 1e-50)."""
    from track.tracker.basic import basic_iteration
    from track.tracker.exit import exit_candidates, polish

    rng = np.random.default_rng(10)
    k = DangerCylinder(points_on_circle()).canonical
    complex_pairs = 0
    for _ in range(40):
        phi, h = rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 3.0)
        Q = np.array([math.cos(phi), math.sin(phi), h])
        c = np.array(cosines(*distances(*Q, k), k)) + rng.normal(size=3) * 1e-5
        plus, minus, kappa = exit_candidates(*distances(*Q, k), *c, k)
        assert kappa >= 0.0
        if kappa == 0.0:
            complex_pairs += 1
            assert np.allclose(plus, minus, rtol=0, atol=1e-15)
        else:
            assert not np.allclose(plus, minus, rtol=0, atol=1e-9)
        raw = exit_points(*Q, *c, k)
        assert np.allclose(polish(raw[0], *c, k), basic_iteration(*raw[0], *c, k, 1e-50, 1)[:3],
                           rtol=0, atol=1e-15)
        assert polish(raw[0], *c, k, steps=0) is raw[0]
    # l . Delta c is symmetric about 0 for isotropic noise, so about half the pairs are complex:
    # binomial(40, 1/2) lies in [5, 35] with probability 1 - 2e-7.
    assert 5 <= complex_pairs <= 35


def test_one_track_is_computed_in_python_floats():
    """The scalar path (track._ops) stays in Python floats from end to end: candidates, their
    polish and kappa, as the one-track step relies on."""
    rng = np.random.default_rng(9)
    k = DangerCylinder(triangle_with_min_angle(rng, 20)).canonical
    Q, P = moved_off(k, rng, 0.02)
    Q = tuple(float(v) for v in Q)
    c = tuple(float(v) for v in cosines(*distances(*P, k), k))
    for plus, minus, kappa in (exit_points(*Q, *c, k), exit_cylinder(*Q, *c, k)):
        assert all(type(v) is float for v in (*plus, *minus, kappa))
