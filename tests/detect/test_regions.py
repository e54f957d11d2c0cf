"""Searching around the previous frame's tags finds what a whole-frame search finds."""

import json

import numpy as np
import pytest

from detect import DetectError, detect_sequence, make_detector, read_detections, read_gray_image
from detect.roi import RoiDetector
from detect.synthetic import write_synthetic_dataset

from .test_frame_status import cover_tag


@pytest.fixture(scope="module")
def slow_orbit(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("orbit"), n_frames=5, orbit_deg=20,
                                   supersample=4)


def frames_of(d):
    return [json.loads(s) for s in (d / "frames.jsonl").read_text().splitlines()]


def test_regions_find_the_same_tags_as_whole_frames(slow_orbit):
    whole = make_detector("apriltag", subpixel="template")
    roi = RoiDetector([make_detector("apriltag", subpixel="template")], (0, 1, 2))
    for f in frames_of(slow_orbit):
        image = read_gray_image(slow_orbit / f["image"])
        a = {d.tag_id: d for d in whole.detect(image)}
        b = {d.tag_id: d for d in roi.detect(image)}
        assert sorted(a) == sorted(b) == [0, 1, 2]
        for i in a:
            assert np.linalg.norm(a[i].center_px - b[i].center_px) < 0.01
    assert roi.full_scans == 1 and roi.roi_scans == 4


def test_a_lost_tag_brings_back_whole_frame_scans(tmp_path):
    d = write_synthetic_dataset(tmp_path, n_frames=5, orbit_deg=20, supersample=4,
                                edit_image=cover_tag(1, frames={2}))
    roi = RoiDetector([make_detector("apriltag")], (0, 1, 2))
    seen = [sorted(x.tag_id for x in roi.detect(read_gray_image(d / f["image"])))
            for f in frames_of(d)]
    assert seen == [[0, 1, 2], [0, 1, 2], [0, 2], [0, 1, 2], [0, 1, 2]]
    # Frame 0 (first), 2 (tag 1 lost in its region, then not found in the whole frame either)
    # and 3 (after a frame with a tag missing) are whole-frame scans.
    assert roi.full_scans == 3 and roi.roi_scans == 2


def test_whole_frame_scans_come_at_least_every_full_every_frames(slow_orbit):
    roi = RoiDetector([make_detector("apriltag")], (0, 1, 2), full_every=2)
    for f in frames_of(slow_orbit):
        roi.detect(read_gray_image(slow_orbit / f["image"]))
    assert roi.full_scans == 3 and roi.roi_scans == 2
    with pytest.raises(DetectError, match="full_every"):
        RoiDetector([], (0, 1, 2), full_every=0)


def test_detect_sequence_with_regions_writes_the_same_statuses(slow_orbit, tmp_path):
    a = detect_sequence(slow_orbit, progress=False, output=tmp_path / "whole.jsonl")
    b = detect_sequence(slow_orbit, progress=False, regions=True, output=tmp_path / "roi.jsonl")
    for x, y in zip(read_detections(slow_orbit, a), read_detections(slow_orbit, b)):
        assert x.to_json().keys() == y.to_json().keys()
        assert (x.usable, x.missing_ids, sorted(x.tags)) == (y.usable, y.missing_ids,
                                                           sorted(y.tags))
