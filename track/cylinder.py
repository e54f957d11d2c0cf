"""The danger cylinder and the canonical frame in which Rieck's formulas hold.

Rieck (section 2.2) places the control points on the unit circle in the plane z = 0; the danger
cylinder is then x^2 + y^2 = 1. Section 5.1 further rotates the frame about z so that
t1 + t2 + t3 = 0, where t_j = tan(phi_j / 2) and phi_j is the polar angle of P_j. This module
computes that frame for any three non-collinear points in any plane and maps between it and the
world frame exactly (a rigid motion plus the scale 1 / R).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .conventions import check_control_points
from .errors import TrackError


@dataclass(frozen=True)
class CanonicalPoints:
    """Control-point constants in the canonical frame (radius 1, t1 + t2 + t3 = 0), as floats.

    ``x_j, y_j`` are the points' coordinates, ``t_j = tan(phi_j / 2)``, ``D_j = d_j^2`` the
    squared distance between the two points other than P_j, ``t_pi = t1 t2 t3`` and
    ``t_sigma = t1^2 + t2^2 + t3^2`` (Appendix A).
    """

    x1: float
    x2: float
    x3: float
    y1: float
    y2: float
    y3: float
    t1: float
    t2: float
    t3: float
    D1: float
    D2: float
    D3: float
    t_pi: float
    t_sigma: float
    iota: float  # (x1 - x3)(y2 - y3) - (x2 - x3)(y1 - y3): the determinant of system (2)'s x, y

    @property
    def xy(self) -> np.ndarray:
        return np.array([[self.x1, self.y1], [self.x2, self.y2], [self.x3, self.y3]])

    @property
    def t(self) -> np.ndarray:
        return np.array([self.t1, self.t2, self.t3])


def circumcircle(points_world) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre (3,), radius and unit normal (3,) of the circle through three points."""
    P = check_control_points(points_world)
    a = P[0] - P[2]
    b = P[1] - P[2]
    n = np.cross(a, b)
    nn = float(n @ n)
    centre = P[2] + np.cross((a @ a) * b - (b @ b) * a, n) / (2.0 * nn)
    radius = float(np.linalg.norm(P - centre, axis=1).mean())
    return centre, radius, n / math.sqrt(nn)


def _t_sum(gamma: np.ndarray, half_phi: np.ndarray) -> np.ndarray:
    """sum_j tan(phi_j / 2 - gamma) with denominators cleared (a trigonometric cubic in gamma)."""
    A = half_phi[None, :] - np.asarray(gamma)[:, None]
    s, c = np.sin(A), np.cos(A)
    return s[:, 0] * c[:, 1] * c[:, 2] + c[:, 0] * s[:, 1] * c[:, 2] + c[:, 0] * c[:, 1] * s[:, 2]


def _rotation_for_zero_t_sum(phi: np.ndarray, t_hint=None) -> float:
    """The angle alpha of section 5.1: rotating by alpha about z makes t1 + t2 + t3 = 0.

    In u = tan(alpha / 2) the condition is the paper's cubic
    sum_j (t_j - u) prod_{k != j} (1 + t_k u) = 0. We solve the same equation in the angle
    gamma = alpha / 2 (period pi), which has no trouble with points at phi = pi, and among its
    real roots take the one whose t_j are smallest (best conditioned formulas), or, with
    ``t_hint``, the one whose (t1, t2, t3) are nearest it.
    """
    half = phi / 2.0
    grid = np.linspace(0.0, math.pi, 721)
    val = _t_sum(grid, half)
    roots = []
    for i in np.nonzero(np.sign(val[:-1]) * np.sign(val[1:]) <= 0)[0]:
        lo, hi = grid[i], grid[i + 1]
        flo = val[i]
        for _ in range(80):  # bisection to machine precision
            mid = 0.5 * (lo + hi)
            fm = _t_sum(np.array([mid]), half)[0]
            if (fm <= 0) == (flo <= 0):
                lo, flo = mid, fm
            else:
                hi = mid
        roots.append(0.5 * (lo + hi))
    if not roots:  # a real cubic always has a real root; this only guards against round-off
        raise TrackError("could not find the rotation that gives t1 + t2 + t3 = 0")
    if t_hint is None:
        best = min(roots, key=lambda g: np.max(np.abs(np.tan(half - g))))
    else:
        hint = np.asarray(t_hint, dtype=float)
        best = min(roots, key=lambda g: float(np.sum((np.tan(half - g) - hint) ** 2)))
    return 2.0 * best


