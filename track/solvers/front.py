"""Algebraic P3P: one entry point, ``solve_p3p``, and the numerics the solvers share.

Every solver here works on system (1) of both papers, the three laws of cosines

    y^2 + z^2 - 2 y z p = a^2,   z^2 + x^2 - 2 z x q = b^2,   x^2 + y^2 - 2 x y r = c^2,

in Gao & Chen's symbols: x, y, z are the distances from the optical centre to P1, P2, P3;
p = c1 = b2.b3, q = c2 = b3.b1, r = c3 = b1.b2 the cosines of the angles at the camera (Rieck's
naming, :mod:`track.conventions`); a = d1 = |P2 P3|, b = d2 = |P3 P1|, c = d3 = |P1 P2|.
A solver returns distances; :func:`poses_from_distances` turns them into camera-to-world poses.

Batched results are padded to ``MAX_SOLUTIONS = 4`` per problem: arrays with a leading (N, 4)
and a boolean ``valid`` mask; the scalar call is the batch of one, unpadded into a list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .conventions import check_bearings, check_control_points, cosines_from_bearings
from .errors import TrackError
from .pose import Pose

MAX_SOLUTIONS = 4
#: Two solutions whose distances agree to this (relative to the triangle's size) are one
#: (a repeated root: the camera is on the danger cylinder); the survivor is flagged.
DEDUP_TOL = 1e-7
#: Two polished roots of the inputs as given (:func:`polish_distances`) are one within this
#: fraction of their distances. Rounding the inputs splits a repeated root into two real roots
#: (or a complex pair) some 1e-8 apart in distances, which can be 1e-6 apart in pose; they are
#: still one double root of the problem and are returned once, flagged. A value below DEDUP_TOL
#: would return such a pair as two flagged solutions.
PRECISE_DEDUP_TOL = DEDUP_TOL
#: Candidates whose largest bearing error (radians) exceeds this after refinement are dropped.
ACCEPT_TOL = 1e-9
#: Candidates whose residual of system (1) (normalised) lies in this range after the first
#: Newton steps get more steps (slow, linear convergence next to a repeated root).
SLOW_RESIDUAL = (1e-14, 1e-2)
#: Before refinement, candidates with a residual of system (1) above this fraction of
#: x^2 + y^2 + z^2 are dropped (only where there are more than four candidates).
PREFILTER = 1e-2
#: A real root from Ferrari whose residual exceeds this fraction of the polynomial's size
#: sends its row to the companion-matrix solver.
FERRARI_CHECK = 1e-10
#: Newton stops for a candidate whose residual is below this times x^2 + y^2 + z^2.
ROUNDOFF = 1e-15
#: Newton steps of the refinement, and the further steps of candidates in SLOW_RESIDUAL.
REFINE_STEPS = 3
SLOW_STEPS = 40
#: Candidates whose Jacobian of system (1) is this close to singular after refinement (its
#: smallest singular value relative to the distances, :func:`track.precise.singularity`) are
#: polished by :func:`polish_distances`: there the rounding of the parameters (1e-16) moves a
#: solution by 1e-12 of the distances or more, and more where the solutions merge (about the
#: square root of it); about one random problem in 250, most danger-cylinder ones.
NEAR_SINGULAR = 1e-4
#: Newton steps of the polish at most, and its stop: a correction below this fraction of the
#: largest distance.
POLISH_STEPS = 40
POLISH_TOL = 1e-15
#: Step lengths each Newton step tries in turn (a full step can overshoot a repeated root).
BACKTRACK = (1.0, 0.5, 0.25)
#: A quadratic factor whose discriminant is above -QUAD_TOL * scale counts as a (double) real root.
QUAD_TOL = 1e-9
#: An eigenvalue of the companion matrix whose imaginary part is at most this fraction of its
#: modulus is a real root.
COMPANION_REAL = 1e-7
#: Stands in for a zero leading coefficient or modulus (a divisor).
TINY = 1e-300

METHODS = ("gao-chen", "grunert", "opencv-p3p", "opencv-ap3p", "poselib")


# ---------------------------------------------------------------------------------------------
# Polynomials
# ---------------------------------------------------------------------------------------------
def _cubic_largest_real_root(a, b, c):
    """Largest real root of s^3 + a s^2 + b s + c (arrays), polished by Newton steps."""
    p = b - a * a / 3.0
    q = 2.0 * a**3 / 27.0 - a * b / 3.0 + c
    D = (q / 2.0) ** 2 + (p / 3.0) ** 3
    with np.errstate(invalid="ignore", divide="ignore"):
        # one real root (D > 0): Cardano with the non-cancelling cube root
        sq = np.sqrt(np.maximum(D, 0.0))
        u = np.cbrt(-q / 2.0 - np.where(q >= 0, sq, -sq))
        s1 = np.where(u != 0.0, u - p / (3.0 * np.where(u != 0, u, 1.0)), 0.0)
        # three real roots (D <= 0, p <= 0): the trigonometric form; k = 0 is the largest
        pm = np.minimum(p, 0.0)
        rad = np.sqrt(-pm / 3.0)
        arg = np.clip(np.where(rad > 0, -q / (2.0 * np.where(rad > 0, rad, 1.0) ** 3), 0.0),
                      -1.0, 1.0)
        s3 = 2.0 * rad * np.cos(np.arccos(arg) / 3.0)
    s = np.where(D > 0, s1, s3) - a / 3.0
    for _ in range(2):  # Newton polish (the largest root is simple unless the cubic is a cube)
        f = ((s + a) * s + b) * s + c
        df = (3.0 * s + 2.0 * a) * s + b
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.where(np.abs(df) > 0, f / np.where(df != 0, df, 1.0), 0.0)
        s = s - np.where(np.isfinite(step), step, 0.0)
    return s


def _quadratic_roots(beta, gamma):
    """Roots of t^2 + beta t + gamma: (t1, t2, real, imag) with near-zero negative
    discriminants clamped (a double root is real); a complex pair gives its real part twice
    and ``imag`` its imaginary part."""
    disc = beta * beta - 4.0 * gamma
    scale = beta * beta + 4.0 * np.abs(gamma)
    real = disc >= -QUAD_TOL * scale
    imag = 0.5 * np.sqrt(np.maximum(-disc, 0.0))
    sq = np.sqrt(np.maximum(disc, 0.0))
    qq = -0.5 * (beta + np.where(beta >= 0, sq, -sq))  # no cancellation
    with np.errstate(invalid="ignore", divide="ignore"):
        t1 = qq
        t2 = np.where(qq != 0, gamma / np.where(qq != 0, qq, 1.0), 0.0)
        # a complex pair: both slots hold the real part -beta / 2
        t1 = np.where(real, t1, -0.5 * beta)
        t2 = np.where(real, t2, -0.5 * beta)
    return t1, t2, real, imag


def real_quartic_roots(coeffs):
    """Real roots of quartics a0 w^4 + a1 w^3 + a2 w^2 + a3 w + a4 (Ferrari, vectorised).

    Parameters
    ----------
    coeffs : (..., 5) array, highest power first; not all zero (a vanishing leading
        coefficient sends roots to infinity: they come back as huge or non-finite values).

    Returns
    -------
    roots : (..., 4) real parts of the roots; real ones polished by Newton steps.
    real : (..., 4) bool, which roots are real (a repeated real root appears twice).
    imag : (..., 4) absolute imaginary parts (0 for real roots).
    """
    a = np.asarray(coeffs, dtype=float)
    # Solve in u = 1/w where the leading coefficient is the smaller end (roots near infinity,
    # e.g. f1 when the camera is nearly in the control points' plane and I1 -> 0).
    rev = np.abs(a[..., 0]) < np.abs(a[..., 4])
    c_ = np.where(rev[..., None], a[..., ::-1], a)
    with np.errstate(divide="ignore", invalid="ignore"):
        b, c, d, e = (c_[..., k] / c_[..., 0] for k in range(1, 5))
    # depressed quartic t^4 + P t^2 + Q t + R, w = t - b / 4
    b2 = b * b
    P = c - 3.0 * b2 / 8.0
    Q = d - b * c / 2.0 + b2 * b / 8.0
    R = e - b * d / 4.0 + b2 * c / 16.0 - 3.0 * b2 * b2 / 256.0
    # Ferrari's resolvent: t^4 + P t^2 + Q t + R = (t^2 + m)^2 - (sigma t - kappa)^2 with
    # sigma^2 = 2m - P, kappa^2 = m^2 - R, 2 sigma kappa = Q; m the largest root of
    # m^3 - (P/2) m^2 - R m + (P R / 2 - Q^2 / 8) = 0 (then 2m - P >= 0).
    m = _cubic_largest_real_root(-P / 2.0, -R, P * R / 2.0 - Q * Q / 8.0)
    s2 = np.maximum(2.0 * m - P, 0.0)
    k2 = np.maximum(m * m - R, 0.0)
    use_sigma = s2 >= k2
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_a = np.sqrt(s2)
        kappa_a = np.where(sigma_a > 0, Q / (2.0 * np.where(sigma_a > 0, sigma_a, 1.0)), 0.0)
        kappa_b = np.where(Q >= 0, 1.0, -1.0) * np.sqrt(k2)
        sigma_b = np.where(kappa_b != 0, Q / (2.0 * np.where(kappa_b != 0, kappa_b, 1.0)), 0.0)
    sigma = np.where(use_sigma, sigma_a, sigma_b)
    kappa = np.where(use_sigma, kappa_a, kappa_b)
    # (t^2 + m - sigma t + kappa)(t^2 + m + sigma t - kappa)
    t1, t2, r1, i1 = _quadratic_roots(-sigma, m + kappa)
    t3, t4, r2, i2 = _quadratic_roots(sigma, m - kappa)
    imag = np.stack([i1, i1, i2, i2], axis=-1)
    roots = np.stack([t1, t2, t3, t4], axis=-1) - (b / 4.0)[..., None]
    real = np.stack([r1, r1, r2, r2], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # 1/(u + iv) = (u - iv) / (u^2 + v^2)
        mod2 = roots * roots + imag * imag
        imag = np.where(rev[..., None], imag / mod2, imag)
        roots = np.where(rev[..., None], roots / mod2, roots)
    # Newton polish on the quartic as given, kept only where it lowers |f|
    k = a[..., None, :]
    for _ in range(2):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            f = (((k[..., 0] * roots + k[..., 1]) * roots + k[..., 2]) * roots + k[..., 3]) * roots \
                + k[..., 4]
            df = ((4.0 * k[..., 0] * roots + 3.0 * k[..., 1]) * roots + 2.0 * k[..., 2]) * roots \
                + k[..., 3]
            new = roots - f / df
            fn = (((k[..., 0] * new + k[..., 1]) * new + k[..., 2]) * new + k[..., 3]) * new \
                + k[..., 4]
        better = real & np.isfinite(fn) & (np.abs(fn) < np.abs(f))
        roots = np.where(better, new, roots)
    real = real & np.isfinite(roots)
    # Ferrari loses the small roots when the roots spread over many orders of magnitude (the
    # depressing shift cancels them): where a root's residual says so, take the companion
    # matrix's eigenvalues instead (for TS1's f1, about one random problem in twenty).
    with np.errstate(invalid="ignore", over="ignore"):
        w = roots
        f = (((k[..., 0] * w + k[..., 1]) * w + k[..., 2]) * w + k[..., 3]) * w + k[..., 4]
        size = (((np.abs(k[..., 0]) * np.abs(w) + np.abs(k[..., 1])) * np.abs(w)
                 + np.abs(k[..., 2])) * np.abs(w) + np.abs(k[..., 3])) * np.abs(w) \
            + np.abs(k[..., 4])
        bad = np.any((real & ~(np.abs(f) <= FERRARI_CHECK * size)) | (~real & (imag == 0)),
                     axis=-1) | ~np.all(np.isfinite(roots) | ~real, axis=-1)
    if np.any(bad):
        idx = np.nonzero(bad)
        roots, real, imag = roots.copy(), real.copy(), imag.copy()
        roots[idx], real[idx], imag[idx] = _companion_roots(a[idx])
    return roots, real, imag


def _companion_roots(a):
    """Roots of quartics (M, 5) by the eigenvalues of the companion matrix, as
    :func:`real_quartic_roots` returns them (real parts, real mask, |imaginary parts|)."""
    M = len(a)
    lead = np.where(a[:, 0] != 0, a[:, 0], TINY)
    Cm = np.zeros((M, 4, 4))
    Cm[:, 0, :] = -a[:, 1:] / lead[:, None]
    Cm[:, 1, 0] = Cm[:, 2, 1] = Cm[:, 3, 2] = 1.0
    ev = np.linalg.eigvals(Cm)
    ev = ev[np.arange(M)[:, None], np.argsort(np.abs(ev.imag), axis=1, kind="stable")]
    real = np.abs(ev.imag) <= COMPANION_REAL * np.maximum(np.abs(ev), TINY)
    w = np.where(real, ev.real, ev.real)
    k = a[:, None, :]
    for _ in range(2):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            f = (((k[..., 0] * w + k[..., 1]) * w + k[..., 2]) * w + k[..., 3]) * w + k[..., 4]
            df = ((4 * k[..., 0] * w + 3 * k[..., 1]) * w + 2 * k[..., 2]) * w + k[..., 3]
            new = w - f / df
            fn = (((k[..., 0] * new + k[..., 1]) * new + k[..., 2]) * new + k[..., 3]) * new \
                + k[..., 4]
        w = np.where(real & np.isfinite(fn) & (np.abs(fn) < np.abs(f)), new, w)
    return w, real, np.where(real, 0.0, np.abs(ev.imag))


# ---------------------------------------------------------------------------------------------
# Problem set-up and the shared back end: distances -> refined, deduplicated poses
# ---------------------------------------------------------------------------------------------
@dataclass
class Problem:
    """Gao & Chen's parameters of N problems, normalised so that the longest side is 1.

    p, q, r : (N,) cosines; a2, b2, c2 : (N,) squared sides; A, B, C : (N,) Gao & Chen's
    (b^2 + c^2 - a^2)/2, (c^2 + a^2 - b^2)/2, (a^2 + b^2 - c^2)/2; scale : (N,) the longest side
    in world units (distances are returned multiplied by it).
    """

    p: np.ndarray
    q: np.ndarray
    r: np.ndarray
    a2: np.ndarray
    b2: np.ndarray
    c2: np.ndarray
    scale: np.ndarray

    @property
    def A(self):
        return (self.b2 + self.c2 - self.a2) / 2.0

    @property
    def B(self):
        return (self.c2 + self.a2 - self.b2) / 2.0

    @property
    def C(self):
        return (self.a2 + self.b2 - self.c2) / 2.0

    @classmethod
    def from_cosines_and_sides(cls, cosines, sides):
        """cosines (N, 3) = (p, q, r); sides (N, 3) = (a, b, c) in world units."""
        cos = np.asarray(cosines, dtype=float).reshape(-1, 3)
        s = np.asarray(sides, dtype=float).reshape(-1, 3)
        scale = s.max(axis=1)
        sn = s / scale[:, None]
        sq = sn * sn
        return cls(cos[:, 0], cos[:, 1], cos[:, 2], sq[:, 0], sq[:, 1], sq[:, 2], scale)


def sides_of(points_world: np.ndarray) -> np.ndarray:
    """(..., 3, 3) control points -> (..., 3) sides (a, b, c) = (|P2P3|, |P3P1|, |P1P2|)."""
    P = np.asarray(points_world, dtype=float)
    return np.linalg.norm(P[..., [1, 2, 0], :] - P[..., [2, 0, 1], :], axis=-1)


def law_of_cosines_residual(dist, prob: Problem):
    """System (1)'s residuals (N, k, 3) for distances (N, k, 3) (normalised units)."""
    x, y, z = dist[..., 0], dist[..., 1], dist[..., 2]
    p, q, r = (v[:, None] for v in (prob.p, prob.q, prob.r))
    a2, b2, c2 = (v[:, None] for v in (prob.a2, prob.b2, prob.c2))
    return np.stack([y * y + z * z - 2 * y * z * p - a2,
                     z * z + x * x - 2 * z * x * q - b2,
                     x * x + y * y - 2 * x * y * r - c2], axis=-1)


