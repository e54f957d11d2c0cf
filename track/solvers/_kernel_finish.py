"""The compiled back end for one problem of Gao & Chen (:mod:`track.solvers.gao_chen_kernel`)
and Grunert (:mod:`track.solvers.grunert`, which refines its candidates first and skips the
polish).

Candidate distances (normalised units) -> Newton refinement on system (1), more steps where it
converges slowly; next to a repeated root (sigma_min(J) small) the polish against the inputs as
given, in double-double (:mod:`track.solvers.precise`); reality conditions (2); poses from the
orthonormal frames of the two triangles and bearing errors; acceptance; deduplication in order of
error with the ``double_root`` flag; the merge of candidates beyond four; padding to four.
``tol`` is :data:`track.solvers.tolerances.TOLERANCES`.
"""

from __future__ import annotations

import math

import numba
from numba.extending import register_jitable

from . import precise as _pc
from ._kernel_roots import _OPTS, _absmax3, _finite3, _nanmax
from .problem import law_of_cosines

# track.solvers.precise and system (1) compiled into the kernel as they are (the functions call
# one another by their names, which numba then resolves to their compiled versions)
register_jitable(error_model="numpy")(law_of_cosines)
for _name in ("two_sum", "fast_two_sum", "split", "two_prod", "dd_add", "dd_mul", "dd_div",
              "dd_sqrt", "dd_dot", "dd_cosine", "_dd_add_square", "dd_squared_distance", "_law",
              "dd_residual", "half_jacobian", "newton_correction", "singularity"):
    register_jitable(error_model="numpy")(getattr(_pc, _name))
_dd_cosine, _dd_squared_distance, _dd_residual = _pc.dd_cosine, _pc.dd_squared_distance, \
    _pc.dd_residual
_half_jacobian, _newton_correction, _singularity = _pc.half_jacobian, _pc.newton_correction, \
    _pc.singularity


# ---------------------------------------------------------------------------------------------
# The back end for one problem
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _push(cand, n, x, y, z, back):
    """Append (x, y, z) permuted back (new[i] = old[back[i]]) if finite; returns the count."""
    if not _finite3(x, y, z):
        return n
    for i in range(3):
        k = back[i]
        cand[n, i] = x if k == 0 else (y if k == 1 else z)
    return n + 1


@numba.njit(**_OPTS)
def _refine(x, y, z, p, q, r, a2, b2, c2, steps, roundoff, backtrack):
    """Newton steps on system (1) for one candidate, each kept only where it lowers the residual
    (trying the step lengths of ``backtrack``); stops at ``roundoff`` * (x^2 + y^2 + z^2)."""
    F0_, F1_, F2_ = law_of_cosines(x, y, z, p, q, r, a2, b2, c2)
    for _ in range(steps):
        F0 = _absmax3(F0_, F1_, F2_)
        if not F0 > roundoff * (x ** 2 + y ** 2 + z ** 2):
            break
        j01, j02, j10, j12, j20, j21, det = _half_jacobian(x, y, z, p, q, r)
        dx, dy, dz = _newton_correction(j01, j02, j10, j12, j20, j21, det, F0_, F1_, F2_)
        taken = False
        for alpha in backtrack:
            nx, ny, nz = x - alpha * dx, y - alpha * dy, z - alpha * dz
            G0, G1, G2 = law_of_cosines(nx, ny, nz, p, q, r, a2, b2, c2)
            if _absmax3(G0, G1, G2) < F0:
                x, y, z, F0_, F1_, F2_ = nx, ny, nz, G0, G1, G2
                taken = True
                break
        if not taken:  # the next step would start from the same point and fail the same way
            break
    return x, y, z


