"""Section 5.3's trials (Rieck): positions uniform in volume near the danger cylinder, in the
canonical frame of :class:`track.cylinder.DangerCylinder` (radius 1, units of R), as (n, 3)
arrays; their world positions and exact bearings."""

from __future__ import annotations

import math

import numpy as np

from track import DangerCylinder

from ..errors import EvalError
from .config import BAND, GRUNERT_MOVE, HEIGHTS, MOVE
from .readings import MOVES, Reading


def check_arguments(trials, seed):
    """Raise an :class:`EvalError` unless trials >= 1 and seed >= 0 are integers."""
    if not (isinstance(trials, (int, np.integer)) and not isinstance(trials, bool)
            and trials >= 1):
        raise EvalError(f"trials must be a positive integer, got {trials!r}")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        raise EvalError(f"seed must be a non-negative integer, got {seed!r}")


def cylinder_distance(P_can) -> np.ndarray:
    """Signed distance d = sqrt(x^2 + y^2) - 1 of canonical points (..., 3) to the cylinder."""
    P = np.asarray(P_can, dtype=float)
    return np.hypot(P[..., 0], P[..., 1]) - 1.0


def _from_cylindrical(rho, phi, h):
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), h], axis=-1)


def sample_band(rng: np.random.Generator, n: int, band: float = BAND,
                heights=HEIGHTS) -> np.ndarray:
    """(n, 3) canonical points uniform in volume with |d| <= band and height in ``heights``.

    In (rho^2, phi, h) the volume element is uniform (dV = d(rho^2)/2 dphi dh).
    """
    phi = rng.uniform(-math.pi, math.pi, n)
    rho = np.sqrt(rng.uniform((1.0 - band) ** 2, (1.0 + band) ** 2, n))
    h = rng.uniform(heights[0], heights[1], n)
    return _from_cylindrical(rho, phi, h)


def sample_near(rng: np.random.Generator, centre_can, move: float, distance=(0.0, BAND),
                heights=HEIGHTS, max_rounds: int = 200) -> np.ndarray:
    """Per row of ``centre_can`` (n, 3), a point uniform in volume in the region

        |p - centre| <= move,  distance[0] <= |d(p)| <= distance[1],  height in ``heights``,

    by rejection from a box in (rho^2, phi, h) around the centre, less the radii nearer the
    cylinder than distance[0] (uniform in volume there too).
    """
    C = np.asarray(centre_can, dtype=float)
    d_lo, d_hi = distance
    rho0, phi0, h0 = np.hypot(C[:, 0], C[:, 1]), np.arctan2(C[:, 1], C[:, 0]), C[:, 2]
    rho_min = 1.0 - d_hi
    # Two points at radii >= rho_min, an angle a apart, are >= 2 rho_min sin(a/2) apart.
    half = math.pi if move >= 2.0 * rho_min else 2.0 * math.asin(move / (2.0 * rho_min))
    # rho^2 uniform on [lo2, in2] + [out2, hi2]: the radii within reach, less the inner band.
    lo2 = np.maximum(1.0 - d_hi, rho0 - move) ** 2
    hi2 = np.minimum(1.0 + d_hi, rho0 + move) ** 2
    in2 = np.minimum((1.0 - d_lo) ** 2, hi2)
    out2 = np.maximum((1.0 + d_lo) ** 2, lo2)
    len_in = np.maximum(in2 - lo2, 0.0)
    len_all = len_in + np.maximum(hi2 - out2, 0.0)
    h_lo = np.maximum(heights[0], h0 - move)
    h_hi = np.minimum(heights[1], h0 + move)
    out = np.empty_like(C)
    todo = np.arange(len(C))
    for _ in range(max_rounds):
        if not todo.size:
            return out
        n = todo.size
        u = rng.uniform(0.0, 1.0, n) * len_all[todo]
        rho2 = np.where(u < len_in[todo], lo2[todo] + u, out2[todo] + (u - len_in[todo]))
        rho = np.sqrt(rho2)
        phi = phi0[todo] + rng.uniform(-half, half, n)
        h = rng.uniform(h_lo[todo], h_hi[todo], n)
        x, y = rho * np.cos(phi), rho * np.sin(phi)
        c = C[todo]
        ok = (x - c[:, 0]) ** 2 + (y - c[:, 1]) ** 2 + (h - c[:, 2]) ** 2 <= move * move
        out[todo[ok]] = np.stack([x[ok], y[ok], h[ok]], axis=1)
        todo = todo[~ok]
    raise EvalError(f"could not place {todo.size} cameras within {move} of their previous "
                    f"positions and {d_lo}-{d_hi} from the cylinder; the region is too small")