def _absmax3(u, v, w):
    return np.maximum(np.maximum(np.abs(u), np.abs(v)), np.abs(w))


def refine_distances(dist, prob: Problem, iterations: int = REFINE_STEPS):
    """Newton steps on system (1) for candidate distances (N, k, 3).

    The Jacobian has a zero diagonal (each law of cosines misses one distance), so the step is
    Cramer's rule written out. Near a repeated root (the danger cylinder) the Jacobian is
    singular; a step is kept only where it lowers the residual (halving it up to twice), so
    refinement never makes a candidate worse. Candidates already at round-off level are left
    alone, so each step works only on those that still move.
    """
    shape = dist.shape[:-1]
    P = {k: np.broadcast_to(getattr(prob, k)[:, None], shape).ravel()
         for k in ("p", "q", "r", "a2", "b2", "c2")}
    x, y, z = (dist[..., i].ravel().copy() for i in range(3))

    def residual(i, x, y, z):
        p, q, r = P["p"][i], P["q"][i], P["r"][i]
        return (y * y + z * z - 2 * y * z * p - P["a2"][i],
                z * z + x * x - 2 * z * x * q - P["b2"][i],
                x * x + y * y - 2 * x * y * r - P["c2"][i])

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        idx = np.arange(x.size)
        F = residual(idx, x, y, z)
        for _ in range(iterations):
            F0 = _absmax3(*F)
            act = np.nonzero(F0 > ROUNDOFF * (x[idx] ** 2 + y[idx] ** 2 + z[idx] ** 2))[0]
            if not len(act):
                break
            idx, F = idx[act], tuple(f[act] for f in F)
            F0 = F0[act]
            xi, yi, zi = x[idx], y[idx], z[idx]
            p, q, r = P["p"][idx], P["q"][idx], P["r"][idx]
            # J / 2 = [[0, j01, j02], [j10, 0, j12], [j20, j21, 0]]
            j01, j02 = yi - zi * p, zi - yi * p
            j10, j12 = xi - zi * q, zi - xi * q
            j20, j21 = xi - yi * r, yi - xi * r
            det = j01 * j12 * j20 + j02 * j10 * j21
            f0, f1, f2 = (0.5 * f for f in F)
            dx = (-f0 * j12 * j21 + j01 * j12 * f2 + j02 * f1 * j21) / det
            dy = (f0 * j12 * j20 + j02 * (j10 * f2 - f1 * j20)) / det
            dz = (-j01 * (j10 * f2 - f1 * j20) + f0 * j10 * j21) / det
            for alpha in BACKTRACK:  # backtracking: a full step can overshoot there
                nx, ny, nz = xi - alpha * dx, yi - alpha * dy, zi - alpha * dz
                Fn = residual(idx, nx, ny, nz)
                better = _absmax3(*Fn) < F0
                xi, yi, zi = (np.where(better, u, v) for u, v in ((nx, xi), (ny, yi), (nz, zi)))
                F = tuple(np.where(better, u, v) for u, v in zip(Fn, F))
                F0 = np.where(better, -1.0, F0)  # taken: no smaller step for this one
                if not np.any(F0 >= 0):
                    break
            x[idx], y[idx], z[idx] = xi, yi, zi
    return np.stack([x.reshape(shape), y.reshape(shape), z.reshape(shape)], axis=-1)