class DangerCylinder:
    """The cylinder through three control points, perpendicular to their plane.

    Parameters
    ----------
    points_world : (3, 3) array
        Rows P1, P2, P3 in world coordinates; any three non-collinear points in any plane.
    t_hint : optional (t1, t2, t3). The condition t1 + t2 + t3 = 0 has up to three solutions
        (rotations about z); by default the best conditioned one (smallest |t_j|) is used. Off
        the cylinder the closed-form lock point depends on this choice, so to reproduce a
        particular frame, such as the paper's t = (4.3, -4.0, -0.3), pass it here.

    Attributes
    ----------
    center_world : (3,) circumcentre of the control points.
    radius : circumradius R, in world units (the unit of CLOSE and COSTOL's frame is R).
    axis_world : (3,) unit normal of the control points' plane, (P2 - P1) x (P3 - P1) direction;
        the canonical frame's +z.
    R_can_world : (3, 3) rotation from world to canonical axes.
    canonical : :class:`CanonicalPoints`, the paper's constants.
    """

    def __init__(self, points_world, t_hint=None):
        P = check_control_points(points_world)
        self.points_world = P
        self.center_world, self.radius, self.axis_world = circumcircle(P)
        e_z = self.axis_world
        e_x0 = (P[0] - self.center_world) / self.radius
        e_x0 -= (e_x0 @ e_z) * e_z
        e_x0 /= np.linalg.norm(e_x0)
        e_y0 = np.cross(e_z, e_x0)
        q = (P - self.center_world) / self.radius
        phi0 = np.arctan2(q @ e_y0, q @ e_x0)
        alpha = _rotation_for_zero_t_sum(phi0, t_hint)
        ca, sa = math.cos(alpha), math.sin(alpha)
        e_x = ca * e_x0 + sa * e_y0
        e_y = np.cross(e_z, e_x)
        self.R_can_world = np.stack([e_x, e_y, e_z])
        self.alpha = alpha
        pc = self.to_canonical(P)
        phi = np.arctan2(pc[:, 1], pc[:, 0])
        t = np.tan(phi / 2.0)
        self.phi = phi
        x, y = np.cos(phi), np.sin(phi)
        D = [(x[k] - x[l]) ** 2 + (y[k] - y[l]) ** 2 for k, l in ((1, 2), (2, 0), (0, 1))]
        iota = (x[0] - x[2]) * (y[1] - y[2]) - (x[1] - x[2]) * (y[0] - y[2])
        self.canonical = CanonicalPoints(
            *map(float, (*x, *y, *t, *D)),
            t_pi=float(t[0] * t[1] * t[2]),
            t_sigma=float(t @ t),
            iota=float(iota),
        )

    # -- world <-> canonical -------------------------------------------------------------------
    def to_canonical(self, X_world) -> np.ndarray:
        """World points (..., 3) -> canonical coordinates (..., 3), in units of the radius."""
        X = np.asarray(X_world, dtype=float)
        # einsum, not @: a 3 x 3 product over many rows must not wake a threaded BLAS.
        return np.einsum("...j,ij->...i", X - self.center_world, self.R_can_world) / self.radius

    def to_world(self, X_can) -> np.ndarray:
        """Canonical coordinates (..., 3) -> world points (..., 3)."""
        X = np.asarray(X_can, dtype=float)
        return self.center_world + self.radius * np.einsum("...j,ji->...i", X, self.R_can_world)

    def directions_to_canonical(self, v_world) -> np.ndarray:
        """World direction vectors (..., 3) -> canonical directions (rotation only, no scale)."""
        return np.einsum("...j,ij->...i", np.asarray(v_world, dtype=float), self.R_can_world)

    # -- distances -----------------------------------------------------------------------------
    def signed_distance(self, C_world) -> np.ndarray | float:
        """rho - R for camera centres (3,) or (N, 3): distance from the axis minus the radius.

        Negative inside the cylinder, zero on it, positive outside; in world units.
        """
        C = np.asarray(C_world, dtype=float)
        if C.shape[-1:] != (3,):
            raise TrackError(f"C_world must have shape (3,) or (N, 3), got {C.shape}")
        d = C - self.center_world
        h = d @ self.axis_world
        rho = np.sqrt(np.maximum(np.einsum("...i,...i->...", d, d) - h * h, 0.0))
        out = rho - self.radius
        return float(out) if out.ndim == 0 else out

    def height(self, C_world) -> np.ndarray | float:
        """Signed distance of camera centres from the control points' plane (world units)."""
        h = (np.asarray(C_world, dtype=float) - self.center_world) @ self.axis_world
        return float(h) if np.ndim(h) == 0 else h

    def __repr__(self) -> str:
        c = self.canonical
        return (f"DangerCylinder(radius={self.radius:.6g}, center={self.center_world.tolist()}, "
                f"t=({c.t1:.4g}, {c.t2:.4g}, {c.t3:.4g}))")
