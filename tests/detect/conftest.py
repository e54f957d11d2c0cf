"""Exact synthetic images and dataset folders for the detection tests."""

import numpy as np
import pytest
import cv2

from detect.synthetic import (plane_homography, render_tags, tag_cell_frame, tag_cells,
                              tag_truth, write_synthetic_dataset)

K_640 = np.array([[554.0, 0.0, 319.5], [0.0, 554.0, 239.5], [0.0, 0.0, 1.0]])


def tags_in_view(family, ids, rng, *, tilt_rad=0.35, size_m=0.2, positions=None):
    """Tags facing the camera with random tilts: [(cells, H)] and {id: (center, corners)}."""
    positions = positions or [(-0.4, -0.15, 2.0), (0.35, -0.2, 1.8), (0.0, 0.3, 2.2),
                              (0.45, 0.3, 2.4), (-0.45, 0.3, 2.1)]
    drawn, truth = [], {}
    for tag_id, pos in zip(ids, positions):
        R, _ = cv2.Rodrigues(rng.normal(0.0, tilt_rad, 3))
        cells = tag_cells(family, tag_id)
        m = cells.shape[0]
        origin, ex, ey = tag_cell_frame([0, 0, 0], [1, 0, 0], [0, 1, 0], size_m, m)
        H = plane_homography(K_640, R, pos, origin, ex, ey)
        drawn.append((cells, H))
        truth[tag_id] = tag_truth(H, m)
    return drawn, truth


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def tilted_frames():
    """Six 640x480 frames of three tag36h11 tags (ids 0, 1, 2), tilted, with 8-bit noise."""
    rng = np.random.default_rng(7)
    frames = []
    for k in range(6):
        drawn, truth = tags_in_view("tag36h11", [0, 1, 2], rng)
        frames.append((render_tags((480, 640), drawn, noise_sigma=1.0, seed=k), truth))
    return frames


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory):
    """A dataset folder in the format of ``p3p render``: 4 frames, tags 0, 1, 2."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("dataset"), n_frames=4)