def precise_parameters(bearings, points, scale):
    """p, q, r, a^2, b^2, c^2 of M problems as pairs hi + lo to about 32 digits
    (:mod:`track.precise`): the cosines of the angles between the given bearings (M, 3, 3) and
    the squared distances between the given points (M, 3, 3) over scale^2 (M,), the scale of
    :class:`Problem`. Returns 12 arrays (M,): ph, pl, qh, ql, rh, rl, a2h, a2l, b2h, b2l, c2h,
    c2l."""
    from .precise import dd_cosine, dd_squared_distance

    b, P = bearings, points
    out = []
    for i, j in ((1, 2), (2, 0), (0, 1)):
        out += dd_cosine(b[:, i, 0], b[:, i, 1], b[:, i, 2], b[:, j, 0], b[:, j, 1], b[:, j, 2])
    for i, j in ((1, 2), (2, 0), (0, 1)):
        out += dd_squared_distance(P[:, i, 0], P[:, i, 1], P[:, i, 2], P[:, j, 0], P[:, j, 1],
                                   P[:, j, 2], scale)
    return tuple(out)


def near_singular(dist, prob: Problem):
    """(N, k) bool: candidates (N, k, 3) where system (1)'s Jacobian is nearly singular (next
    to a repeated root): sigma_min(J) / |(x, y, z)| <= NEAR_SINGULAR, with sigma_min(J)
    estimated as |det J| / ||adj J||_F (within a factor sqrt(3))."""
    from .precise import singularity

    p, q, r = (v[:, None] for v in (prob.p, prob.q, prob.r))
    return singularity(dist[..., 0], dist[..., 1], dist[..., 2], p, q, r) <= NEAR_SINGULAR


