"""The canonical frame of Rieck's section 2.2 and 5.1, and the danger cylinder's distance."""

import math

import numpy as np
import pytest

from track import DangerCylinder, TrackError


def random_triangles(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        P = rng.normal(size=(3, 3)) * rng.uniform(0.1, 10)
        if np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0])) > 1e-2 * np.abs(P).max() ** 2:
            yield P


def test_canonical_frame_puts_points_on_unit_circle_with_zero_t_sum():
    for P in random_triangles(300):
        cyl = DangerCylinder(P)
        pc = cyl.to_canonical(P)
        assert np.allclose(pc[:, 2], 0, atol=1e-12)
        assert np.allclose(np.hypot(pc[:, 0], pc[:, 1]), 1, atol=1e-12)
        k = cyl.canonical
        assert abs(k.t1 + k.t2 + k.t3) < 1e-9 * (1 + k.t_sigma)
        assert np.allclose(cyl.to_world(pc), P, atol=1e-12 * np.abs(P).max())


def test_rotation_solves_the_papers_cubic_in_u():
    # Section 5.1: with u = tan(alpha / 2), sum_j (t_j - u)/(1 + t_j u) = 0 for the initial t_j.
    for P in random_triangles(100, seed=1):
        cyl = DangerCylinder(P)
        k = cyl.canonical
        t_new = np.array([k.t1, k.t2, k.t3])
        # Undo the rotation: initial angles are phi + alpha (mod 2 pi).
        t0 = np.tan((cyl.phi + cyl.alpha) / 2)
        u = math.tan(cyl.alpha / 2)
        assert np.allclose((t0 - u) / (1 + t0 * u), t_new, rtol=1e-8, atol=1e-8)
        cubic = sum((t0[j] - u) * np.prod([1 + t0[m] * u for m in range(3) if m != j])
                    for j in range(3))
        scale = np.prod(1 + np.abs(t0) * abs(u))
        assert abs(cubic) < 1e-9 * scale


def test_paper_layout_is_reproduced():
    # Section 5.3: t = (4.3, -4.0, -0.3) already sums to zero.
    t = np.array([4.3, -4.0, -0.3])
    phi = 2 * np.arctan(t)
    P = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=1) * 2.5 + [1, 2, 3]
    cyl = DangerCylinder(P)
    assert cyl.radius == pytest.approx(2.5)
    assert np.allclose(cyl.center_world, [1, 2, 3], atol=1e-12)
    assert abs(abs(cyl.axis_world[2]) - 1) < 1e-12
    # The paper's t is one of the rotations with t1 + t2 + t3 = 0: asked for, it is the frame.
    paper = DangerCylinder(P, t_hint=t)
    assert np.allclose(paper.canonical.t, t, atol=1e-9)
    # The default frame is another of them (the best conditioned): the same points rotated
    # about the axis, so each point's angle moves by one common amount, and its t also sums to 0.
    k = cyl.canonical
    assert abs(sum(k.t)) < 1e-12 and np.max(np.abs(k.t)) < 0.5 * np.max(np.abs(t))  # 1.06, 4.3
    shift = np.angle(np.exp(1j * (2 * np.arctan(k.t) - 2 * np.arctan(paper.canonical.t))))
    assert np.allclose(shift, shift[0], atol=1e-9)
    assert np.allclose(cyl.to_canonical(P)[:, :2], k.xy, atol=1e-12)


def test_signed_distance_is_negative_inside_and_works_on_batches():
    P = np.array([[1.0, 0, 0], [-0.5, 0.8660254037844386, 0], [-0.5, -0.8660254037844386, 0]])
    cyl = DangerCylinder(P * 3)
    assert cyl.radius == pytest.approx(3)
    C = np.array([[0, 0, 5], [3, 0, 1], [4, 0, -2], [0, 2.5, 7]])
    assert np.allclose(cyl.signed_distance(C), [-3, 0, 1, -0.5])
    assert cyl.signed_distance(C[2]) == pytest.approx(1)