@numba.njit(**_OPTS)
def _refine_candidate(x, y, z, p, q, r, a2, b2, c2, tol):
    """``refine_steps`` Newton steps (:func:`_refine`), then ``slow_steps`` more where the residual
    is between ``slow_lo`` and ``slow_hi`` (near a repeated root Newton converges only linearly).
    Returns (x, y, z, F), F the residual's largest magnitude."""
    x, y, z = _refine(x, y, z, p, q, r, a2, b2, c2, tol.refine_steps, tol.roundoff,
                      tol.backtrack)
    F0, F1, F2 = law_of_cosines(x, y, z, p, q, r, a2, b2, c2)
    F = _absmax3(F0, F1, F2)
    if F > tol.slow_lo and F < tol.slow_hi:
        x, y, z = _refine(x, y, z, p, q, r, a2, b2, c2, tol.slow_steps, tol.roundoff,
                          tol.backtrack)
        F0, F1, F2 = law_of_cosines(x, y, z, p, q, r, a2, b2, c2)
        F = _absmax3(F0, F1, F2)
    return x, y, z, F


@numba.njit(**_OPTS)
def _precise_parameters(b, P, scale, pp):
    """p, q, r, a^2, b^2, c^2 of one problem as pairs hi + lo to about 32 digits, into pp (12,):
    the cosines between the given bearings b (3, 3) and the squared sides of the given points
    P (3, 3) over scale^2 (:mod:`track.solvers.precise`)."""
    k = 0
    for i, j in ((1, 2), (2, 0), (0, 1)):
        pp[k], pp[k + 1] = _dd_cosine(b[i, 0], b[i, 1], b[i, 2], b[j, 0], b[j, 1], b[j, 2])
        k += 2
    for i, j in ((1, 2), (2, 0), (0, 1)):
        pp[k], pp[k + 1] = _dd_squared_distance(P[i, 0], P[i, 1], P[i, 2], P[j, 0], P[j, 1],
                                                P[j, 2], scale)
        k += 2


@numba.njit(**_OPTS)
def _polish(x, y, z, pp, steps, tol, backtrack):
    """Newton steps on system (1) next to a repeated root against the precise parameters pp:
    residuals in double-double, so the steps converge to the root of the inputs as given. A step
    is kept by Deuflhard's natural monotonicity test, ||J^-1 F(x - a s)|| <= (1 - a / 4) ||s||
    (the residual test rejects the long, good steps along the weak direction there). Stops on
    a correction below ``tol`` of the distances (converged), when no step length passes or
    after ``steps``. Returns (x, y, z, converged)."""
    F0, F1, F2 = _dd_residual(x, y, z, pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7],
                              pp[8], pp[9], pp[10], pp[11])
    for _ in range(steps):
        j01, j02, j10, j12, j20, j21, det = _half_jacobian(x, y, z, pp[0], pp[2], pp[4])
        dx, dy, dz = _newton_correction(j01, j02, j10, j12, j20, j21, det, F0, F1, F2)
        ns = _absmax3(dx, dy, dz)
        if ns <= tol * _absmax3(x, y, z):
            return x, y, z, True
        taken = False
        for alpha in backtrack:
            nx, ny, nz = x - alpha * dx, y - alpha * dy, z - alpha * dz
            G0, G1, G2 = _dd_residual(nx, ny, nz, pp[0], pp[1], pp[2], pp[3], pp[4], pp[5],
                                      pp[6], pp[7], pp[8], pp[9], pp[10], pp[11])
            ex, ey, ez = _newton_correction(j01, j02, j10, j12, j20, j21, det, G0, G1, G2)
            if _absmax3(ex, ey, ez) <= (1 - alpha / 4) * ns:
                x, y, z, F0, F1, F2 = nx, ny, nz, G0, G1, G2
                taken = True
                break
        if not taken:
            break
    return x, y, z, False


@numba.njit(**_OPTS)
def _unit(u0, u1, u2):
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    return u0 / n, u1 / n, u2 / n


@numba.njit(**_OPTS)
def _cross(u0, u1, u2, v0, v1, v2):
    return u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0


