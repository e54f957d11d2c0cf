"""Rieck's lock-onto-cylinder method (Appendix C): the point on the danger cylinder that best
explains the measured cosines.

mu and nu come from the cosines through Theorem 1 (:func:`track.theorem.mu_nu`); at W = 0 the
two quartics g = mu, h = nu share the camera's t, and eliminating t between them gives the
rational t' = N / D of ``_lock_generated`` (derived in ``track/derive/lock_onto_cylinder.py``).
Then x' = (1 - t'^2)/(1 + t'^2), y' = 2 t'/(1 + t'^2), written homogeneously in (N, D) so that a
point at phi = pi (t' infinite) is no special case, and Z' = z'^2 from the three squared laws of
cosines with Z^2 eliminated. The method does not depend on the previous estimate.
"""

from __future__ import annotations

import numpy as np

from .. import _ops
from ..cosines import cosines, distances, jacobian
from ..theorem import corollary3_gh, mu_nu
from ._lock_generated import t_prime_fraction, t_prime_fraction_flipped, z_prime_fraction


def lock_onto_cylinder(c1h, c2h, c3h, k, side=1.0, refine_steps=1):
    """Appendix C: a point on the cylinder from measured cosines (floats or (N,) arrays).

    Parameters
    ----------
    c1h, c2h, c3h : measured cosines (c1 = b2.b3, c2 = b3.b1, c3 = b1.b2).
    k : :class:`track.cylinder.CanonicalPoints`, the canonical control-point constants.
    side : +1 or -1 (or an array of them): the camera's side of the control points' plane.
    refine_steps : Gauss-Newton steps that move the closed-form point along the cylinder to the
        least-squares fit of the measured cosines (0 gives the paper's closed form alone). The
        closed form is exact on the cylinder only up to its conditioning, which degrades where
        g = mu and h = nu nearly share a second point; one step restores full precision there,
        and off the cylinder it makes the point the best compromise in the cosines themselves.

    Returns
    -------
    (x', y', z'), (r1', r2', r3'), (c1', c2', c3'), Z' in the canonical frame (radius 1).
    """
    mu, nu = mu_nu(c1h, c2h, c3h, k)
    x, y = _point_on_circle(mu, nu, k)
    E1 = (x - k.x1) ** 2 + (y - k.y1) ** 2
    E2 = (x - k.x2) ** 2 + (y - k.y2) ** 2
    E3 = (x - k.x3) ** 2 + (y - k.y3) ** 2
    num, den = z_prime_fraction(E1, E2, E3, k.D1, k.D2, k.D3,
                                c1h * c1h, c2h * c2h, c3h * c3h)
    Z = num / den
    z = side * _ops.sqrt0(Z)
    for _ in range(refine_steps):
        x, y, z = refine_on_cylinder(x, y, z, c1h, c2h, c3h, k)
    r = distances(x, y, z, k)
    c = cosines(*r, k)
    return (x, y, z), r, c, z * z


def follow_on_cylinder(x, y, z, c1h, c2h, c3h, k, steps=3, converged=None, exact=1e-12,
                       polish_steps=8):
    """The least-squares point on the cylinder nearest a given point: Gauss-Newton along the
    cylinder (:func:`refine_on_cylinder`) from (x, y, z) moved radially onto it.

    Where the cosines fit two places on the cylinder almost equally (for the paper's layout,
    2.6 R up near phi = 180 deg of the canonical frame), the closed form of
    :func:`lock_onto_cylinder` may return the other one on noisy bearings; a tracker follows
    its own instead.

    Parameters
    ----------
    x, y, z : the start point, canonical frame (floats or (N,) arrays).
    c1h, c2h, c3h : measured cosines.
    k : :class:`track.cylinder.CanonicalPoints`.
    steps : Gauss-Newton steps from the start point; the length of the last one is returned.
    converged : None, or a step length (in R). Where the last of ``steps`` is shorter than this,
        Gauss-Newton goes on until a step is shorter than ``exact`` (at most ``polish_steps``
        more), so that a converged point is the least-squares point to full precision (on exact
        bearings the camera itself, like Appendix C's closed form); elsewhere the point stays.

    Returns
    -------
    (x', y', z'), the sum of squared cosine differences there, and the length of the last of
    the first ``steps`` steps (in R; small once converged).
    """
    rho = _ops.sqrt(x * x + y * y)
    on_axis = rho == 0.0  # no direction to project along: start from the canonical x axis
    rho = _ops.where(on_axis, 1.0, rho)
    x, y = _ops.where(on_axis, 1.0, x / rho), _ops.where(on_axis, 0.0, y / rho)
    moved = 0.0 * x
    for _ in range(steps):
        xn, yn, zn = refine_on_cylinder(x, y, z, c1h, c2h, c3h, k)
        moved = _ops.sqrt((xn - x) ** 2 + (yn - y) ** 2 + (zn - z) ** 2)
        x, y, z = xn, yn, zn
    if converged is not None:
        x, y, z = _polish_on_cylinder(x, y, z, c1h, c2h, c3h, k,
                                      (moved < converged) & (moved >= exact), exact, polish_steps)
    c1, c2, c3 = cosines(*distances(x, y, z, k), k)
    res = (c1 - c1h) ** 2 + (c2 - c2h) ** 2 + (c3 - c3h) ** 2
    return (x, y, z), res, moved