def test_tilted_plane_cylinder_axis_is_the_plane_normal():
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    P = np.array([[1.0, 0, 0], [0, 1, 0], [-1, 0, 0]]) @ Q.T
    cyl = DangerCylinder(P)
    assert abs(abs(cyl.axis_world @ Q[:, 2]) - 1) < 1e-12
    C = cyl.center_world + 5 * cyl.axis_world + 1.0 * (P[0] - cyl.center_world)
    assert cyl.signed_distance(C) == pytest.approx(0, abs=1e-12)


@pytest.mark.parametrize("P, what", [
    ([[0, 0, 0], [1, 1, 1], [2, 2, 2]], "collinear"),
    ([[0, 0, 0], [0, 0, 0], [1, 0, 0]], "coincide"),
    ([[0, 0, 0], [1, 0, 0]], "shape"),
    ([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], "NaN"),
])
def test_bad_control_points_are_named(P, what):
    with pytest.raises(TrackError, match=what):
        DangerCylinder(P)


from hypothesis import assume, given, settings, strategies as st  # noqa: E402

coords = st.floats(-100, 100, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coords, coords, coords), min_size=3, max_size=3),
       st.tuples(coords, coords, coords))
def test_canonical_round_trip_and_distance_for_any_triangle(pts, cam):
    P = np.array(pts)
    sides = np.linalg.norm(P[[1, 2, 0]] - P[[2, 0, 1]], axis=1)
    area2 = np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0]))
    assume(sides.min() >= 1e-3 and area2 >= 1e-2 * sides.max() ** 2)  # degenerate: rejected
    cyl = DangerCylinder(P)
    C = np.array(cam)
    assert np.allclose(cyl.to_world(cyl.to_canonical(C)), C, atol=1e-9 * (1 + np.abs(C).max()))
    can = cyl.to_canonical(C)
    rho = np.hypot(can[0], can[1]) * cyl.radius
    assert np.isclose(cyl.signed_distance(C), rho - cyl.radius,
                      atol=1e-9 * (1 + np.abs(C).max() + cyl.radius))


def test_the_papers_frame_can_be_chosen():
    from track import RieckTracker, TrackerConfig
    from track.testing import PAPER_T, bearings, look_at, points_on_circle

    P = points_on_circle(radius=2.0)
    default = DangerCylinder(P)
    paper = DangerCylinder(P, t_hint=PAPER_T)
    assert np.allclose(paper.canonical.t, PAPER_T, atol=1e-9)
    assert abs(sum(default.canonical.t)) < 1e-12
    assert np.max(np.abs(default.canonical.t)) < np.max(np.abs(paper.canonical.t))
    # Either frame tracks the same camera to the same place (exact bearings, off the cylinder).
    C = np.array([3.5, 1.0, 4.0])
    b = bearings(P, C, look_at(C, [0, 0, 0]))
    for hint in (None, PAPER_T):
        trk = RieckTracker(P, TrackerConfig(predict=False), t_hint=hint)  # camera at rest
        trk.reset(C + 0.01)
        for _ in range(4):
            est = trk.step(b)
        assert np.allclose(est.C_world, C, atol=1e-9)


def brute_force_zero_t_sum_frames(cyl, n=200_000):
    """Every rotation about the axis with t1 + t2 + t3 = 0, found by scanning the angle of P1.

    Independent of the module's bisection: the points' angles in the canonical frame are those of
    ``cyl`` shifted by one common angle; the t-sum changes sign (through a root or a pole) between
    scan points, and a root is where it is small on both sides. Returns the (3,) t of each root.
    """
    phi = np.arctan2(cyl.canonical.y1, cyl.canonical.x1), \
        np.arctan2(cyl.canonical.y2, cyl.canonical.x2), np.arctan2(cyl.canonical.y3, cyl.canonical.x3)
    shifts = np.linspace(-np.pi, np.pi, n, endpoint=False)
    t = np.tan((np.array(phi)[None, :] + shifts[:, None]) / 2)
    s = t.sum(axis=1)
    found = []
    for i in np.nonzero(np.sign(s[:-1]) != np.sign(s[1:]))[0]:
        if np.abs(t[i]).max() < 1e3 and np.abs(t[i + 1]).max() < 1e3:  # not a pole
            w = s[i] / (s[i] - s[i + 1])
            root = (1 - w) * t[i] + w * t[i + 1]
            if not any(np.allclose(root, f, atol=1e-6) for f in found):  # a zero on a scan point
                found.append(root)
    return np.array(found)


