"""Camera paths near the danger cylinder, in the layout frame's cylindrical coordinates.

Every generator returns camera positions as an (N, 3) array of layout-frame Cartesian coordinates
(x, y, h) in units of the cylinder radius R (see :mod:`scenes.model`), sampled so that
consecutive positions are at most ``speed_R`` apart. The cylinder is x^2 + y^2 = 1.
"""

from __future__ import annotations

import math

import numpy as np


#: The most frames a scene may have (a path sampled finer is a mistake, not a study: it would
#: take hours to build and days to render).
MAX_FRAMES = 100_000


class TooManyFrames(ValueError):
    """A path that would be sampled into more than :data:`MAX_FRAMES` positions."""

    def __init__(self, frames: float):
        super().__init__(f"{frames:.3g} frames")
        self.frames = frames


def _count(length_R: float, speed_R: float) -> int:
    n = length_R / speed_R
    if not n < MAX_FRAMES:  # also a NaN or infinite count
        raise TooManyFrames(n)
    return max(2, int(math.ceil(n - 1e-9)) + 1)


def _cyl(rho, theta, h) -> np.ndarray:
    rho, theta, h = np.broadcast_arrays(np.asarray(rho, float), np.asarray(theta, float),
                                        np.asarray(h, float))
    return np.stack([rho * np.cos(theta), rho * np.sin(theta), h], axis=-1)


def line(start, end, speed_R: float) -> np.ndarray:
    """Straight line from ``start`` to ``end`` (layout Cartesian, units of R)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    n = _count(float(np.linalg.norm(end - start)), speed_R)
    s = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - s) * start + s * end


def radial(theta_deg: float, height_R: float, rho_from_R: float, rho_to_R: float, back: bool,
           speed_R: float) -> np.ndarray:
    """A radial crossing at constant height: rho from ``rho_from_R`` to ``rho_to_R`` (and back)."""
    th = math.radians(theta_deg)
    out = line(_cyl(rho_from_R, th, height_R), _cyl(rho_to_R, th, height_R), speed_R)
    return np.concatenate([out, out[-2::-1]]) if back else out


def graze(theta_deg: float, height_R: float, offset_R: float, half_length_R: float,
          speed_R: float) -> np.ndarray:
    """A straight pass tangent to the cylinder (closest approach 1 + ``offset_R`` at theta)."""
    th = math.radians(theta_deg)
    u = np.array([math.cos(th), math.sin(th), 0.0])
    w = np.array([-math.sin(th), math.cos(th), 0.0])
    mid = (1.0 + offset_R) * u + np.array([0.0, 0.0, height_R])
    return line(mid - half_length_R * w, mid + half_length_R * w, speed_R)


def helix(rho_R: float, theta_from_deg: float, theta_to_deg: float, height_from_R: float,
          height_to_R: float, speed_R: float) -> np.ndarray:
    """A helix at constant rho (an orbit when the two heights agree)."""
    t0, t1 = math.radians(theta_from_deg), math.radians(theta_to_deg)
    length = math.hypot(rho_R * (t1 - t0), height_to_R - height_from_R)
    n = _count(length, speed_R)
    s = np.linspace(0.0, 1.0, n)
    return _cyl(rho_R, t0 + s * (t1 - t0), height_from_R + s * (height_to_R - height_from_R))


def random_near_cylinder(rng: np.random.Generator, frames: int, theta_deg: float,
                         band_R: float, move_R: float, height_min_R: float, height_max_R: float,
                         start_height_R: float | None = None) -> np.ndarray:
    """Rieck's section 5.3 as a walk: positions within ``band_R`` of the cylinder, heights in
    [``height_min_R``, ``height_max_R``], each move a random step of length at most ``move_R``.
    """
    th = math.radians(theta_deg)
    h0 = 0.5 * (height_min_R + height_max_R) if start_height_R is None else start_height_R
    p = _cyl(1.0, th, h0)
    out = [p]
    for _ in range(frames - 1):
        for _try in range(200):
            d = rng.normal(size=3)
            d *= move_R * rng.uniform() ** (1.0 / 3.0) / np.linalg.norm(d)
            q = p + d
            rho = math.hypot(q[0], q[1])
            if abs(rho - 1.0) <= band_R and height_min_R <= q[2] <= height_max_R:
                p = q
                break
        out.append(p)
    return np.array(out)
