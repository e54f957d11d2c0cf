"""Orientation from position against an independent Kabsch (SVD) solution."""

import numpy as np

from track.tracker.orientation import rotation_from_bearings, rotation_from_bearings_scalar
from track.testing import bearings, points_on_circle, random_rotation


def kabsch(B, U):
    """Least-squares rotation R with R b_j ~ u_j (SVD)."""
    H = B.T @ U
    Us, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ Us.T))])
    return Vt.T @ D @ Us.T


def test_exact_bearings_give_the_exact_rotation():
    rng = np.random.default_rng(0)
    P = points_on_circle(radius=2.0)
    for _ in range(200):
        R = random_rotation(rng)
        C = rng.normal(size=3) * 3 + [0, 0, 4]
        b = bearings(P, C, R)
        assert np.allclose(rotation_from_bearings(b, C, P), R, atol=1e-12)
        assert np.allclose(rotation_from_bearings_scalar(b.tolist(), C.tolist(), P.tolist()),
                           R, atol=1e-12)


def test_noisy_bearings_stay_close_to_least_squares():
    rng = np.random.default_rng(1)
    P = points_on_circle(radius=2.0)
    for _ in range(200):
        R = random_rotation(rng)
        C = rng.normal(size=3) * 3 + [0, 0, 4]
        b = bearings(P, C, R) + rng.normal(size=(3, 3)) * 1e-4
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        U = (P - C) / np.linalg.norm(P - C, axis=1, keepdims=True)
        R_ls = kabsch(b, U)
        R_ours = rotation_from_bearings(b, C, P)
        angle = np.degrees(np.arccos(np.clip((np.trace(R_ls.T @ R_ours) - 1) / 2, -1, 1)))
        assert angle < 0.02
        assert np.allclose(R_ours @ R_ours.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R_ours), 1)


def test_batched_rotation_matches_single():
    rng = np.random.default_rng(2)
    P = points_on_circle()
    R = random_rotation(rng, 10)
    C = rng.normal(size=(10, 3)) + [0, 0, 3]
    b = bearings(P, C, R)
    assert np.allclose(rotation_from_bearings(b, C, P), R, atol=1e-12)
