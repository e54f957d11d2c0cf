"""Pixels become unit bearings in OpenCV's camera frame; control points keep the order P1, P2, P3."""

import json

import cv2
import numpy as np
import pytest

from detect import (Camera, DetectError, bearings_from_pixels, control_point_bearings,
                    cosines_from_bearings, read_detections, sequence_bearings)
from detect.bearings import distort_normalized, normalized_from_pixels

K = np.array([[554.0, 0.0, 319.5], [0.0, 550.0, 239.5], [0.0, 0.0, 1.0]])


def random_points_cam(rng, n):
    p = rng.uniform([-1, -0.8, 1.0], [1, 0.8, 4.0], size=(n, 3))
    return p


def test_bearings_are_unit_rays_through_the_pixels():
    rng = np.random.default_rng(0)
    X = random_points_cam(rng, 50)
    uv = (K @ X.T).T
    uv = uv[:, :2] / uv[:, 2:]
    b = bearings_from_pixels(uv, Camera(640, 480, K))
    assert np.allclose(np.linalg.norm(b, axis=1), 1.0)
    assert np.allclose(b, X / np.linalg.norm(X, axis=1, keepdims=True), atol=1e-12)


def test_principal_point_maps_to_the_optical_axis():
    b = bearings_from_pixels([319.5, 239.5], Camera(640, 480, K))
    assert np.allclose(b, [0, 0, 1])
    # x right, y down.
    right, down = bearings_from_pixels([[400.0, 239.5], [319.5, 300.0]], Camera(640, 480, K))
    assert right[0] > 0 and abs(right[1]) < 1e-15 and down[1] > 0


@pytest.mark.parametrize("model,coeffs", [
    ("opencv", [-0.28, 0.09, 0.0007, -0.0004, -0.01]),
    ("opencv", [0.05, -0.02, 0.0, 0.0]),
    ("fisheye", [0.05, -0.01, 0.002, -0.0005]),
])
def test_distorted_pixels_are_undistorted_before_becoming_bearings(model, coeffs):
    rng = np.random.default_rng(1)
    X = random_points_cam(rng, 40)
    cam = Camera(640, 480, K, model, np.array(coeffs))
    if model == "opencv":
        uv, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, np.array(coeffs))
    else:
        uv, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K,
                                          np.array(coeffs))
    b = bearings_from_pixels(uv.reshape(-1, 2), cam)
    truth = X / np.linalg.norm(X, axis=1, keepdims=True)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", b, truth), -1, 1))
    assert angle.max() < 1e-7  # rad, about 5e-5 px; a pixel is about 1.8e-3 rad here


def test_batches_keep_their_shape():
    uv = np.full((5, 3, 2), 300.0)
    assert bearings_from_pixels(uv, Camera(640, 480, K)).shape == (5, 3, 3)


def test_control_point_bearings_follow_the_given_order_and_cosines_follow_rieck():
    cam = Camera(640, 480, K)
    centers = {7: [100.0, 100.0], 3: [500.0, 120.0], 11: [300.0, 400.0], 42: [10.0, 10.0]}
    B = control_point_bearings(centers, (3, 11, 7), cam)
    assert np.allclose(B, bearings_from_pixels(np.array([centers[3], centers[11], centers[7]]),
                                               cam))
    c = cosines_from_bearings(B)
    assert np.allclose(c, [B[1] @ B[2], B[2] @ B[0], B[0] @ B[1]])
    with pytest.raises(DetectError, match=r"^no centre for control tag\(s\) \[11, 7\]; this frame is "
                                          r"not usable for P3P \(check its usable flag\)$"):
        control_point_bearings({3: [1.0, 2.0]}, (3, 11, 7), cam)
    with pytest.raises(DetectError, match="three distinct"):
        control_point_bearings(centers, (3, 3, 7), cam)


def test_bad_pixels_are_clear_errors():
    cam = Camera(640, 480, K)
    with pytest.raises(DetectError,
                       match=r"^pixels_px must have shape \(\.\.\., 2\) \(u, v\), got \(3,\)$"):
        bearings_from_pixels([1.0, 2.0, 3.0], cam)
    with pytest.raises(DetectError, match=r"^pixels_px contains NaN or infinite values$"):
        bearings_from_pixels([np.nan, 2.0], cam)
    with pytest.raises(DetectError, match=r"^camera must be a detect\.Camera, got ndarray$"):
        bearings_from_pixels([1.0, 2.0], K)