def polish_distances(dist, prm, steps: int = POLISH_STEPS):
    """Newton steps on system (1) for candidates (M, 3) next to a repeated root, against the
    precise parameters ``prm`` of :func:`precise_parameters` (one problem per candidate).

    Two things differ from :func:`refine_distances`, both because the Jacobian is nearly
    singular there. The residuals are computed in double-double (:mod:`track.precise`), so the
    steps converge to the solution of the inputs as given, not of their rounded parameters.
    A step is kept by Deuflhard's natural monotonicity test, ||J^-1 F(x - a s)|| <=
    (1 - a / 4) ||s|| for the Newton correction s = J^-1 F(x) with the Jacobian J at x, not
    where it lowers the residual: next to a near-double root the Newton step is long along the
    weak direction and lands with a residual (quadratic in the step) that can be far larger
    than the one it started from, though the point is much closer to the root; the residual
    test then rejects every step length and Newton stops 1e-4 away. Steps stop when the
    correction is below POLISH_TOL of the distances, when no step length passes, or after
    ``steps``. Returns the distances (M, 3) and (M,) bool, which candidates stopped on the
    correction (a root to about POLISH_TOL; the others stalled, e.g. on a complex pair that
    round-off made of a repeated root, or ran out of steps).
    """
    from .precise import dd_residual, half_jacobian, newton_correction

    x, y, z = (dist[:, i].copy() for i in range(3))
    idx = np.arange(len(x))
    converged = np.zeros(len(x), bool)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        F = dd_residual(x, y, z, *prm)
        for _ in range(steps):
            xi, yi, zi = x[idx], y[idx], z[idx]
            J = half_jacobian(xi, yi, zi, prm[0][idx], prm[2][idx], prm[4][idx])
            s = newton_correction(*J, *F)
            ns = _absmax3(*s)
            small = ns <= POLISH_TOL * _absmax3(xi, yi, zi)
            converged[idx[small]] = True
            act = np.nonzero(~small)[0]
            if not len(act):
                break
            idx, ns = idx[act], ns[act]
            xi, yi, zi = xi[act], yi[act], zi[act]
            J = tuple(j[act] for j in J)
            s = tuple(v[act] for v in s)
            sub = tuple(v[idx] for v in prm)
            moved = np.zeros(len(idx), bool)
            Fk = tuple(f[act] for f in F)
            for alpha in BACKTRACK:
                nx, ny, nz = xi - alpha * s[0], yi - alpha * s[1], zi - alpha * s[2]
                Fn = dd_residual(nx, ny, nz, *sub)
                ok = ~moved & (_absmax3(*newton_correction(*J, *Fn)) <= (1 - alpha / 4) * ns)
                xi, yi, zi = (np.where(ok, u, v) for u, v in ((nx, xi), (ny, yi), (nz, zi)))
                Fk = tuple(np.where(ok, u, v) for u, v in zip(Fn, Fk))
                moved |= ok
                if moved.all():
                    break
            x[idx], y[idx], z[idx] = xi, yi, zi
            idx, F = idx[moved], tuple(f[moved] for f in Fk)
            if not len(idx):
                break
    return np.stack([x, y, z], axis=-1), converged