@numba.njit(**_OPTS)
def _frame(X, Y, Z):
    """Orthonormal frame of a triangle (rows X, Y, Z of 3 values each): columns e1 along X Y,
    e3 normal to the triangle, e2 = e3 x e1; returns them as 9 values."""
    e10, e11, e12 = _unit(Y[0] - X[0], Y[1] - X[1], Y[2] - X[2])
    c0, c1, c2 = _cross(e10, e11, e12, Z[0] - X[0], Z[1] - X[1], Z[2] - X[2])
    e30, e31, e32 = _unit(c0, c1, c2)
    e20, e21, e22 = _cross(e30, e31, e32, e10, e11, e12)
    return e10, e11, e12, e20, e21, e22, e30, e31, e32


@numba.njit(**_OPTS)
def _pose_error(d0, d1, d2, b, P, Fw, R, C):
    """Pose (R (3, 3), C (3,) written) from world-unit distances along the bearings b (3, 3),
    control points P (3, 3) with frame Fw: R maps the frame of the triangle built by the
    distances along the bearings onto Fw (exact when the distances solve system (1)). Returns the
    largest bearing error (radians), as :func:`track.solvers.solutions.bearing_errors`."""
    X0 = (d0 * b[0, 0], d0 * b[0, 1], d0 * b[0, 2])
    X1 = (d1 * b[1, 0], d1 * b[1, 1], d1 * b[1, 2])
    X2 = (d2 * b[2, 0], d2 * b[2, 1], d2 * b[2, 2])
    Fc = _frame(X0, X1, X2)
    for i in range(3):
        for j in range(3):  # R = Fw Fc^T
            R[i, j] = Fw[i] * Fc[j] + Fw[3 + i] * Fc[3 + j] + Fw[6 + i] * Fc[6 + j]
    for i in range(3):
        C[i] = P[0, i] - (R[i, 0] * X0[0] + R[i, 1] * X0[1] + R[i, 2] * X0[2])
    err = -math.inf
    for m in range(3):
        g0, g1, g2 = P[m, 0] - C[0], P[m, 1] - C[1], P[m, 2] - C[2]
        v0, v1, v2 = _unit(R[0, 0] * g0 + R[1, 0] * g1 + R[2, 0] * g2,
                           R[0, 1] * g0 + R[1, 1] * g1 + R[2, 1] * g2,
                           R[0, 2] * g0 + R[1, 2] * g1 + R[2, 2] * g2)
        c0, c1, c2 = _cross(v0, v1, v2, b[m, 0], b[m, 1], b[m, 2])
        sin = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        cos = v0 * b[m, 0] + v1 * b[m, 1] + v2 * b[m, 2]
        # atan2(sin, cos); below 1e-8 rad it is sin / cos to within an ulp or two (the next
        # term is 3e-17 of it), and costs a division instead of a libm call
        ang = sin / cos if (cos > 0 and sin < 1e-8 * cos) else math.atan2(sin, cos)
        err = _nanmax(err, ang)
    return err


