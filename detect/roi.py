"""Detection in regions of interest around where the tags were in the previous frame.

In an image sequence the control tags move little from frame to frame, so most of each frame
need not be searched: :class:`RoiDetector` runs the detector on crops around the previous
frame's quads (grown by a margin for the motion) and scans the whole frame only when it must:
on the first frame, whenever a control tag was not found in its region (lost, occluded, moved
too far), and every ``full_every`` frames so that foreign or duplicated tags elsewhere in the
image are still reported. Results are the same detections, in full-frame pixel coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from .detection import TagDetection
from .errors import DetectError


class RoiDetector:
    """Wraps detectors (one per family) with region-of-interest tracking.

    Parameters
    ----------
    detectors : sequence
        Objects with ``.detect(image) -> list[TagDetection]``.
    control_ids : sequence of int, or None
        The tags to follow; None follows whatever the last full scan found.
    full_every : int
        Scan the whole frame at least this often (frames).
    margin : float
        Growth of each region on every side, as a fraction of the tag's size in the image...
    margin_px : float
        ... plus this many pixels.
    """

    def __init__(self, detectors: Sequence, control_ids: Sequence[int] | None = None, *,
                 full_every: int = 30, margin: float = 0.6, margin_px: float = 12.0):
        if not (isinstance(full_every, int) and full_every >= 1):
            raise DetectError(f"full_every must be an integer >= 1 (frames), got {full_every!r}")
        if margin < 0 or margin_px < 0:
            raise DetectError(f"margins must be >= 0, got margin={margin}, margin_px={margin_px}")
        self.detectors = list(detectors)
        self.control_ids = None if control_ids is None else [int(i) for i in control_ids]
        self.full_every, self.margin, self.margin_px = full_every, margin, margin_px
        self._previous: dict[int, np.ndarray] | None = None
        self._since_full = 0
        #: How many frames were scanned whole, and in regions only.
        self.full_scans = 0
        self.roi_scans = 0

    def detect(self, image: np.ndarray) -> list[TagDetection]:
        found = None
        if self._previous and self._since_full < self.full_every - 1:
            found = self._detect_in_regions(image)
        if found is None:
            found = [d for det in self.detectors for d in det.detect(image)]
            self.full_scans += 1
            self._since_full = 0
        else:
            self.roi_scans += 1
            self._since_full += 1
        follow = self.control_ids if self.control_ids is not None else sorted(
            {d.tag_id for d in found})
        counts = {}
        for d in found:
            counts[d.tag_id] = counts.get(d.tag_id, 0) + 1
        self._previous = {d.tag_id: d.corners_px for d in found
                          if d.tag_id in follow and counts[d.tag_id] == 1}
        if self.control_ids is not None and len(self._previous) < len(self.control_ids):
            self._previous = None  # a control tag is missing: scan the next frame whole
        return found

    def _detect_in_regions(self, image):
        h, w = image.shape
        found: list[TagDetection] = []
        for tag_id, corners in self._previous.items():
            size = float(np.ptp(corners, axis=0).max())
            grow = self.margin * size + self.margin_px
            x0, y0 = np.maximum(np.floor(corners.min(axis=0) - grow).astype(int), 0)
            x1, y1 = np.minimum(np.ceil(corners.max(axis=0) + grow).astype(int) + 1, [w, h])
            if x1 - x0 < 16 or y1 - y0 < 16:
                return None
            crop = image[y0:y1, x0:x1]
            offset = np.array([x0, y0], float)
            seen = [replace(d, center_px=d.center_px + offset, corners_px=d.corners_px + offset)
                    for det in self.detectors for d in det.detect(crop)]
            if not any(d.tag_id == tag_id for d in seen):
                return None  # lost in its region: the caller scans the whole frame
            found.extend(seen)
        return _merge_overlaps(found)


def _merge_overlaps(found: list[TagDetection], tol_px: float = 1.0) -> list[TagDetection]:
    """One detection per tag seen in several overlapping regions (same id, same place)."""
    kept: list[TagDetection] = []
    for d in found:
        if any(k.tag_id == d.tag_id and np.linalg.norm(k.center_px - d.center_px) < tol_px
               for k in kept):
            continue
        kept.append(d)
    return kept
