"""Bad images, files and folders give one DetectError saying what is wrong and what is right."""

import json
import shutil

import cv2
import numpy as np
import pytest

from detect import (Camera, DetectError, check_gray_image, detect_sequence, make_detector,
                    read_dataset, read_detections, read_gray_image)


@pytest.mark.parametrize("image,message", [
    (np.zeros((0, 0), np.uint8), "empty or too small"),
    (np.zeros((480, 640), np.float32), "dtype uint8.*scale to 0..255"),
    (np.zeros((480, 640), np.uint16), "dtype uint8.*16-bit"),
    (np.zeros((480, 640, 3), np.uint8), "colour image.*cvtColor"),
    (np.zeros((480, 640, 2), np.uint8), "2-D grayscale"),
    (np.zeros(640, np.uint8), "2-D grayscale"),
    ([[0, 1], [2, 3]], "numpy array"),
])
@pytest.mark.parametrize("backend", ["apriltag", "aruco"])
def test_images_the_detectors_cannot_take_are_rejected(image, message, backend):
    with pytest.raises(DetectError, match=message):
        make_detector(backend).detect(image)


def test_a_good_image_passes_unchanged():
    image = np.zeros((48, 64), np.uint8)
    assert check_gray_image(image) is image or np.array_equal(check_gray_image(image), image)


def test_unreadable_image_files_are_named(tmp_path):
    with pytest.raises(DetectError, match="does not exist"):
        read_gray_image(tmp_path / "nope.png")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(DetectError, match="could not be decoded"):
        read_gray_image(tmp_path / "empty.png")
    (tmp_path / "junk.png").write_bytes(b"this is not a png" * 10)
    with pytest.raises(DetectError, match="junk.png could not be decoded"):
        read_gray_image(tmp_path / "junk.png")


def test_colour_and_16_bit_files_are_read_as_8_bit_gray(tmp_path):
    gray = np.tile(np.arange(0, 256, 4, dtype=np.uint8), (32, 1))
    cv2.imwrite(str(tmp_path / "c.png"), cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    cv2.imwrite(str(tmp_path / "w.png"), gray.astype(np.uint16) * 257)
    assert np.array_equal(read_gray_image(tmp_path / "c.png"), gray)
    assert np.array_equal(read_gray_image(tmp_path / "w.png"), gray)


def write_camera(path, **fields):
    obj = {"width": 640, "height": 480, "K": [[554, 0, 319.5], [0, 554, 239.5], [0, 0, 1]],
           "distortion": None, "pixel_center": "integer"}
    obj.update(fields)
    obj = {k: v for k, v in obj.items() if v is not ...}
    path.write_text(json.dumps(obj))
    return path


def test_a_missing_camera_json_says_what_it_should_hold(tmp_path):
    with pytest.raises(DetectError, match=r"camera.json does not exist.*intrinsics.*\"K\""):
        Camera.from_json(tmp_path / "camera.json")
    (tmp_path / "images").mkdir()
    with pytest.raises(DetectError, match="camera.json does not exist"):
        detect_sequence(tmp_path, progress=False)


@pytest.mark.parametrize("fields,message", [
    ({"K": ...}, r"camera.json: K: is missing: \[\[fx, s, cx\]"),
    ({"K": [[1, 0], [0, 1]]}, r"K: = \[\[1, 0\], \[0, 1\]\] is not a 3 x 3 list of finite numbers"),
    ({"K": [[-5, 0, 1], [0, 5, 1], [0, 0, 1]]}, "positive fx, fy"),
    ({"width": 0}, "width: = 0 is impossible: must be > 0"),
    ({"pixel_center": "corner"}, """pixel_center 'corner' is unknown; use one of "integer" """
                                 r"\(OpenCV: pixel centres at i\), \"half\""),
    ({"distortion": {"model": "division", "coefficients": [0.1]}}, "model 'division' is unknown"),
    ({"distortion": {"model": "opencv", "coefficients": [0.1, 0.2, 0.3]}}, "4, 5, 8, 12 or 14"),
    ({"distortion": {"model": "opencv"}}, "gives no coefficients"),
])
def test_bad_camera_fields_are_named(tmp_path, fields, message):
    path = write_camera(tmp_path / "camera.json", **fields)
    with pytest.raises(DetectError, match=message):
        Camera.from_json(path)


def test_camera_json_variants_are_understood(tmp_path):
    half = Camera.from_json(write_camera(tmp_path / "camera.json", pixel_center="half",
                                         K=[[554, 0, 320], [0, 554, 240], [0, 0, 1]]))
    assert np.allclose(half.K[:2, 2], [319.5, 239.5])
    named = Camera.from_json(write_camera(tmp_path / "camera.json",
                                          distortion={"k1": -0.1, "k2": 0.01, "p1": 0.001}))
    assert named.distortion_model == "opencv"
    assert np.allclose(named.distortion_coeffs, [-0.1, 0.01, 0.001, 0.0])
    zero = Camera.from_json(write_camera(tmp_path / "camera.json",
                                         distortion={"model": "opencv",
                                                     "coefficients": [0, 0, 0, 0, 0]}))
    assert not zero.has_distortion
    (tmp_path / "camera.json").write_text("{not json")
    with pytest.raises(DetectError, match="not readable JSON"):
        Camera.from_json(tmp_path / "camera.json")


def test_bad_dataset_folders_are_clear_errors(tmp_path, dataset_dir):
    with pytest.raises(DetectError, match="does not exist"):
        read_dataset(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    write_camera(empty / "camera.json")
    with pytest.raises(DetectError, match="no images in"):
        read_dataset(empty)
    bad_tags = tmp_path / "bad_tags"
    shutil.copytree(dataset_dir, bad_tags)
    (bad_tags / "tags.json").write_text(json.dumps({"tags": [{"id": 0, "control_point": 1},
                                                             {"id": 1, "control_point": 1},
                                                             {"id": 2, "control_point": 3}]}))
    with pytest.raises(DetectError, match="control_point values must be 1, 2 and 3"):
        read_dataset(bad_tags)


def test_an_unreadable_or_wrong_sized_frame_is_lost_with_its_reason_and_the_run_goes_on(
        tmp_path, dataset_dir):
    broken = tmp_path / "broken"
    shutil.copytree(dataset_dir, broken)
    (broken / "detections.jsonl").unlink(missing_ok=True)
    (broken / "images" / "000002.png").write_bytes(b"\x89PNG truncated")
    cv2.imwrite(str(broken / "images" / "000003.png"), np.zeros((240, 320), np.uint8))
    out = detect_sequence(broken, progress=False)
    frames = read_detections(broken, out)
    by_index = {f.index: f for f in frames}
    assert "000002.png could not be decoded" in by_index[2].reason
    assert "is 320x240 but camera.json says 640x480" in by_index[3].reason
    for i in (2, 3):
        assert not by_index[i].usable and not by_index[i].tags
    others = [f for f in frames if f.index not in (2, 3)]
    assert others and all(f.usable and f.reason is None for f in others)


def test_a_folder_whose_images_all_fail_is_an_error_and_leaves_no_output(tmp_path, dataset_dir):
    broken = tmp_path / "broken"
    shutil.copytree(dataset_dir, broken)
    (broken / "detections.jsonl").unlink(missing_ok=True)
    for png in (broken / "images").glob("*.png"):
        png.write_bytes(b"\x89PNG truncated")
    with pytest.raises(DetectError, match="no frame's image could be read: .*could not be decoded"):
        detect_sequence(broken, progress=False)
    assert not (broken / "detections.jsonl").exists()
    assert not (broken / "detections.jsonl.tmp").exists()
