"""Real roots of quartics: Ferrari's method, with the companion matrix where it loses a root.

The quartics of :mod:`track.solvers.gao_chen` (TS1's f1 in w = x^2) and
:mod:`track.solvers.grunert` (in v = s3 / s1); coefficients (..., 5), highest power first.
"""

from __future__ import annotations

import numpy as np

from .tolerances import TOLERANCES as TOL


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
    real = disc >= -TOL.quad_tol * scale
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
        bad = np.any((real & ~(np.abs(f) <= TOL.ferrari_check * size)) | (~real & (imag == 0)),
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
    lead = np.where(a[:, 0] != 0, a[:, 0], TOL.tiny)
    Cm = np.zeros((M, 4, 4))
    Cm[:, 0, :] = -a[:, 1:] / lead[:, None]
    Cm[:, 1, 0] = Cm[:, 2, 1] = Cm[:, 3, 2] = 1.0
    ev = np.linalg.eigvals(Cm)
    ev = ev[np.arange(M)[:, None], np.argsort(np.abs(ev.imag), axis=1, kind="stable")]
    real = np.abs(ev.imag) <= TOL.companion_real * np.maximum(np.abs(ev), TOL.tiny)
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