def _cross(u, v):
    return np.stack([u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
                     u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
                     u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]], axis=-1)


def _unit(u):
    return u / np.sqrt(np.einsum("...i,...i->...", u, u))[..., None]


def poses_from_distances(dist, bearings, points):
    """Camera-to-world poses from distances along the bearings.

    Parameters
    ----------
    dist : (N, k, 3) distances x, y, z to P1, P2, P3 (world units).
    bearings : (N, 3, 3) unit bearings (rows), camera frame.
    points : (N, 3, 3) control points (rows), world frame.

    Returns
    -------
    R_world_cam : (N, k, 3, 3), C_world : (N, k, 3). The rotation maps the triangle built by
    the distances along the bearings onto the control points (orthonormal frames of the two
    triangles, exact when the distances solve system (1)).
    """
    Xc = dist[..., :, None] * bearings[:, None, :, :]  # (N, k, 3, 3) camera-frame points

    def frame(X):
        e1 = _unit(X[..., 1, :] - X[..., 0, :])
        e3 = _unit(_cross(e1, X[..., 2, :] - X[..., 0, :]))
        return np.stack([e1, _cross(e3, e1), e3], axis=-1)  # columns

    with np.errstate(invalid="ignore", divide="ignore"):
        Fc = frame(Xc)
        Fw = frame(points)[:, None]
    R = Fw @ np.swapaxes(Fc, -1, -2)
    C = points[:, None, 0, :] - np.einsum("...ij,...j->...i", R, Xc[..., 0, :])
    return R, C


def bearing_errors(R, C, bearings, points):
    """Largest angle (radians) between measured bearings and those of poses (N, k, ...)."""
    v = np.einsum("nkji,nkmj->nkmi", R, points[:, None] - C[..., None, :])
    v = _unit(v)
    b = np.broadcast_to(bearings[:, None], v.shape)
    cross = np.sqrt(np.einsum("...i,...i->...", *(2 * [_cross(v, b)])))
    cosang = np.einsum("...i,...i->...", v, b)
    return np.arctan2(cross, cosang).max(axis=-1)