def _in_region(P, band, heights):
    h = P[:, 2]
    return (np.abs(cylinder_distance(P)) <= band) & (h >= heights[0]) & (h <= heights[1])


def sample_moves(rng, P0, move, shape="ball", heights=HEIGHTS, max_rounds=400):
    """Per previous estimate (n, 3), a camera within ``move`` of it, |d| <= BAND, heights in
    ``heights``: uniform in the ball ("ball", :func:`sample_near`), on its sphere ("sphere") or
    per coordinate in the cube ("cube")."""
    if shape == "ball":
        return sample_near(rng, P0, move, heights=heights)
    out = np.empty_like(P0)
    todo = np.arange(len(P0))
    for _ in range(max_rounds):
        if not todo.size:
            return out
        if shape == "sphere":
            u = rng.normal(size=(todo.size, 3))
            step = move * u / np.linalg.norm(u, axis=1)[:, None]
        elif shape == "cube":
            step = rng.uniform(-move, move, (todo.size, 3))
        else:
            raise EvalError(f"move must be one of {', '.join(MOVES)}; got {shape!r}")
        C = P0[todo] + step
        ok = _in_region(C, BAND, heights)
        out[todo[ok]] = C[ok]
        todo = todo[~ok]
    raise EvalError(f"could not place {todo.size} cameras {shape}-wise within {move} of their "
                    "previous positions")


def sample_trials(rng, n, move, reading: Reading = Reading(), max_rounds=400):
    """Previous estimates and cameras (each (n, 3) canonical) as the reading samples them.

    The default reading draws exactly as :func:`simulate` does (same generator calls)."""
    lim = HEIGHTS if reading.heights == "both" else (-math.inf, math.inf)
    band = reading.previous_band
    if reading.move != "pairs":
        P0 = sample_band(rng, n, band=band)
        return P0, sample_moves(rng, P0, move, reading.move, heights=lim)
    P0, C1 = np.empty((n, 3)), np.empty((n, 3))
    todo = np.arange(n)
    for _ in range(max_rounds):
        if not todo.size:
            return P0, C1
        p = sample_band(rng, todo.size, band=band)
        c = p + rng.uniform(-move, move, (todo.size, 3))  # same volume for every p: pairs uniform
        ok = (np.sum((c - p) ** 2, axis=1) <= move * move) & _in_region(c, BAND, lim)
        P0[todo[ok]], C1[todo[ok]] = p[ok], c[ok]
        todo = todo[~ok]
    raise EvalError(f"could not draw {todo.size} pairs within {move} of each other")


def generators(seed):
    """The run's three generators from one seed: section 5.3's trials, Figure 9's moves away
    from the cylinder, the Grunert comparison's trials."""
    return tuple(np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(3))


def draw_trials(seed, n, reading: Reading):
    """The trials of section 5.3 and of the Grunert comparison as the reading samples them,
    from the same generators as :func:`simulate`: (P0, C1, G0, G1), canonical (n, 3) each."""
    rng_main, _, rng_grunert = generators(seed)
    P0, C1 = sample_trials(rng_main, n, MOVE, reading)
    G0, G1 = sample_trials(rng_grunert, n, GRUNERT_MOVE, reading)
    return P0, C1, G0, G1


def canonical_to_world(cylinder: DangerCylinder, X_can) -> np.ndarray:
    """:meth:`track.cylinder.DangerCylinder.to_world` for (N, 3) points, written per component.

    Same result without ``X @ R``: on (N, 3) that goes to a multithreaded BLAS whose idle
    threads keep spinning after the call and slow what follows.
    """
    X = np.asarray(X_can, dtype=float)
    A = cylinder.radius * cylinder.R_can_world
    out = np.empty_like(X)
    for i in range(3):
        out[:, i] = (cylinder.center_world[i] + X[:, 0] * A[0, i] + X[:, 1] * A[1, i]
                     + X[:, 2] * A[2, i])
    return out


def exact_bearings(points_world, C_world) -> np.ndarray:
    """(N, 3, 3) unit bearings of the control points from cameras at C_world (N, 3), with the
    identity orientation (camera axes = world axes: the cosines do not depend on it)."""
    P = np.asarray(points_world, dtype=float)
    C = np.asarray(C_world, dtype=float)
    cx, cy, cz = C[:, 0], C[:, 1], C[:, 2]
    out = np.empty((len(C), 3, 3))
    for j in range(3):  # per component: much faster than reducing a length-3 axis
        vx, vy, vz = P[j, 0] - cx, P[j, 1] - cy, P[j, 2] - cz
        inv = 1.0 / np.sqrt(vx * vx + vy * vy + vz * vz)
        out[:, j, 0], out[:, j, 1], out[:, j, 2] = vx * inv, vy * inv, vz * inv
    return out

