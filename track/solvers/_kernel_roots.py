"""The compiled kernels' scalar helpers and quartic roots (:mod:`track.solvers.gao_chen_kernel`,
:mod:`track.solvers.grunert`).

One quartic k0 w^4 + ... + k4 at a time (TS1's f1 in w = x^2, Grunert's in v = s3 / s1):
Ferrari's method (:func:`_ferrari`), with the companion matrix's eigenvalues (EISPACK's balancing
and double-shift QR) where Ferrari's residual check fails (:func:`_roots`); ``tol`` is
:data:`track.solvers.tolerances.TOLERANCES`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# IEEE semantics (x / 0 gives inf or NaN, no exceptions). The compiled code allocates nothing
# (its scratch arrays come from Python, see _scratch) and every array it is given outlives it,
# so it is compiled without numba's reference counting (``_nrt=False``): otherwise each call
# increments and decrements the counts of its array arguments, atomically, on counters the
# threads share, which took a third of the time.
_OPTS = dict(nogil=True, error_model="numpy", _nrt=False)


# ---------------------------------------------------------------------------------------------
# Scalar helpers with numpy's semantics (NaN propagates through maximum / minimum)
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _nanmax(u, v):
    if u != u or v != v:
        return math.nan
    return u if u >= v else v


@numba.njit(**_OPTS)
def _nanmin(u, v):
    if u != u or v != v:
        return math.nan
    return u if u <= v else v


@numba.njit(**_OPTS)
def _absmax3(u, v, w):
    return _nanmax(_nanmax(abs(u), abs(v)), abs(w))


@numba.njit(**_OPTS)
def _finite3(x, y, z):
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


# ---------------------------------------------------------------------------------------------
# Quartic roots of one polynomial
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _cubic_largest_real_root(a, b, c):
    """Largest real root of s^3 + a s^2 + b s + c: Cardano with the non-cancelling cube root
    where there is one real root, else the trigonometric form; polished by Newton steps."""
    p = b - a * a / 3.0
    # cubes by pow (x ** 3 compiles to two products, a rounding apart: near a double root the
    # largest root moves by the square root of that)
    q = 2.0 * math.pow(a, 3.0) / 27.0 - a * b / 3.0 + c
    D = (q / 2.0) ** 2 + math.pow(p / 3.0, 3.0)
    if D > 0:
        sq = math.sqrt(_nanmax(D, 0.0))
        u = np.cbrt(-q / 2.0 - (sq if q >= 0 else -sq))
        s = u - p / (3.0 * u) if u != 0.0 else 0.0
    else:
        rad = math.sqrt(-_nanmin(p, 0.0) / 3.0)
        arg = -q / (2.0 * math.pow(rad, 3.0)) if rad > 0 else 0.0
        arg = _nanmin(_nanmax(arg, -1.0), 1.0)
        s = 2.0 * rad * math.cos(math.acos(arg) / 3.0)
    s = s - a / 3.0
    for _ in range(2):  # Newton polish (the largest root is simple unless the cubic is a cube)
        f = ((s + a) * s + b) * s + c
        df = (3.0 * s + 2.0 * a) * s + b
        step = f / df if abs(df) > 0 else 0.0
        if not (math.isfinite(step) and step != 0.0):
            break  # s stays: so would the next step
        s = s - step
    return s


@numba.njit(**_OPTS)
def _quadratic_roots(beta, gamma, quad_tol):
    """Roots of t^2 + beta t + gamma: (t1, t2, real, imag), near-zero negative discriminants
    clamped (a double root is real); a complex pair gives its real part twice and ``imag`` its
    imaginary part."""
    disc = beta * beta - 4.0 * gamma
    scale = beta * beta + 4.0 * abs(gamma)
    real = disc >= -quad_tol * scale
    imag = 0.5 * math.sqrt(_nanmax(-disc, 0.0))
    if not real:
        return -0.5 * beta, -0.5 * beta, False, imag
    sq = math.sqrt(_nanmax(disc, 0.0))
    qq = -0.5 * (beta + (sq if beta >= 0 else -sq))
    return qq, (gamma / qq if qq != 0 else 0.0), True, imag


@numba.njit(**_OPTS)
def _poly(k0, k1, k2, k3, k4, w):
    return (((k0 * w + k1) * w + k2) * w + k3) * w + k4


@numba.njit(**_OPTS)
def _ferrari(k0, k1, k2, k3, k4, tol, w, real, imag):
    """Ferrari's roots of k0 w^4 + ... + k4 into w (real parts), real, imag (|imaginary parts|)
    (4,), solved in 1 / w where |k0| < |k4| and real ones polished by Newton steps; True where
    the residual check sends the polynomial to the companion matrix (Ferrari's depressing shift
    cancels the small roots when the roots spread over many orders of magnitude)."""
    if abs(k0) < abs(k4):  # solve in u = 1 / w
        c0, c1, c2, c3, c4 = k4, k3, k2, k1, k0
        rev = True
    else:
        c0, c1, c2, c3, c4 = k0, k1, k2, k3, k4
        rev = False
    b, c, d, e = c1 / c0, c2 / c0, c3 / c0, c4 / c0
    b2 = b * b
    P = c - 3.0 * b2 / 8.0
    Q = d - b * c / 2.0 + b2 * b / 8.0
    R = e - b * d / 4.0 + b2 * c / 16.0 - 3.0 * b2 * b2 / 256.0
    m = _cubic_largest_real_root(-P / 2.0, -R, P * R / 2.0 - Q * Q / 8.0)
    s2 = _nanmax(2.0 * m - P, 0.0)
    k2_ = _nanmax(m * m - R, 0.0)
    if s2 >= k2_:
        sigma = math.sqrt(s2)
        kappa = Q / (2.0 * sigma) if sigma > 0 else 0.0
    else:
        kappa = (1.0 if Q >= 0 else -1.0) * math.sqrt(k2_)
        sigma = Q / (2.0 * kappa) if kappa != 0 else 0.0
    t1, t2, r1, i1 = _quadratic_roots(-sigma, m + kappa, tol.quad_tol)
    t3, t4, r2, i2 = _quadratic_roots(sigma, m - kappa, tol.quad_tol)
    shift = b / 4.0
    w[0], w[1], w[2], w[3] = t1 - shift, t2 - shift, t3 - shift, t4 - shift
    real[0], real[1], real[2], real[3] = r1, r1, r2, r2
    imag[0], imag[1], imag[2], imag[3] = i1, i1, i2, i2
    bad = False
    for j in range(4):
        x = w[j]
        if rev:
            mod2 = x * x + imag[j] * imag[j]
            imag[j] = imag[j] / mod2
            x = x / mod2
        if real[j]:
            # two Newton steps on the quartic as given, each kept where |f| drops (a step not
            # kept would be repeated unchanged: stop); f stays the value at x
            f = _poly(k0, k1, k2, k3, k4, x)
            for _ in range(2):
                df = ((4.0 * k0 * x + 3.0 * k1) * x + 2.0 * k2) * x + k3
                new = x - f / df
                fn = _poly(k0, k1, k2, k3, k4, new)
                if not (math.isfinite(fn) and abs(fn) < abs(f)):
                    break
                x, f = new, fn
            real[j] = math.isfinite(x)
        w[j] = x
        if real[j]:
            ax = abs(x)
            size = (((abs(k0) * ax + abs(k1)) * ax + abs(k2)) * ax + abs(k3)) * ax + abs(k4)
            if not (abs(f) <= tol.ferrari_check * size):
                bad = True
        elif imag[j] == 0:
            bad = True
    return bad


@numba.njit(**_OPTS)
def _balance(H):
    """Balance the (4, 4) matrix H in place by powers of 2 (EISPACK's BALANC, scaling only)."""
    done = False
    while not done:
        done = True
        for i in range(4):
            c = 0.0
            r = 0.0
            for j in range(4):
                if j != i:
                    c += abs(H[j, i])
                    r += abs(H[i, j])
            if c == 0.0 or r == 0.0:
                continue
            g = r / 2.0
            f = 1.0
            s = c + r
            while c < g:
                f *= 2.0
                c *= 4.0
            g = r * 2.0
            while c >= g:
                f /= 2.0
                c /= 4.0
            if (c + r) / f < 0.95 * s:
                done = False
                for j in range(4):
                    H[i, j] /= f
                    H[j, i] *= f


@numba.njit(**_OPTS)
def _hessenberg_eigenvalues(H, wr, wi):
    """Eigenvalues (wr + i wi) of the (4, 4) upper Hessenberg matrix H (destroyed) by Francis'
    double-shift QR (EISPACK's HQR); False where it does not converge."""
    nn = 4
    n = nn - 1
    eps = 2.0 ** -52
    exshift = 0.0
    norm = 0.0
    for i in range(nn):
        for j in range(max(i - 1, 0), nn):
            norm += abs(H[i, j])
    it = 0
    total = 0
    while n >= 0:
        l = n  # noqa: E741 - EISPACK's name
        while l > 0:
            s = abs(H[l - 1, l - 1]) + abs(H[l, l])
            if s == 0.0:
                s = norm
            if abs(H[l, l - 1]) < eps * s:
                break
            l -= 1
        if l == n:  # one root
            wr[n] = H[n, n] + exshift
            wi[n] = 0.0
            n -= 1
            it = 0
        elif l == n - 1:  # two roots
            w = H[n, n - 1] * H[n - 1, n]
            p = (H[n - 1, n - 1] - H[n, n]) / 2.0
            q = p * p + w
            z = math.sqrt(abs(q))
            x = H[n, n] + exshift
            if q >= 0:
                z = p + z if p >= 0 else p - z
                wr[n - 1] = x + z
                wr[n] = x - w / z if z != 0.0 else x + z
                wi[n - 1] = 0.0
                wi[n] = 0.0
            else:
                wr[n - 1] = x + p
                wr[n] = x + p
                wi[n - 1] = z
                wi[n] = -z
            n -= 2
            it = 0
        else:
            x = H[n, n]
            y = H[n - 1, n - 1]
            w = H[n, n - 1] * H[n - 1, n]
            if it == 10:  # exceptional shifts
                exshift += x
                for i in range(n + 1):
                    H[i, i] -= x
                s = abs(H[n, n - 1]) + abs(H[n - 1, n - 2])
                x = y = 0.75 * s
                w = -0.4375 * s * s
            if it == 30:
                s = (y - x) / 2.0
                s = s * s + w
                if s > 0:
                    s = math.sqrt(s)
                    if y < x:
                        s = -s
                    s = x - w / ((y - x) / 2.0 + s)
                    for i in range(n + 1):
                        H[i, i] -= s
                    exshift += s
                    x = y = w = 0.964
            it += 1
            total += 1
            if total > 30 * max(10, nn):  # LAPACK's limit
                return False
            # two consecutive small subdiagonal elements
            m = n - 2
            while True:
                z = H[m, m]
                r = x - z
                s = y - z
                p = (r * s - w) / H[m + 1, m] + H[m, m + 1]
                q = H[m + 1, m + 1] - z - r - s
                r = H[m + 2, m + 1]
                s = abs(p) + abs(q) + abs(r)
                p /= s
                q /= s
                r /= s
                if m == l:
                    break
                if abs(H[m, m - 1]) * (abs(q) + abs(r)) < \
                        eps * (abs(p) * (abs(H[m - 1, m - 1]) + abs(z) + abs(H[m + 1, m + 1]))):
                    break
                m -= 1
            for i in range(m + 2, n + 1):
                H[i, i - 2] = 0.0
                if i > m + 2:
                    H[i, i - 3] = 0.0
            # double QR step on rows l..n, columns m..n
            for k in range(m, n):
                notlast = k != n - 1
                if k != m:
                    p = H[k, k - 1]
                    q = H[k + 1, k - 1]
                    r = H[k + 2, k - 1] if notlast else 0.0
                    x = abs(p) + abs(q) + abs(r)
                    if x == 0.0:
                        continue
                    p /= x
                    q /= x
                    r /= x
                s = math.sqrt(p * p + q * q + r * r)
                if p < 0:
                    s = -s
                if s == 0:
                    continue
                if k != m:
                    H[k, k - 1] = -s * x
                elif l != m:
                    H[k, k - 1] = -H[k, k - 1]
                p = p + s
                x = p / s
                y = q / s
                z = r / s
                q = q / p
                r = r / p
                for j in range(k, n + 1):
                    p = H[k, j] + q * H[k + 1, j]
                    if notlast:
                        p = p + r * H[k + 2, j]
                        H[k + 2, j] -= p * z
                    H[k, j] -= p * x
                    H[k + 1, j] -= p * y
                for i in range(l, min(n, k + 3) + 1):
                    p = x * H[i, k] + y * H[i, k + 1]
                    if notlast:
                        p = p + z * H[i, k + 2]
                        H[i, k + 2] -= p * r
                    H[i, k] -= p
                    H[i, k + 1] -= p * q
    return True


@numba.njit(**_OPTS)
def _companion(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag):
    """The roots of one quartic as :func:`_ferrari` returns them, by the eigenvalues of its
    balanced companion matrix (:func:`_hessenberg_eigenvalues`; H (4, 4) and ev (2, 4) are
    scratch), ordered by |imaginary part|; False where they fail."""
    lead = k0 if k0 != 0 else tol.tiny
    H[:, :] = 0.0
    H[0, 0], H[0, 1], H[0, 2], H[0, 3] = -k1 / lead, -k2 / lead, -k3 / lead, -k4 / lead
    H[1, 0] = H[2, 1] = H[3, 2] = 1.0
    for j in range(4):
        if not math.isfinite(H[0, j]):
            return False
    _balance(H)
    wr, wi = ev[0], ev[1]
    if not _hessenberg_eigenvalues(H, wr, wi):
        return False
    # order by |imaginary part| (stable)
    for j in range(4):
        w[j], imag[j] = wr[j], wi[j]
        i = j
        while i > 0 and abs(imag[i - 1]) > abs(wi[j]):
            w[i], imag[i] = w[i - 1], imag[i - 1]
            i -= 1
        w[i], imag[i] = wr[j], wi[j]
    for j in range(4):
        real[j] = abs(imag[j]) <= tol.companion_real * _nanmax(math.hypot(w[j], imag[j]),
                                                                 tol.tiny)
        imag[j] = 0.0 if real[j] else abs(imag[j])
        x = w[j]
        for _ in range(2):
            f = _poly(k0, k1, k2, k3, k4, x)
            df = ((4 * k0 * x + 3 * k1) * x + 2 * k2) * x + k3
            new = x - f / df
            fn = _poly(k0, k1, k2, k3, k4, new)
            if real[j] and math.isfinite(fn) and abs(fn) < abs(f):
                x = new
        w[j] = x
    return True


@numba.njit(**_OPTS)
def _roots(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag):
    """Real roots of one quartic into w, real, imag (4,): Ferrari, or the companion matrix where
    Ferrari's residual check fails. False where the latter fails too."""
    if _ferrari(k0, k1, k2, k3, k4, tol, w, real, imag):
        return _companion(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag)
    return True
