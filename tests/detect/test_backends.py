"""Both backends find the right ids, and centres and corners where the homography puts them."""

import numpy as np
import pytest

from detect import (AprilTagBackend, ArucoBackend, CORNER_ORDER, DetectError, make_detector,
                    preset_options)
from detect.synthetic import render_tags, tag_cells, tag_truth, plane_homography, tag_cell_frame

from .conftest import K_640, tags_in_view


def rms(errors):
    e = np.asarray(errors, float).reshape(-1, 2)
    return float(np.sqrt((e ** 2).sum(axis=1).mean()))


def centre_errors(backend, frames):
    errs, corner_errs, ids = [], [], []
    for image, truth in frames:
        found = backend.detect(image)
        ids.append(sorted(d.tag_id for d in found))
        for d in found:
            center, corners = truth[d.tag_id]
            errs.append(d.center_px - center)
            corner_errs.append(d.corners_px - corners)
    return np.array(errs), np.array(corner_errs), ids


@pytest.mark.parametrize("backend", [
    AprilTagBackend("tag36h11"),
    AprilTagBackend("tag36h11", subpixel="edges"),
    AprilTagBackend("tag36h11", subpixel="template"),
    AprilTagBackend("tag36h11", **preset_options("apriltag")),
    ArucoBackend("tag36h11", refinement="edges"),
    ArucoBackend("tag36h11"),
], ids=["apriltag", "apriltag+edges", "apriltag+template", "apriltag-tuned", "aruco+edges",
        "aruco+template"])
def test_centres_are_within_hundredths_of_a_pixel_on_exact_images(backend, tilted_frames):
    errs, corner_errs, ids = centre_errors(backend, tilted_frames)
    assert all(i == [0, 1, 2] for i in ids)
    print(f"{backend}: centre RMS {rms(errs):.4f} px, corner RMS {rms(corner_errs):.4f} px")
    assert rms(errs) <= 0.03
    assert np.abs(errs).max() <= 0.1
    assert rms(corner_errs) <= 0.05


@pytest.mark.parametrize("subpixel", ["edges", "template"])
def test_subpixel_refinement_is_more_accurate_than_the_library_alone(subpixel, tilted_frames):
    plain, _, _ = centre_errors(AprilTagBackend("tag36h11"), tilted_frames)
    fitted, _, _ = centre_errors(AprilTagBackend("tag36h11", subpixel=subpixel), tilted_frames)
    assert rms(fitted) < rms(plain)


def test_template_alignment_stays_accurate_for_small_blurred_tags(rng):
    # Tags about 28 px across, blurred like a renderer's reconstruction filter, noisy.
    library, aligned = [], []
    for k in range(4):
        drawn, truth = tags_in_view("tag36h11", [0, 1, 2], rng, size_m=0.1)
        image = render_tags((480, 640), drawn, noise_sigma=2.0, seed=k, psf_sigma=0.7)
        library.append((image, truth))
    plain, _, _ = centre_errors(AprilTagBackend("tag36h11"), library)
    fitted, _, ids = centre_errors(AprilTagBackend("tag36h11", subpixel="template"), library)
    print(f"28 px tags: library {rms(plain):.4f} px, template {rms(fitted):.4f} px")
    assert rms(fitted) <= 0.03 and rms(fitted) < rms(plain)


def test_both_backends_agree_on_ids_and_centres(tilted_frames):
    for image, _ in tilted_frames:
        a = {d.tag_id: d for d in AprilTagBackend("tag36h11").detect(image)}
        b = {d.tag_id: d for d in ArucoBackend("tag36h11").detect(image)}
        assert sorted(a) == sorted(b)
        for i in a:
            assert np.linalg.norm(a[i].center_px - b[i].center_px) <= 0.2
            assert np.abs(a[i].corners_px - b[i].corners_px).max() <= 0.3  # same corner order