@numba.njit(**_OPTS)
def _finish(cand, n, wide, prm, b, P, refine, tol, work, Rb, Cb, order,
            flags, pp, oR, oC, oD, oV, oDR, oE):
    """The back end (module docstring) for one problem's n finite candidates cand (n, 3)
    (normalised units); ``wide``: more than four candidates, so those with a residual above
    ``prefilter`` of x^2 + y^2 + z^2 are dropped first. Writes the padded outputs."""
    p, q, r, a2, b2, c2, scale = prm
    Fw = _frame(P[0], P[1], P[2])
    have_pp = False
    m = 0
    for k in range(n):
        x, y, z = cand[k, 0], cand[k, 1], cand[k, 2]
        if wide:
            F0, F1, F2 = law_of_cosines(x, y, z, p, q, r, a2, b2, c2)
            if not _absmax3(F0, F1, F2) < tol.prefilter * (x * x + y * y + z * z):
                continue
        precise = False
        if refine:
            x, y, z, F = _refine_candidate(x, y, z, p, q, r, a2, b2, c2, tol)
            if F < tol.slow_hi and _singularity(x, y, z, p, q, r) <= tol.near_singular:
                if not have_pp:
                    _precise_parameters(b, P, scale, pp)
                    have_pp = True
                x, y, z, precise = _polish(x, y, z, pp, tol.polish_steps, tol.polish_tol,
                                           tol.backtrack)
        if not (_finite3(x, y, z) and x > 0 and y > 0 and z > 0):  # reality conditions (2)
            continue
        err = _pose_error(x * scale, y * scale, z * scale, b, P, Fw, Rb[m], Cb[m])
        if not (math.isfinite(err) and err <= tol.accept):
            continue
        work[m, 0], work[m, 1], work[m, 2], work[m, 3] = x, y, z, err
        work[m, 4] = 1.0 if precise else 0.0
        # stable insertion by error
        i = m
        while i > 0 and work[order[i - 1], 3] > err:
            order[i] = order[i - 1]
            i -= 1
        order[i] = m
        m += 1
    # deduplicate in order of error: flags bit 1 = repeats a better one, bit 2 = double root.
    # Within ``dedup`` a candidate repeats a better one, unless both are polished roots more than
    # ``precise_dedup`` of their size apart: two distinct roots of a nearly repeated root (1e-8
    # apart in distances can be 1e-6 apart in pose), both kept and flagged
    live = 0
    for jj in range(m):
        j = order[jj]
        flags[j] = 0
        for ii in range(jj):
            i = order[ii]
            if flags[i] & 1:
                continue
            diff = _absmax3(work[i, 0] - work[j, 0], work[i, 1] - work[j, 1],
                            work[i, 2] - work[j, 2])
            if diff <= tol.dedup:
                size = _nanmax(_absmax3(work[i, 0], work[i, 1], work[i, 2]),
                               _absmax3(work[j, 0], work[j, 1], work[j, 2]))
                if not (work[i, 4] != 0 and work[j, 4] != 0) or \
                        diff <= tol.precise_dedup * size:
                    flags[j] |= 1
                else:
                    flags[j] |= 2
                flags[i] |= 2
        if not flags[j] & 1:
            live += 1
    # More than four left: copies known too poorly to merge above (a candidate whose polish
    # stalled next to a repeated root is known to about the square root of the precision).
    # Merge the closest pair with a stalled candidate in it (of polished ones if only those are
    # left) until four remain, keeping the polished one, else the smaller error, flagged.
    while live > oV.shape[0]:
        stalled = False
        for ii in range(m):
            i = order[ii]
            if not flags[i] & 1 and work[i, 4] == 0:
                stalled = True
        best = math.inf
        a = bb = -1
        for ii in range(m):
            i = order[ii]
            if flags[i] & 1:
                continue
            for kk in range(ii + 1, m):
                k = order[kk]
                if flags[k] & 1 or (stalled and work[i, 4] != 0 and work[k, 4] != 0):
                    continue
                d = _absmax3(work[i, 0] - work[k, 0], work[i, 1] - work[k, 1],
                             work[i, 2] - work[k, 2])
                if d < best or a < 0:
                    best, a, bb = d, i, k
        if work[bb, 4] != 0 and work[a, 4] == 0:
            a, bb = bb, a
        flags[bb] |= 1
        flags[a] |= 2
        live -= 1
    slot = 0
    for jj in range(m):
        j = order[jj]
        if flags[j] & 1 or slot >= oV.shape[0]:
            continue
        for i in range(3):
            for k in range(3):
                oR[slot, i, k] = Rb[j, i, k]
            oC[slot, i] = Cb[j, i]
            oD[slot, i] = work[j, i] * scale
        oV[slot] = True
        oDR[slot] = (flags[j] & 2) != 0
        oE[slot] = work[j, 3]
        slot += 1
    for s in range(slot, oV.shape[0]):
        for i in range(3):
            for k in range(3):
                oR[s, i, k] = math.nan
            oC[s, i] = math.nan
            oD[s, i] = math.nan
        oV[s] = False
        oDR[s] = False
        oE[s] = math.nan
