"""Exact synthetic images of AprilTags, for testing and benchmarking detection without a renderer.

Each tag is a planar square imaged through a known homography. Every output pixel is the average
of ``supersample**2`` point samples of the exact tag pattern over the pixel's area (a box filter),
one sample jittered at random inside each of the S x S strata, so each pixel is an unbiased
estimate of the area-integral of the ideal projection (regular, unjittered samples would quantise
the coverage of an edge to 1/S and shift axis-aligned edges by up to 1/(2S) pixel), and the true
centre and corners are the homography images of the tag's centre and corners, known exactly.

Cell coordinates of a tag: x to the right, y down the tag as drawn upright in libapriltag's tag
images; the black square spans [0, m] x [0, m] with m = bits + 2 (m = 8 for tag36h11), cell (i, j)
covers [j, j + 1] x [i, i + 1], the centre is (m/2, m/2), and a white quiet zone one cell wide
surrounds the square. Pixels use OpenCV's convention (pixel centres at integers).
"""

from __future__ import annotations

import cv2
import numpy as np

from track.pose import look_at

from .errors import DetectError
from .families import ARUCO_DICTIONARIES, check_family


def tag_cells(family: str, tag_id: int) -> np.ndarray:
    """(m, m) bool array, True = white, of one tag in libapriltag's orientation.

    Built from OpenCV's marker image, rotated 180 degrees: OpenCV 5's AprilTag markers are
    rotated that way relative to libapriltag's own images.
    """
    check_family(family, tuple(ARUCO_DICTIONARIES), backend="synthetic")
    dictionary = cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARIES[family])
    m = dictionary.markerSize + 2
    if not 0 <= tag_id < len(dictionary.bytesList):
        raise DetectError(f"{family} has ids 0..{len(dictionary.bytesList) - 1}, got {tag_id}")
    marker = cv2.aruco.generateImageMarker(dictionary, int(tag_id), m, borderBits=1)
    return np.rot90(marker, 2) > 127


def plane_homography(K, R_cam_world, t_cam_world, origin_world, ex_world, ey_world) -> np.ndarray:
    """3x3 homography from plane coordinates (x, y) to pixels.

    The plane point (x, y) is ``origin_world + x * ex_world + y * ey_world``; the camera maps
    world X to ``K (R_cam_world X + t_cam_world)``.
    """
    K, R = np.asarray(K, float), np.asarray(R_cam_world, float)
    t = np.asarray(t_cam_world, float)
    cols = [R @ np.asarray(ex_world, float), R @ np.asarray(ey_world, float),
            R @ np.asarray(origin_world, float) + t]
    return K @ np.column_stack(cols)


def tag_cell_frame(center_world, right_world, down_world, size_m, cells_per_side):
    """(origin, ex, ey) in the world of a tag's cell coordinates (see the module docstring).

    ``right_world`` and ``down_world`` are orthogonal unit vectors along the tag's x and y;
    ``size_m`` is the side of the black square.
    """
    right, down = np.asarray(right_world, float), np.asarray(down_world, float)
    cell = size_m / cells_per_side
    origin = np.asarray(center_world, float) - 0.5 * size_m * (right + down)
    return origin, right * cell, down * cell