@dataclass
class BatchSolutions:
    """Solutions of N problems, padded to 4: what ``solve_p3p`` returns for (N, 3, 3) input.

    Attributes
    ----------
    R_world_cam : (N, 4, 3, 3); C_world : (N, 4, 3); distances : (N, 4, 3) to P1, P2, P3.
    valid : (N, 4) bool, which slots hold a solution (valid ones come first).
    double_root : (N, 4) bool, a solution found twice (repeated root, on the danger cylinder).
    error : (N, 4) largest bearing error (radians) of each solution; NaN in empty slots.
    """

    R_world_cam: np.ndarray
    C_world: np.ndarray
    distances: np.ndarray
    valid: np.ndarray
    double_root: np.ndarray
    error: np.ndarray

    @property
    def count(self) -> np.ndarray:
        """(N,) number of distinct solutions."""
        return self.valid.sum(axis=1)

    def poses(self, i: int) -> list[Pose]:
        """Problem i's solutions as a list of :class:`Pose`."""
        out = []
        for k in np.nonzero(self.valid[i])[0]:
            flags = ("double_root",) if self.double_root[i, k] else ()
            out.append(Pose(self.R_world_cam[i, k].copy(), self.C_world[i, k].copy(), flags))
        return out


#: Fields of :class:`BatchSolutions`, all (N, 4, ...) arrays.
_FIELDS = ("R_world_cam", "C_world", "distances", "valid", "double_root", "error")


def _copies(di, dj, pi, pj):
    """Candidates (M, 3) di (the better one) and dj with ``precise`` flags pi, pj (M,): (same,
    near), both (M,) bool. ``same``: dj repeats di, their distances agree within DEDUP_TOL, or
    within PRECISE_DEDUP_TOL of the distances where both are polished roots
    (:func:`polish_distances`). ``near``: within DEDUP_TOL but not the same, two distinct
    roots of a nearly repeated root (the pose moves much more than the distances there: 1e-8
    apart in distances can be 1e-6 apart in pose)."""
    diff = np.abs(di - dj).max(-1)
    close = diff <= DEDUP_TOL
    polished = close & pi & pj
    if not polished.any():  # the common case: no polished pair to look at more closely
        return close, polished
    size = np.maximum(np.abs(di).max(-1), np.abs(dj).max(-1))
    same = close & (~polished | (diff <= PRECISE_DEDUP_TOL * size))
    return same, close & ~same


def _closest_pair(dist, precise, live):
    """(a, b): the pair of columns in ``live`` (in order of error) of dist (k, 3) to merge, the
    first closest pair (max norm of the distances) in that order, a before b; while some of
    them are not polished roots (``precise`` (k,)), only pairs with such a one count."""
    stalled = not all(precise[a] for a in live)
    best, pair = np.inf, None
    for ii, a in enumerate(live):
        for b in live[ii + 1:]:
            if stalled and precise[a] and precise[b]:
                continue
            d = np.abs(dist[a] - dist[b]).max()
            if d < best or pair is None:
                best, pair = d, (a, b)
    return pair