def _polish_on_cylinder(x, y, z, c1h, c2h, c3h, k, going, exact, steps):
    """Gauss-Newton steps (:func:`refine_on_cylinder`) where ``going``, each point stopping once
    its step is shorter than ``exact`` (at most ``steps``); floats or (N,) arrays."""
    scalar = np.ndim(x) == 0
    x, y, z = (np.array(v, dtype=float, ndmin=1) for v in (x, y, z))
    c1h, c2h, c3h = (np.broadcast_to(np.asarray(v, dtype=float), x.shape) for v in (c1h, c2h, c3h))
    i = np.nonzero(np.broadcast_to(going, x.shape))[0]
    for _ in range(steps):
        if i.size == 0:
            break
        xn, yn, zn = refine_on_cylinder(x[i], y[i], z[i], c1h[i], c2h[i], c3h[i], k)
        step = np.sqrt((xn - x[i]) ** 2 + (yn - y[i]) ** 2 + (zn - z[i]) ** 2)
        x[i], y[i], z[i] = xn, yn, zn
        i = i[step >= exact]
    if scalar:
        return float(x[0]), float(y[0]), float(z[0])
    return x, y, z


def refine_on_cylinder(x, y, z, c1h, c2h, c3h, k):
    """One Gauss-Newton step for min |c(phi, z) - c^|^2 over points (cos phi, sin phi, z).

    The Jacobian is dc/dr (:func:`track.cosines.jacobian`) times dr/d(phi, z), with
    dr_j/dphi = (x_j y - y_j x) / r_j and dr_j/dz = z / r_j on the unit circle.
    """
    r1, r2, r3 = distances(x, y, z, k)
    c1, c2, c3 = cosines(r1, r2, r3, k)
    e1, e2, e3 = c1h - c1, c2h - c2, c3h - c3
    a12, a13, a21, a23, a31, a32 = jacobian(r1, r2, r3, k)
    p1, p2, p3 = (k.x1 * y - k.y1 * x) / r1, (k.x2 * y - k.y2 * x) / r2, (k.x3 * y - k.y3 * x) / r3
    q1, q2, q3 = z / r1, z / r2, z / r3
    # Rows of d c / d(phi, z).
    u1, v1 = a12 * p2 + a13 * p3, a12 * q2 + a13 * q3
    u2, v2 = a21 * p1 + a23 * p3, a21 * q1 + a23 * q3
    u3, v3 = a31 * p1 + a32 * p2, a31 * q1 + a32 * q2
    huu = u1 * u1 + u2 * u2 + u3 * u3
    huv = u1 * v1 + u2 * v2 + u3 * v3
    hvv = v1 * v1 + v2 * v2 + v3 * v3
    gu = u1 * e1 + u2 * e2 + u3 * e3
    gv = v1 * e1 + v2 * e2 + v3 * e3
    det = huu * hvv - huv * huv
    det = _ops.where(det == 0.0, 1.0, det)
    dphi = (hvv * gu - huv * gv) / det
    dz = (huu * gv - huv * gu) / det
    # Rotate (x, y) by dphi, keeping it exactly on the circle.
    cp, sp = _ops.cos(dphi), _ops.sin(dphi)
    xn, yn = x * cp - y * sp, x * sp + y * cp
    nrm = _ops.sqrt(xn * xn + yn * yn)
    return xn / nrm, yn / nrm, z + dz


def _point_on_circle(mu, nu, k):
    """(x', y') on the unit circle from mu and nu: t' from both parametrisations of the circle,
    keeping the point that satisfies Corollary 3 at W = 0 better (each fails near one point)."""
    N, D = t_prime_fraction(mu, nu, k.t_pi, k.t_sigma)
    NN, DD = N * N, D * D
    xa = (DD - NN) / (DD + NN)
    ya = 2.0 * N * D / (DD + NN)
    N, D = t_prime_fraction_flipped(mu, nu, k.t_pi, k.t_sigma)
    NN, DD = N * N, D * D
    xb = (NN - DD) / (DD + NN)
    yb = -2.0 * N * D / (DD + NN)
    ga, ha = corollary3_gh(xa, ya, 0.0, k)
    gb, hb = corollary3_gh(xb, yb, 0.0, k)
    use_a = (ga - mu) ** 2 + (ha - nu) ** 2 <= (gb - mu) ** 2 + (hb - nu) ** 2
    return _ops.where(use_a, xa, xb), _ops.where(use_a, ya, yb)