def render_tags(shape, tags, *, supersample: int = 8, background=128.0, black: float = 20.0,
                white: float = 230.0, noise_sigma: float = 0.0, seed=None,
                camera=None, psf_sigma: float = 0.0) -> np.ndarray:
    """Render tags onto a background; returns an (H, W) uint8 image.

    Parameters
    ----------
    shape : (H, W)
    tags : sequence of (cells, H_px_cells)
        ``cells`` from :func:`tag_cells`, ``H_px_cells`` the 3x3 homography from the tag's cell
        coordinates to pixels. Later tags are drawn over earlier ones.
    supersample : int
        Point samples per pixel side (box filter over the pixel's area).
    background : float or (H, W) array
        Intensities (0..255) behind the tags.
    noise_sigma : float
        Standard deviation of Gaussian noise added before rounding to 8 bits.
    psf_sigma : float
        Standard deviation (pixels) of a Gaussian blur after the box filter, like a renderer's
        reconstruction filter (Mitsuba's default is a Gaussian of 0.5 pixel).
    camera : detect.Camera, optional
        With lens distortion: the homographies map to the pinhole image (``camera.K``) and the
        image is the distorted one (each sample point is undistorted before the lookup).
    """
    from .bearings import distort_normalized, normalized_from_pixels

    distorted = camera is not None and camera.has_distortion
    h, w = shape
    img = np.broadcast_to(np.asarray(background, float), (h, w)).copy()
    S = int(supersample)
    rng = np.random.default_rng(seed)
    offsets = np.arange(S) / S - 0.5  # stratum starts; each sample is jittered inside its stratum
    for cells, H in tags:
        m = cells.shape[0]
        H = np.asarray(H, float)
        if distorted:  # the zone's outline, bent by the lens
            a = np.linspace(-1, m + 1, 24)
            ring = np.concatenate([np.column_stack([a, np.full_like(a, e)]) for e in (-1, m + 1)]
                                  + [np.column_stack([np.full_like(a, e), a]) for e in (-1, m + 1)])
            pin = cv2.perspectiveTransform(ring[None], H)[0]
            p = distort_normalized(np.column_stack([pin, np.ones(len(pin))])
                                   @ np.linalg.inv(camera.K).T[:, :2], camera)
        else:
            zone = np.array([[-1, -1], [m + 1, -1], [m + 1, m + 1], [-1, m + 1]], float)
            p = cv2.perspectiveTransform(zone[None], H)[0]
        x0, y0 = np.maximum(np.floor(p.min(0)).astype(int) - 1, 0)
        x1, y1 = np.minimum(np.ceil(p.max(0)).astype(int) + 2, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue
        xs = (np.arange(x0, x1)[:, None] + offsets).ravel()
        ys = (np.arange(y0, y1)[:, None] + offsets).ravel()
        X, Y = np.meshgrid(xs, ys)
        X = X + rng.uniform(0.0, 1.0 / S, X.shape)
        Y = Y + rng.uniform(0.0, 1.0 / S, Y.shape)
        if distorted:
            xy = normalized_from_pixels(np.column_stack([X.ravel(), Y.ravel()]), camera)
            pin = np.column_stack([xy, np.ones(len(xy))]) @ camera.K.T
            q = np.linalg.inv(H) @ pin.T
        else:
            q = np.linalg.inv(H) @ np.stack([X.ravel(), Y.ravel(), np.ones(X.size)])
        front = q[2] > 0
        qx, qy = q[0] / q[2], q[1] / q[2]
        in_zone = front & (qx >= -1) & (qx < m + 1) & (qy >= -1) & (qy < m + 1)
        in_tag = front & (qx >= 0) & (qx < m) & (qy >= 0) & (qy < m)
        value = np.full(qx.shape, white)
        ix = np.clip(np.floor(qx[in_tag]).astype(int), 0, m - 1)
        iy = np.clip(np.floor(qy[in_tag]).astype(int), 0, m - 1)
        value[in_tag] = np.where(cells[iy, ix], white, black)
        shape4 = (y1 - y0, S, x1 - x0, S)
        cover = in_zone.reshape(shape4).sum(axis=(1, 3))
        total = np.where(in_zone, value, 0.0).reshape(shape4).sum(axis=(1, 3))
        patch = img[y0:y1, x0:x1]
        patch[:] = (total + (S * S - cover) * patch) / (S * S)
    if psf_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), psf_sigma, borderType=cv2.BORDER_REPLICATE)
    if noise_sigma > 0:
        img += rng.normal(0.0, noise_sigma, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def corner_cells(m):
    """Cell coordinates of the black square's corners in :data:`detect.detection.CORNER_ORDER`."""
    return [[0, m], [m, m], [m, 0], [0, 0]]


def project_cells(H, points_cells) -> np.ndarray:
    """(N, 2) tag cell coordinates -> (N, 2) pixels through the homography H."""
    pts = np.asarray(points_cells, float).reshape(-1, 2)
    return cv2.perspectiveTransform(pts[None], np.asarray(H, float))[0]


def tag_truth(H, cells_per_side: int):
    """Exact (center_px (2,), corners_px (4, 2)) of a tag rendered through H.

    Corners in :data:`detect.detection.CORNER_ORDER` (bottom-left, bottom-right, top-right,
    top-left of the upright tag; cell y runs down the tag).
    """
    m = cells_per_side
    center = project_cells(H, [[m / 2, m / 2]])[0]
    corners = project_cells(H, corner_cells(m))
    return center, corners


# --- A synthetic dataset folder in the format ``p3p render`` writes -------------------------

def ground_tag_world(center_world, size_m, family="tag36h11"):
    """A tag lying face up on z = 0 with its top towards +y: (cells_per_side, origin, ex, ey, corners)."""
    m = tag_cells(family, 0).shape[0]
    right, down = np.array([1.0, 0, 0]), np.array([0, -1.0, 0])
    origin, ex, ey = tag_cell_frame(center_world, right, down, size_m, m)
    corners = np.array([origin + a * ex + b * ey for a, b in corner_cells(m)])
    return m, origin, ex, ey, corners


def write_synthetic_dataset(out_dir, *, n_frames: int = 4, width: int = 640, height: int = 480,
                            focal_px: float = 554.0, family: str = "tag36h11",
                            tag_ids=(0, 1, 2), tag_size_m: float = 0.15,
                            layout_radius_m: float = 0.4, camera_radius_m: float = 0.6,
                            camera_height_m: float = 1.3, noise_sigma: float = 1.0,
                            extra_tags=(), edit_image=None, supersample: int = 8, seed: int = 0,
                            distortion=None, orbit_deg: float = 360.0):
    """Write ``camera.json``, ``tags.json``, ``frames.jsonl`` and ``images/`` to ``out_dir``.

    Three control tags face up on z = 0 on a circle; the camera circles above, looking at their
    centroid. ``extra_tags``: ``(id, center_world)`` pairs of tags drawn but not named in
    ``tags.json`` (foreign, or a duplicate of a control id). ``edit_image(index, image, truth)``
    may alter each image before it is saved (e.g. cover a tag); ``truth`` is the frame's
    ``{"<id>": {"center_px", "corners_px", "visible"}}``. ``distortion``: OpenCV coefficients
    (k1, k2, p1, p2[, k3]) of a lens to image through. ``orbit_deg``: how far round the camera
    goes over the sequence. Returns the folder's Path.
    """
    import json
    from pathlib import Path

    out = Path(out_dir)
    (out / "images").mkdir(parents=True, exist_ok=True)
    from .bearings import distort_normalized
    from .camera import Camera

    K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1]])
    dist = None if distortion is None else {"model": "opencv",
                                            "coefficients": [float(x) for x in distortion]}
    camera = Camera.from_dict({"width": width, "height": height, "K": K.tolist(),
                               "distortion": dist})
    (out / "camera.json").write_text(json.dumps({
        "width": width, "height": height, "K": K.tolist(), "distortion": dist,
        "pixel_center": "integer"}, indent=2))

    def to_image(pin_px):  # pinhole pixels -> the camera's (distorted) pixels
        xy = (np.column_stack([pin_px, np.ones(len(pin_px))]) @ np.linalg.inv(K).T)[:, :2]
        return distort_normalized(xy, camera)
    angles = np.deg2rad([90.0, 210.0, 330.0]) + 0.3
    centers = np.column_stack([layout_radius_m * np.cos(angles),
                               layout_radius_m * np.sin(angles), np.zeros(3)])
    specs = []
    placed = []  # (tag_id, origin, ex, ey, m, named)
    for cp, (tag_id, c) in enumerate(zip(tag_ids, centers), 1):
        m, origin, ex, ey, corners = ground_tag_world(c, tag_size_m, family)
        specs.append({"id": int(tag_id), "family": family, "size": tag_size_m,
                      "control_point": cp, "center_world": c.tolist(),
                      "corners_world": corners.tolist()})
        placed.append((int(tag_id), origin, ex, ey, m, True))
    for tag_id, c in extra_tags:
        m, origin, ex, ey, _ = ground_tag_world(np.asarray(c, float), tag_size_m, family)
        placed.append((int(tag_id), origin, ex, ey, m, False))
    (out / "tags.json").write_text(json.dumps({"tags": specs}, indent=2))
    target = centers.mean(axis=0)
    lines = []
    for k in range(n_frames):
        a = np.deg2rad(orbit_deg) * k / max(n_frames, 1) + 0.2
        C = target + np.array([camera_radius_m * np.cos(a), camera_radius_m * np.sin(a),
                               camera_height_m])
        R_world_cam = look_at(C, target, up_world=(0.0, 1.0, 0.0)
                              if camera_radius_m == 0 else (0.0, 0.0, 1.0))
        R_cam_world = R_world_cam.T
        t_cam_world = -R_cam_world @ C
        drawn, truth = [], {}
        for tag_id, origin, ex, ey, m, named in placed:
            H = plane_homography(K, R_cam_world, t_cam_world, origin, ex, ey)
            drawn.append((tag_cells(family, tag_id), H))
            if named:
                center, corners = tag_truth(H, m)
                center, corners = to_image(center[None])[0], to_image(corners)
                inside = bool(np.all((corners >= -0.5) & (corners <= [width - 0.5, height - 0.5])))
                truth[str(tag_id)] = {"center_px": center.tolist(), "corners_px": corners.tolist(),
                                      "visible": inside}
        image = render_tags((height, width), drawn, supersample=supersample,
                            noise_sigma=noise_sigma, seed=seed + k, camera=camera)
        if edit_image is not None:
            image = edit_image(k, image, truth)
        name = f"images/{k:06d}.png"
        cv2.imwrite(str(out / name), image)
        lines.append(json.dumps({"index": k, "timestamp": k / 30.0,
                                 "R_world_cam": R_world_cam.tolist(), "C_world": C.tolist(),
                                 "tags": truth, "image": name}))
    (out / "frames.jsonl").write_text("\n".join(lines) + "\n")
    return out