def finish(dist, ok, prob: Problem, bearings, points, refine: bool = True,
           extra=None, polish: bool = False) -> BatchSolutions:
    """Shared back end: candidate distances (N, k, 3) in normalised units with mask (N, k) ->
    refinement (with the polish of :func:`polish_distances` next to a repeated root), reality
    conditions (2), poses, acceptance, deduplication (:func:`_copies`; more than four left are
    merged pairwise, :func:`_closest_pair`), padding to 4.

    ``extra = (rows, dist_e, ok_e)`` adds candidates (len(rows), k_e, 3) for a few rows only
    (degenerate components, ill-conditioned roots): those rows are finished again with all
    their candidates, so the common rows pay nothing for the rare ones. ``polish`` (with
    ``refine``): the polish of :func:`polish_distances` next to a repeated root (Gao & Chen;
    Grunert, the paper's baseline, keeps the refinement alone).
    """
    if extra is not None and len(extra[0]):
        rows, de, oe = extra
        out = finish(dist, ok, prob, bearings, points, refine, polish=polish)
        sub = Problem(*(getattr(prob, f)[rows] for f in
                        ("p", "q", "r", "a2", "b2", "c2", "scale")))
        more = finish(np.concatenate([dist[rows], de], axis=1),
                      np.concatenate([ok[rows], oe], axis=1), sub, bearings[rows],
                      points[rows], refine, polish=polish)
        for f in _FIELDS:
            getattr(out, f)[rows] = getattr(more, f)
        return out
    dist = np.where(ok[..., None], dist, np.nan)
    if dist.shape[1] > MAX_SOLUTIONS:
        # many candidates (the rare rows of the safeguards): drop the hopeless ones first and
        # keep only as many columns as the fullest row needs
        with np.errstate(invalid="ignore"):
            F = np.abs(law_of_cosines_residual(dist, prob)).max(-1)
            ok = ok & (F < PREFILTER * np.einsum("nki,nki->nk", dist, dist))
        order = np.argsort(~ok, axis=1, kind="stable")[:, :max(int(ok.sum(1).max()), 1)]
        dist = np.take_along_axis(dist, order[..., None], 1)
        ok = np.take_along_axis(ok, order, 1)
    precise = np.zeros_like(ok)  # polished to a root of the inputs as given
    if refine:
        with np.errstate(invalid="ignore"):
            dist = refine_distances(dist, prob)
            # Near a repeated root Newton converges only linearly: give the candidates that are
            # close but not yet there (a few per hundred problems) many more steps.
            F = np.abs(law_of_cosines_residual(dist, prob)).max(-1)
            slow = ok & (F > SLOW_RESIDUAL[0]) & (F < SLOW_RESIDUAL[1])
            if np.any(slow):
                n_, k_ = np.nonzero(slow)
                sub = Problem(*(getattr(prob, f)[n_] for f in
                                ("p", "q", "r", "a2", "b2", "c2", "scale")))
                dist[n_, k_] = refine_distances(dist[n_, k_][:, None], sub, SLOW_STEPS)[:, 0]
                F[n_, k_] = np.abs(law_of_cosines_residual(dist[n_, k_][:, None],
                                                           sub)).max(-1)[:, 0]
            # Next to a repeated root the rounded parameters decide where Newton ends: polish
            # against the inputs themselves (about one random problem in 250).
            near = ok & (F < SLOW_RESIDUAL[1])
            near = near & near_singular(dist, prob) if polish else near & False
            if np.any(near):
                n_, k_ = np.nonzero(near)
                prm = precise_parameters(bearings[n_], points[n_], prob.scale[n_])
                dist[n_, k_], precise[n_, k_] = polish_distances(dist[n_, k_], prm)
    ok = ok & np.all(np.isfinite(dist), -1) & np.all(dist > 0, -1)  # reality conditions (2)
    dist = np.where(ok[..., None], dist, 1.0)
    world = dist * prob.scale[:, None, None]
    R, C = poses_from_distances(world, bearings, points)
    err = bearing_errors(R, C, bearings, points)
    ok = ok & np.isfinite(err) & (err <= ACCEPT_TOL)
    err = np.where(ok, err, np.inf)
    # deduplicate: sort candidates by error, drop one that repeats a better one
    order = np.argsort(err, axis=1, kind="stable")
    take = lambda a: np.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), 1)
    dist, ok, err, R, C, precise = (take(a) for a in (dist, ok, err, R, C, precise))
    # rejected candidates sort last (error inf): only the accepted columns need comparing
    k = max(int(ok.sum(axis=1).max(initial=0)), 1)
    dist, ok, err, R, C = dist[:, :k], ok[:, :k], err[:, :k], R[:, :k], C[:, :k]
    precise = precise[:, :k]
    dup = np.zeros_like(ok)
    double = np.zeros_like(ok)
    for j in range(1, k):
        if k <= MAX_SOLUTIONS:  # few columns: compare whole columns
            for i in range(j):
                same, near = _copies(dist[:, i], dist[:, j], precise[:, i], precise[:, j])
                both = ok[:, i] & ok[:, j] & ~dup[:, i]
                same, near = same & both, near & both
                dup[:, j] |= same
                double[:, i] |= same | near
                double[:, j] |= near
            continue
        rows = np.nonzero(ok[:, j])[0]  # compare only the rows with a candidate in column j
        for i in range(j):
            rr = rows[ok[rows, i] & ~dup[rows, i]]
            rr = rr[np.abs(dist[rr, i] - dist[rr, j]).max(-1) <= DEDUP_TOL]
            if not len(rr):
                continue
            same, near = _copies(dist[rr, i], dist[rr, j], precise[rr, i], precise[rr, j])
            dup[rr[same], j] = True
            double[rr[same | near], i] = True
            double[rr[near], j] = True
    ok = ok & ~dup
    # More than MAX_SOLUTIONS left: some are copies of one another (P3P has at most four
    # solutions) known too poorly to be merged above. Next to a repeated root, a candidate whose
    # polish stalled (on a complex pair that round-off made of the repeated root, or between
    # two roots 1e-7 .. 1e-3 apart) is known to about the square root of the working precision,
    # or is no root at all; the polished ones are roots of the inputs as given, four at most.
    # So rather than dropping the worst-ranked, which may be a solution of its own, merge the
    # closest pair with a stalled candidate in it until four remain (the closest pair of
    # polished roots if only those are left), keeping the polished root of the two if one is
    # (bearing errors at round-off, 1e-16, do not rank candidates), else the one with the
    # smaller bearing error, and flag it double_root.
    for n_ in np.nonzero(ok.sum(axis=1) > MAX_SOLUTIONS)[0]:
        live = list(np.nonzero(ok[n_])[0])  # columns in order of error
        while len(live) > MAX_SOLUTIONS:
            a, b = _closest_pair(dist[n_], precise[n_], live)
            if precise[n_, b] and not precise[n_, a]:
                a, b = b, a
            ok[n_, b] = False
            double[n_, a] = True
            live.remove(b)
    # compact valid ones to the front, keep at most 4
    order = np.argsort(~ok, axis=1, kind="stable")[:, :MAX_SOLUTIONS]
    if order.shape[1] < MAX_SOLUTIONS:
        pad = MAX_SOLUTIONS - order.shape[1]
        order = np.concatenate([order, np.repeat(order[:, :1], pad, axis=1)], axis=1)
        extra = np.zeros((len(ok), pad), bool)
    else:
        extra = None
    take = lambda a: np.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), 1)
    dist, ok, err, R, C, double = (take(a) for a in (dist, ok, err, R, C, double))
    if extra is not None:
        ok[:, -extra.shape[1]:] = False
    nan = np.where(ok, 0.0, np.nan)
    return BatchSolutions(R + nan[..., None, None], C + nan[..., None],
                          dist * prob.scale[:, None, None] + nan[..., None], ok, double & ok,
                          np.where(ok, err, np.nan))