@pytest.mark.parametrize("family,ids", [("tag36h11", [0, 17, 586]), ("tag36h10", [3, 4, 5]),
                                        ("tag25h9", [1, 2, 3]), ("tag16h5", [4, 7, 9])])
@pytest.mark.parametrize("name", ["apriltag", "aruco"])
def test_each_family_decodes_with_corners_in_the_documented_order(family, ids, name, rng):
    drawn, truth = tags_in_view(family, ids, rng, tilt_rad=0.2, size_m=0.25)
    image = render_tags((480, 640), drawn, noise_sigma=0.5, seed=3)
    found = {d.tag_id: d for d in make_detector(name, family).detect(image)}
    assert set(ids) <= set(found)  # tag16h5 may add false decodes; ours must all be there
    for i in ids:
        center, corners = truth[i]
        assert np.linalg.norm(found[i].center_px - center) < 0.1
        # Row k is the image of corner CORNER_ORDER[k] of the upright tag.
        assert np.abs(found[i].corners_px - corners).max() < 0.3, CORNER_ORDER
        assert found[i].family == family


def test_pixel_convention_is_opencvs_centre_at_integer_coordinates():
    # A fronto-parallel tag whose centre projects exactly onto pixel (300, 200).
    K = np.array([[500.0, 0, 300.0], [0, 500.0, 200.0], [0, 0, 1]])
    cells = tag_cells("tag36h11", 5)
    origin, ex, ey = tag_cell_frame([0, 0, 0], [1, 0, 0], [0, 1, 0], 0.2, 8)
    H = plane_homography(K, np.eye(3), [0.0, 0.0, 1.3], origin, ex, ey)
    center, _ = tag_truth(H, 8)
    assert np.allclose(center, [300.0, 200.0])
    image = render_tags((400, 600), [(cells, H)], supersample=16, seed=0)
    for name in ("apriltag", "aruco"):
        (d,) = make_detector(name).detect(image)
        assert d.tag_id == 5
        assert np.linalg.norm(d.center_px - [300.0, 200.0]) < 0.02, name


def test_detections_carry_margin_and_hamming(tilted_frames):
    image, _ = tilted_frames[0]
    for name in ("apriltag", "aruco"):
        for d in make_detector(name).detect(image):
            assert d.hamming == 0
            assert d.decision_margin > 50
            assert d.center_px.shape == (2,) and d.corners_px.shape == (4, 2)


def test_a_blank_image_has_no_detections():
    image = np.full((480, 640), 128, np.uint8)
    assert AprilTagBackend().detect(image) == []
    assert ArucoBackend().detect(image) == []


def test_unknown_backend_family_or_option_is_a_clear_error():
    with pytest.raises(DetectError, match="backend 'nope' is unknown"):
        make_detector("nope")
    with pytest.raises(DetectError, match="tag family 'tag99h1'"):
        make_detector("apriltag", "tag99h1")
    with pytest.raises(DetectError, match="aruco backend"):
        make_detector("aruco", "tagStandard41h12")
    with pytest.raises(DetectError, match="decimate must be"):
        make_detector("apriltag", decimate=0.5)
    with pytest.raises(DetectError, match="bad option"):
        make_detector("aruco", decimate=2.0)
    with pytest.raises(DetectError, match="subpixel='template' needs a family"):
        make_detector("apriltag", "tagStandard41h12", subpixel="template")
    with pytest.raises(DetectError, match="subpixel must be one of"):
        make_detector("apriltag", subpixel="magic")


def test_template_alignment_that_fails_keeps_the_detectors_quad(tilted_frames):
    from detect.align import align_tag

    image, truth = tilted_frames[0]
    corners = truth[0][1]
    blank = np.full(image.shape, 128, np.float32)
    assert align_tag(blank, "tag36h11", 0, corners) is None
    fit = align_tag(image, "tag36h11", 0, corners + 0.4)
    assert fit is not None and np.linalg.norm(fit[1] - truth[0][0]) < 0.02
