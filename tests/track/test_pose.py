"""track.pose.look_at: the one look-at of the project (scenes, detect's synthetic data, the
tests' and benchmarks' cameras)."""

import numpy as np
import pytest

from track.pose import look_at, looks_along_up


def test_look_at_points_the_optical_axis_at_the_target_with_up_upwards():
    C, target = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.5, 0.0])
    R = look_at(C, target, [0, 0, 1])
    assert np.allclose(R[:, 2], (target - C) / np.linalg.norm(target - C))
    assert R[:, 1] @ [0, 0, 1] < 0          # image y (down) points away from world up
    assert abs(R[:, 0] @ [0, 0, 1]) < 1e-12  # image x is level
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1)


def test_a_batch_is_each_row_looked_at_alone_to_the_bit():
    rng = np.random.default_rng(4)
    C, T, up = rng.normal(size=(200, 3)) * 3, rng.normal(size=(200, 3)), rng.normal(size=3)
    R = look_at(C, T, up)
    assert R.shape == (200, 3, 3)
    assert all(np.array_equal(R[k], look_at(C[k], T[k], up)) for k in range(200))


@pytest.mark.parametrize("C", [[0.0, 0.0, 5.0], [0.0, 0.0, -2.0]])
def test_looking_along_up_is_told_and_the_world_x_axis_serves_as_up(C):
    assert looks_along_up(C, [0.0, 0.0, 0.0])
    assert not looks_along_up([0.1, 0.0, 5.0], [0.0, 0.0, 0.0])
    R = look_at(C, [0.0, 0.0, 0.0])
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
    assert np.allclose(R[:, 2], -np.sign(C[2]) * np.array([0.0, 0.0, 1.0]))
    assert abs(R[:, 0] @ [1.0, 0.0, 0.0]) < 1e-12   # image x is normal to the stand-in up
    both = looks_along_up(np.array([C, [1.0, 0.0, 5.0]]), np.zeros(3))
    assert both.tolist() == [True, False]