# ---------------------------------------------------------------------------------------------
# The entry point
# ---------------------------------------------------------------------------------------------
#: check_problem's thresholds: shortest side / longest side (coincident points), twice the
#: triangle's area / longest side^2 (collinear points), 1 - cosine (identical bearings).
_COINCIDE, _COLLINEAR, _IDENTICAL = 1e-12, 1e-9, 1e-15
#: Batches from this size on are screened by compiled code before the numpy checks.
_SCREEN_FROM = 256


def check_problem(bearings_cam, points_world):
    """Validate inputs; return (bearings (N, 3, 3), points (N, 3, 3), batched), C-contiguous.

    Large batches first go through a compiled screen (:mod:`track._fast_checks`); the numpy
    checks below run where it cannot vouch for every row, and raise the errors.
    """
    B = check_bearings(bearings_cam)
    batched = B.ndim == 3
    P = np.asarray(points_world, dtype=float)
    if batched:
        if P.shape == (3, 3):
            P = np.broadcast_to(P, B.shape)
        if P.shape != B.shape:
            raise TrackError(f"points_world must have shape (3, 3) or {B.shape} to match "
                             f"bearings_cam {B.shape}, got {P.shape}")
        if not np.all(np.isfinite(P)):
            i = int(np.argwhere(~np.isfinite(P))[0, 0])
            raise TrackError(f"points_world[{i}] contains NaN or infinite values")
        B, P = np.ascontiguousarray(B), np.ascontiguousarray(P)
        if len(B) >= _SCREEN_FROM:
            from ._fast_checks import certainly_valid

            if certainly_valid(B, P, _COINCIDE, _COLLINEAR, _IDENTICAL):
                return B, P, batched
        sides = sides_of(P)
        scale = sides.max(axis=1)
        area2 = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
        bad = (scale == 0) | (sides.min(axis=1) <= _COINCIDE * scale) | \
            (area2 <= _COLLINEAR * scale**2)
        if np.any(bad):
            i = int(np.argmax(bad))
            check_control_points(P[i], name=f"points_world[{i}]")  # raises with the reason
    else:
        P = check_control_points(P)[None]
        B = B[None]
    # Coplanar bearings (I1 = 0: the camera in the control points' plane) are allowed (the
    # solvers then return what the limit allows); identical bearings are not.
    cos = cosines_from_bearings(B)
    if np.any(cos >= 1.0 - _IDENTICAL):
        i = int(np.argwhere(cos >= 1.0 - _IDENTICAL)[0, 0])
        raise TrackError(f"bearings_cam{'[%d]' % i if batched else ''}: two bearings are "
                         "identical; each control point needs its own direction")
    return np.ascontiguousarray(B), np.ascontiguousarray(P), batched


def solve_p3p(bearings_cam, points_world, method: str = "gao-chen", *, refine: bool = True):
    """All distinct real P3P solutions with positive depths.

    Parameters
    ----------
    bearings_cam : (3, 3) or (N, 3, 3) unit bearings, rows towards P1, P2, P3, camera frame.
    points_world : (3, 3) or (N, 3, 3) control points, rows P1, P2, P3, world frame (a (3, 3)
        array is shared by all N problems).
    method : ``"gao-chen"`` (default; compiled, :mod:`track.gao_chen_kernel`), ``"grunert"``,
        ``"opencv-p3p"``, ``"opencv-ap3p"`` or ``"poselib"`` (the last three are the peers of
        :mod:`track.peers`).
    refine : Newton-polish the algebraic solutions on system (1) (algebraic methods only).

    Returns
    -------
    For (3, 3) input: ``list[Pose]`` (flag ``"double_root"`` on a repeated solution).
    For (N, 3, 3) input: :class:`BatchSolutions` with (N, 4, ...) arrays and a ``valid`` mask.
    """
    if method not in METHODS:
        raise TrackError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    B, P, batched = check_problem(bearings_cam, points_world)
    with np.errstate(all="ignore"):  # NaN marks a component that yields nothing
        out = _solve(method, B, P, refine)
    return out if batched else out.poses(0)


def _solve(method, B, P, refine, *, compiled=True):
    """Checked (N, 3, 3) bearings B and points P -> :class:`BatchSolutions`.

    Gao & Chen runs compiled (:mod:`track.gao_chen_kernel`) unless ``compiled=False``; the rows
    the kernel flags take the numpy path below, which is the whole solver for the other
    methods and for ``compiled=False``.
    """
    if method == "gao-chen" and compiled:
        from .gao_chen_kernel import solve_batch

        out, full = solve_batch(B, P, refine)
        rows = np.nonzero(full)[0]
        if len(rows):
            more = _solve(method, B[rows], P[rows], refine, compiled=False)
            for f in _FIELDS:
                getattr(out, f)[rows] = getattr(more, f)
        return out
    if method in ("gao-chen", "grunert"):
        prob = Problem.from_cosines_and_sides(cosines_from_bearings(B), sides_of(P))
        if method == "gao-chen":
            from .gao_chen import gao_chen_distances as solve
        else:
            from .grunert import grunert_distances as solve
        dist, ok, extra = solve(prob)
        out = finish(dist, ok, prob, B, P, refine=refine, extra=extra,
                     polish=method == "gao-chen")
    else:
        from .peers import solve_peer
        out = solve_peer(method, B, P)
    return out