def test_the_default_frame_is_the_zero_t_sum_rotation_with_the_smallest_t():
    for P in random_triangles(60, seed=4):
        cyl = DangerCylinder(P)
        roots = brute_force_zero_t_sum_frames(cyl)
        assert 1 <= len(roots) <= 3
        best = roots[np.argmin(np.abs(roots).max(axis=1))]
        assert np.allclose(cyl.canonical.t, best, rtol=1e-3, atol=1e-3)
        # and with a hint, the root nearest the hint
        for hint in roots:
            hinted = DangerCylinder(P, t_hint=hint)
            nearest = roots[np.argmin(((roots - hinted.canonical.t) ** 2).sum(axis=1))]
            assert np.allclose(hinted.canonical.t, nearest, rtol=1e-3, atol=1e-3)
            assert np.allclose(hinted.canonical.t, hint, rtol=1e-3, atol=1e-3)


def test_the_canonical_constants_are_their_definitions():
    """Appendix A's constants from the points themselves: coordinates, t, squared sides, t_pi,
    t_sigma and iota."""
    for P in random_triangles(100, seed=5):
        cyl = DangerCylinder(P)
        k = cyl.canonical
        assert np.array_equal(cyl.points_world, P)
        pc = cyl.to_canonical(P)
        assert np.allclose([k.x1, k.x2, k.x3], pc[:, 0], atol=1e-12)
        assert np.allclose([k.y1, k.y2, k.y3], pc[:, 1], atol=1e-12)
        t = np.tan(np.arctan2(pc[:, 1], pc[:, 0]) / 2)
        assert np.allclose(k.t, t, rtol=1e-9, atol=1e-12)
        sides = [np.sum((P[b] - P[c]) ** 2) / cyl.radius ** 2 for b, c in ((1, 2), (2, 0), (0, 1))]
        assert np.allclose([k.D1, k.D2, k.D3], sides, rtol=1e-10)
        assert np.isclose(k.t_pi, t.prod(), rtol=1e-9, atol=1e-12)
        assert np.isclose(k.t_sigma, (t ** 2).sum(), rtol=1e-9)
        det = np.linalg.det(np.array([[k.x1 - k.x3, k.y1 - k.y3], [k.x2 - k.x3, k.y2 - k.y3]]))
        assert np.isclose(k.iota, det, rtol=1e-9, atol=1e-12)


def test_directions_and_heights():
    """Directions rotate without the scale; height is the signed distance from the plane."""
    rng = np.random.default_rng(6)
    for P in random_triangles(30, seed=6):
        cyl = DangerCylinder(P)
        X, v = rng.normal(size=(5, 3)) * 4, rng.normal(size=(5, 3))
        moved = (cyl.to_canonical(X + v) - cyl.to_canonical(X)) * cyl.radius
        assert np.allclose(cyl.directions_to_canonical(v), moved, atol=1e-10)
        assert np.allclose(cyl.directions_to_canonical(v[0]), moved[0], atol=1e-10)
        h = cyl.height(X)
        assert np.allclose(h, cyl.to_canonical(X)[:, 2] * cyl.radius, atol=1e-10)
        # one point gives a Python float (not numpy's float64, which isinstance also accepts)
        assert type(cyl.height(X[0])) is float and np.isclose(cyl.height(X[0]), h[0])
        assert type(cyl.signed_distance(X[0])) is float
        assert cyl.signed_distance(X).shape == (5,)
    with pytest.raises(TrackError, match=r"^C_world must have shape \(3,\) or \(N, 3\), got \(2,\)$"):
        cyl.signed_distance([1.0, 2.0])
    assert "DangerCylinder(radius=" in repr(cyl) and f"{cyl.canonical.t1:.4g}" in repr(cyl)
