"""Missing, occluded, duplicated and foreign tags give a per-frame status, never an exception."""

import json

import cv2
import numpy as np
import pytest

from detect import TagDetection, classify_frame, detect_sequence, read_detections
from detect.synthetic import write_synthetic_dataset


def det(tag_id, u=100.0, v=100.0):
    corners = np.array([[u - 5, v - 5], [u + 5, v - 5], [u + 5, v + 5], [u - 5, v + 5]])
    return TagDetection(tag_id, "tag36h11", np.array([u, v]), corners, 100.0, 0)


def test_all_three_control_tags_make_a_usable_frame():
    f = classify_frame(3, "images/000003.png", [det(2), det(0), det(1)], (0, 1, 2))
    assert f.usable and f.missing_ids == [] and f.unexpected_ids == [] and f.duplicate_ids == []
    assert sorted(f.tags) == [0, 1, 2] and f.control_ids == (0, 1, 2)


def test_a_missing_tag_is_named_and_the_frame_is_not_usable():
    f = classify_frame(0, "a.png", [det(0), det(2)], (0, 1, 2))
    assert not f.usable and f.missing_ids == [1]
    assert f.bearings_cam(camera=None) is None


def test_a_foreign_tag_is_named_but_does_not_spoil_the_frame():
    f = classify_frame(0, "a.png", [det(0), det(1), det(2), det(42)], (0, 1, 2))
    assert f.usable and f.unexpected_ids == [42] and 42 in f.tags


def test_a_duplicated_control_tag_is_named_left_out_and_spoils_the_frame():
    f = classify_frame(0, "a.png", [det(0), det(1), det(1, 300.0), det(2)], (0, 1, 2))
    assert not f.usable and f.duplicate_ids == [1] and 1 not in f.tags
    assert f.missing_ids == []


def test_fewer_than_three_tags_and_an_empty_frame_are_not_usable():
    assert not classify_frame(0, "a.png", [], (0, 1, 2)).usable
    assert classify_frame(0, "a.png", [], (0, 1, 2)).missing_ids == [0, 1, 2]


def test_known_non_control_tags_are_missing_not_unexpected():
    f = classify_frame(0, "a.png", [det(0), det(1), det(2)], (0, 1, 2), known_ids=[0, 1, 2, 9])
    assert f.usable and f.missing_ids == [9] and f.unexpected_ids == []


def test_without_a_scene_three_distinct_tags_are_usable_in_id_order():
    f = classify_frame(0, "a.png", [det(9), det(4), det(6)], None)
    assert f.usable and f.control_ids == (4, 6, 9)
    assert not classify_frame(0, "a.png", [det(9), det(4)], None).usable
    assert not classify_frame(0, "a.png", [det(9), det(4), det(6), det(7)], None).usable


def cover_tag(tag_id, frames=None):
    """An edit_image callback painting the background over one tag (and its quiet zone)."""
    def edit(k, image, truth):
        if frames is None or k in frames:
            c = np.array(truth[str(tag_id)]["corners_px"])
            grown = c + 0.35 * (c - c.mean(axis=0))
            cv2.fillConvexPoly(image, np.round(grown).astype(np.int32), 128)
        return image
    return edit


def run(tmp_path, **kw):
    d = write_synthetic_dataset(tmp_path, n_frames=3, **kw)
    detect_sequence(d, progress=False)
    return read_detections(d)


def test_an_occluded_tag_is_missing_in_the_frames_where_it_is_covered(tmp_path):
    frames = run(tmp_path, edit_image=cover_tag(1, frames={1}))
    assert [f.usable for f in frames] == [True, False, True]
    assert frames[1].missing_ids == [1] and sorted(frames[1].tags) == [0, 2]


def test_a_duplicate_of_a_control_tag_in_the_image_is_reported(tmp_path):
    frames = run(tmp_path, extra_tags=[(0, (0.0, 0.0, 0.0))])
    for f in frames:
        assert f.duplicate_ids == [0] and not f.usable and f.unexpected_ids == []


def test_a_foreign_tag_in_the_image_is_reported(tmp_path):
    frames = run(tmp_path, extra_tags=[(42, (0.0, 0.0, 0.0))])
    for f in frames:
        assert f.unexpected_ids == [42] and f.usable and f.missing_ids == []


def test_every_line_has_exactly_the_documented_fields(tmp_path):
    d = write_synthetic_dataset(tmp_path, n_frames=2, edit_image=cover_tag(2))
    out = detect_sequence(d, progress=False)
    lines = [json.loads(s) for s in out.read_text().splitlines()]
    assert [x["index"] for x in lines] == [0, 1]
    for x in lines:
        assert set(x) == {"index", "image", "tags", "missing_ids", "unexpected_ids",
                          "duplicate_ids", "usable"}
        assert x["image"] == f"images/{x['index']:06d}.png"
        assert x["missing_ids"] == [2] and x["usable"] is False
        for key, tag in x["tags"].items():
            assert key in ("0", "1")
            assert set(tag) == {"center_px", "corners_px", "decision_margin", "hamming"}
            assert len(tag["center_px"]) == 2 and np.shape(tag["corners_px"]) == (4, 2)
            assert isinstance(tag["hamming"], int) and isinstance(tag["decision_margin"], float)
