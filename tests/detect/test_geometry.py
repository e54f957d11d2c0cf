"""The centre of a quad is the homography image of the square's centre, for any homography."""

import numpy as np
from hypothesis import given, settings, strategies as st

from detect import Camera, bearings_from_pixels, center_from_corners, homography_center
from detect.synthetic import corner_cells, project_cells

finite = st.floats(-0.3, 0.3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(finite, min_size=8, max_size=8))
def test_diagonals_meet_at_the_image_of_the_centre(h):
    H = np.eye(3) + np.array(h + [0.0]).reshape(3, 3) * [[1, 1, 50], [1, 1, 50], [0.002, 0.002, 0]]
    corners = project_cells(H, corner_cells(8))
    center = project_cells(H, [[4.0, 4.0]])[0]
    assert np.allclose(homography_center(corners), center, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(st.floats(-300, 900), st.floats(-300, 700),
       st.floats(-0.3, 0.1), st.floats(-0.05, 0.1), st.floats(-0.002, 0.002))
def test_centre_from_distorted_corners_is_the_distorted_centre(u, v, k1, k2, p1):
    K = np.array([[554.0, 0, 319.5], [0, 554.0, 239.5], [0, 0, 1]])
    cam = Camera(640, 480, K, "opencv", np.array([k1, k2, p1, -p1, 0.0]))
    from detect import distort_normalized, normalized_from_pixels

    # A small square in front of the camera, around the ray through pinhole pixel (u, v).
    c = np.linalg.solve(K, [u, v, 1.0])
    sq = np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]]) * 0.02
    tilt = np.array([[1.0, 0.2], [-0.1, 0.9]])
    corners_xy = c[:2] + sq @ tilt.T
    center_xy = c[:2]
    # Keep to where the distortion model is invertible (monotonic in the radius).
    r = np.hypot(*corners_xy.T).max()
    if 1 + 3 * k1 * r**2 + 5 * k2 * r**4 <= 0.2:
        return
    got = center_from_corners(distort_normalized(corners_xy, cam), cam)
    assert np.allclose(got, distort_normalized(center_xy, cam), atol=1e-6)
    b = bearings_from_pixels(got, cam)
    assert np.isclose(np.linalg.norm(b), 1.0)
    assert np.allclose(normalized_from_pixels(got, cam), center_xy, atol=1e-8)