def test_bearings_of_a_detected_sequence_match_the_ground_truth(dataset_dir):
    from detect import detect_sequence

    detect_sequence(dataset_dir, progress=False, options={"subpixel": "template"})
    index, B, usable = sequence_bearings(dataset_dir)
    assert usable.all() and B.shape == (len(index), 3, 3)
    tags = json.loads((dataset_dir / "tags.json").read_text())["tags"]
    P = np.array([t["center_world"] for t in sorted(tags, key=lambda t: t["control_point"])])
    errors = []
    for k, line in enumerate((dataset_dir / "frames.jsonl").read_text().splitlines()):
        f = json.loads(line)
        R_world_cam, C = np.array(f["R_world_cam"]), np.array(f["C_world"])
        X = (P - C) @ R_world_cam  # rows: R_world_cam.T @ (P_j - C)
        truth = X / np.linalg.norm(X, axis=1, keepdims=True)
        errors.append(np.arccos(np.clip(np.einsum("ij,ij->i", B[k], truth), -1, 1)))
    errors = np.concatenate(errors)
    print(f"bearing angular error: RMS {np.sqrt(np.mean(errors**2)) * 1e6:.1f} urad, "
          f"max {errors.max() * 1e6:.1f} urad (1 px = {1e6 / 554:.0f} urad)")
    assert errors.max() < 0.1 / 554  # a tenth of a pixel
    frames = read_detections(dataset_dir)
    assert frames[0].control_ids == (0, 1, 2)
    assert np.allclose(frames[0].cosines(Camera.from_json(dataset_dir / "camera.json")),
                       cosines_from_bearings(B[0]))


def test_under_lens_distortion_centres_are_the_distorted_images_of_the_tag_centres(tmp_path):
    from detect import detect_sequence
    from detect.synthetic import write_synthetic_dataset

    d = write_synthetic_dataset(tmp_path, n_frames=2, supersample=4,
                                distortion=[-0.25, 0.08, 0.0005, -0.0003, -0.01])
    detect_sequence(d, progress=False)
    truth = [json.loads(s) for s in (d / "frames.jsonl").read_text().splitlines()]
    errors = []
    for f, gt in zip(read_detections(d), truth):
        assert f.usable
        for i, tag in f.tags.items():
            errors.append(tag.center_px - gt["tags"][str(i)]["center_px"])
            assert np.abs(tag.corners_px - gt["tags"][str(i)]["corners_px"]).max() < 0.1
    rms = np.sqrt(np.mean(np.sum(np.square(errors), axis=1)))
    print(f"centre RMS under distortion: {rms:.4f} px")
    assert rms <= 0.04  # six tags; 16 samples per pixel make these frames noisier than others


def opencv_distorted(xy, k):
    """Brown-Conrady as OpenCV documents it: k1, k2, p1, p2[, k3]."""
    k1, k2, p1, p2, k3 = (list(k) + [0.0])[:5]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    return np.column_stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y])


def fisheye_distorted(xy, k):
    """Kannala-Brandt as OpenCV's fisheye module documents it: theta_d = theta (1 + k1 theta^2 + ...)."""
    r = np.linalg.norm(xy, axis=1)
    theta = np.arctan(r)
    theta_d = theta * (1 + k[0] * theta ** 2 + k[1] * theta ** 4 + k[2] * theta ** 6
                       + k[3] * theta ** 8)
    return xy * (theta_d / r)[:, None]


@pytest.mark.parametrize("model,coeffs", [
    ("none", []),
    ("opencv", [-0.28, 0.09, 0.0007, -0.0004, -0.01]),
    ("opencv", [0.05, -0.02, 0.001, 0.002]),
    ("fisheye", [0.05, -0.01, 0.002, -0.0005]),
])
def test_distort_normalized_is_the_documented_projection_and_normalized_from_pixels_its_inverse(
        model, coeffs):
    K2 = np.array([[554.0, 0.0, 301.5], [0.0, 550.0, 251.5], [0.0, 0.0, 1.0]])
    cam = Camera(640, 480, K2, model, np.array(coeffs, float))
    xy = np.random.default_rng(3).uniform(-0.5, 0.5, size=(200, 2))
    distorted = {"none": lambda a: a, "opencv": lambda a: opencv_distorted(a, coeffs),
                 "fisheye": lambda a: fisheye_distorted(a, coeffs)}[model](xy)
    expected = distorted @ K2[:2, :2].T + K2[:2, 2]
    uv = distort_normalized(xy, cam)
    assert np.allclose(uv, expected, rtol=0, atol=1e-9)
    assert distort_normalized(xy.reshape(4, 50, 2), cam).shape == (4, 50, 2)
    # Undistortion converges to 1e-14 in normalised coordinates (OpenCV's default stops at
    # about 1e-5 for the strong radial model above).
    assert np.allclose(normalized_from_pixels(uv, cam), xy, rtol=0, atol=1e-13)


def test_integer_pixels_are_undistorted_like_floats():
    cam = Camera(640, 480, K, "opencv", np.array([-0.28, 0.09, 0.0007, -0.0004, -0.01]))
    px = np.array([[10, 20], [320, 240], [600, 470]])
    assert np.allclose(normalized_from_pixels(px, cam), normalized_from_pixels(px.astype(float), cam),
                       rtol=0, atol=1e-15)
