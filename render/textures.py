"""Textures generated at run time: AprilTag images (no download) and the ground's pattern.

Tag images come from OpenCV's aruco dictionaries, which hold the same codes as libapriltag; in
OpenCV 5.1 ``generateImageMarker(DICT_APRILTAG_*)`` draws the marker rotated 180 deg relative to
libapriltag's own tag images (ids and centres agree, corners do not), so we rotate it back. The
result is the printed tag as libapriltag draws it: row 0 at the top, a white border of one cell.
"""

from __future__ import annotations

import functools

import numpy as np

from scenes.model import TAG_FAMILIES

from .errors import RenderError

_ARUCO_DICT = {
    "tag16h5": "DICT_APRILTAG_16h5",
    "tag25h9": "DICT_APRILTAG_25h9",
    "tag36h10": "DICT_APRILTAG_36h10",
    "tag36h11": "DICT_APRILTAG_36h11",
}


@functools.lru_cache(maxsize=64)
def tag_image(family: str, tag_id: int) -> np.ndarray:
    """The printed tag as a (cells, cells) uint8 image (0 black, 255 white), one pixel per cell,
    oriented as libapriltag's own tag images (upright: row 0 is the tag's top)."""
    import cv2

    if family not in _ARUCO_DICT:
        raise RenderError(f"tag family {family!r} cannot be generated; use one of "
                          f"{', '.join(_ARUCO_DICT)}")
    black, total = TAG_FAMILIES[family]
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, _ARUCO_DICT[family]))
    if not 0 <= tag_id < dictionary.bytesList.shape[0]:
        raise RenderError(f"tag id {tag_id} is not in {family} (ids 0.."
                          f"{dictionary.bytesList.shape[0] - 1})")
    marker = cv2.aruco.generateImageMarker(dictionary, int(tag_id), black, borderBits=1)
    marker = np.rot90(marker, 2)  # OpenCV's drawing is libapriltag's rotated by 180 deg
    pad = (total - black) // 2
    img = np.pad(marker, pad, constant_values=255)
    img.setflags(write=False)
    return img


def ground_texture(kind: str, albedo: tuple[float, float], cells: int, seed: int) -> np.ndarray:
    """The ground's albedo as a float32 (n, n) image in [0, 1].

    ``checker``: a checkerboard of ``cells`` x ``cells`` squares whose two shades vary a little
    from square to square; ``noise``: smooth random blotches; ``plain``: the mean albedo.
    """
    lo, hi = albedo
    rng = np.random.default_rng([seed, 7])
    if kind == "plain":
        return np.full((2, 2), 0.5 * (lo + hi), np.float32)
    if kind == "checker":
        ij = np.add.outer(np.arange(cells), np.arange(cells)) % 2
        base = np.where(ij == 0, lo, hi)
        jitter = rng.uniform(-0.15, 0.15, size=base.shape) * (hi - lo)
        return np.clip(base + jitter, 0, 1).astype(np.float32)
    if kind == "noise":
        import cv2

        n = max(64, 8 * cells)
        img = rng.uniform(size=(n, n)).astype(np.float32)
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=n / cells / 2)
        img = (img - img.min()) / max(img.max() - img.min(), 1e-6)
        return (lo + (hi - lo) * img).astype(np.float32)
    raise RenderError(f"background.ground = {kind!r}: use 'checker', 'noise' or 'plain'")
