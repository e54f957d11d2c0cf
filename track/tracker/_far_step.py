"""One frame of the filter, compiled whole, for the tracks that hold a single hypothesis far
from the danger cylinder: the common case, and the one where the filter's answer is
basic-iteration's.

For such a track the frame needs none of the branch machinery of :mod:`track.tracker.filter`
(no lock point, exit candidates or algebraic solutions start near a prediction outside the band,
the posterior along u is not profiled, a single row is kept with weight one), so the whole frame
is one pass over the rows here:

- the cosines of the bearings (:func:`track.conventions.cosines_from_bearings`), their
  covariance (:func:`track.tracker.update.cosine_covariance`) and its inverse;
- the prediction (:meth:`track.tracker.motion.ConstantVelocity.predict`);
- the MAP position and the Kalman moments (:func:`track.tracker._kernels.map_position_rows`,
  :func:`track.tracker._kernels.update_rows`), and the manoeuvre's retry
  (:func:`track.tracker.update.manoeuvre`) where the prior does not explain the frame;
- the new state (one hypothesis, weight one), the estimate's world position and covariance,
  and the orientation from the bearings (:func:`track.tracker.orientation.rotation_components`,
  compiled as it is written).

Each step is the filter's own: the same kernels, and the numpy expressions written out in the
order numpy evaluates them, so a track gives the same bits on either path (a test checks it).
A row that turns out not to be such a case (a prediction or posterior within the band, a
manoeuvre within it, bearings in the control points' plane, a non-finite result) is flagged and
the filter steps it on the general path instead, from the same state.
"""

from __future__ import annotations

import math
from pathlib import Path

import numba
import numpy as np
from numba.extending import overload

from .. import _numba_cache, _ops
from ..conventions import UNIT_TOLERANCE
from . import _kernels
from . import orientation
from ._kernels import _OPTS, Constants, _inv3, map_position_rows, update_rows

#: Source files whose functions this kernel compiles in, relative to track/.
COMPILED_SOURCES = ("tracker/_far_step.py", "tracker/orientation.py") + _kernels.COMPILED_SOURCES

_numba_cache.drop_stale_cache("_far_step", COMPILED_SOURCES, Path(__file__).parent.parent,
                              Path(__file__).parent / "__pycache__")


@overload(_ops.maximum, jit_options=dict(error_model="numpy"))
def _maximum(a, b):
    return lambda a, b: a if a >= b else b


# The orientation from the bearings, compiled as it is written (on floats): its helpers get
# compiled overloads, as track._ops's do.
@overload(orientation._triad, jit_options=dict(error_model="numpy"))
def _triad(a, b, c):
    return orientation._triad


@overload(orientation._towards, jit_options=dict(error_model="numpy"))
def _towards(p, C):
    return orientation._towards


@overload(orientation._roll_terms, jit_options=dict(error_model="numpy"))
def _roll_terms(b, u, e2, e3, a2, a3):
    return orientation._roll_terms


_rotation = numba.njit(inline="always", error_model="numpy")(orientation.rotation_components)


@numba.njit(inline="always", error_model="numpy")
def _dot3(a, b):
    """a . b for 3-vectors summed as numpy's einsum does: (a0 b0 + a2 b2) + a1 b1."""
    return (a[0] * b[0] + a[2] * b[2]) + a[1] * b[1]


@numba.njit(inline="always", error_model="numpy")
def _off_band(x, y, band):
    """Whether the canonical point (x, y, .) lies more than ``band`` from the cylinder."""
    return abs(math.hypot(x, y) - 1.0) > band


def model_rows(motion, sigma2, iterations, band, test, surprise) -> np.ndarray:
    """:func:`far_rows`'s ``model`` (13, 6): the process noise Q (rows 0-5), what a manoeuvre
    adds to it (rows 6-11), and row 12 the bearing variance, the Gauss-Newton iterations, the
    band, the manoeuvre's prior probability, the MAP cost above which it is tried, and the cost
    above which the next frame tries every algebraic solution."""
    out = np.zeros((13, 6))
    out[:6], out[6:12] = motion.Q, motion.Q_manoeuvre_extra
    out[12] = sigma2, iterations, band, motion.manoeuvre_probability, test, surprise
    return out


def geometry_rows(cylinder, points_world) -> np.ndarray:
    """:func:`far_rows`'s ``geometry`` (13, 3): the cylinder's R_can_world (rows 0-2), centre
    (row 3) and radius (row 4, first entry), the control points (rows 5-7), and the canonical
    constants of :class:`track.tracker._kernels.Constants` in their order (rows 8-12)."""
    out = np.zeros((13, 3))
    out[:3], out[3], out[4, 0] = cylinder.R_can_world, cylinder.center_world, cylinder.radius
    out[5:8] = points_world
    out[8:13] = np.reshape(_kernels.constants(cylinder.canonical), (5, 3))
    return out


@numba.njit(**_OPTS)
def far_rows(idx, state_mean, state_cov, B, model, geometry, new_mean, new_cov, new_prior_m,
             new_prior_P, new_logw, new_parent, new_surprised, pose, ok):
    """One frame for the single-hypothesis tracks idx (K,) of a filter's state (mean (N, H, 6),
    cov (N, H, 6, 6), the hypothesis in slot 0) with bearings B (N, 3, 3), under the filter's
    ``model`` (:func:`model_rows`) and ``geometry`` (:func:`geometry_rows`).

    For each row r with ok[r] (K,), the track's slot 0 of the new state (new_mean (N, H, 6),
    new_cov, the prior it was updated from new_prior_m and new_prior_P, new_logw (N, H),
    new_parent (N, H), new_surprised (N,)) is written as the general path's selection writes a
    track's only hypothesis (the other slots empty). ok[r] is False where the track is not a far
    single-hypothesis frame (the general path then steps it, and its rows here are left as they
    were), also where the bearings are not finite or not of unit length
    (:func:`track.conventions.screen_bearings`).

    pose (K, 8, 3): each ok row's world position (row 0) and its covariance (rows 1-3), as
    :meth:`DangerCylinder.to_world` and the filter's estimate compute them, the orientation
    from its bearings (rows 4-6, :func:`track.tracker.orientation.rotation_components`) and its
    distance from the cylinder (row 7, first entry; units of R).
    """
    Q, Q_extra = model[:6], model[6:12]
    sigma2, iterations, band = model[12, 0], int(model[12, 1]), model[12, 2]
    manoeuvre_pi, test, surprise = model[12, 3], model[12, 4], model[12, 5]
    g = geometry
    k = Constants(g[8, 0], g[8, 1], g[8, 2], g[9, 0], g[9, 1], g[9, 2], g[10, 0], g[10, 1],
                  g[10, 2], g[11, 0], g[11, 1], g[11, 2], g[12, 0], g[12, 1], g[12, 2])
    world, points = g[:5], g[5:8]
    N = idx.shape[0]
    mean, cov = np.empty((N, 6)), np.empty((N, 6, 6))
    for r in range(N):
        for i in range(6):
            mean[r, i] = state_mean[idx[r], 0, i]
            for j in range(6):
                cov[r, i, j] = state_cov[idx[r], 0, i, j]
    c_meas, S_c, W = np.empty((N, 3)), np.empty((N, 3, 3)), np.empty((N, 3, 3))
    prior_m, prior_P = np.empty((N, 6)), np.empty((N, 6, 6))
    p = np.empty((N, 3))
    p_prior = np.empty((N, 3))
    Pinv = np.empty((N, 3, 3))
    Ppp = np.empty((3, 3))
    for n in range(N):
        b = B[idx[n]]
        unit = True
        for j in range(3):
            s2 = (b[j, 0] * b[j, 0] + b[j, 2] * b[j, 2]) + b[j, 1] * b[j, 1]
            unit = unit and abs(math.sqrt(s2) - 1.0) <= UNIT_TOLERANCE  # False on NaN too
        if not unit:
            b = np.eye(3)
        c1, c2, c3 = _dot3(b[1], b[2]), _dot3(b[2], b[0]), _dot3(b[0], b[1])
        c_meas[n, 0], c_meas[n, 1], c_meas[n, 2] = c1, c2, c3
        eta2 = 1.0 - c1 * c1 - c2 * c2 - c3 * c3 + 2.0 * c1 * c2 * c3
        S = S_c[n]
        S[0, 0] = sigma2 * (2 * (1 - c1 * c1))
        S[1, 1] = sigma2 * (2 * (1 - c2 * c2))
        S[2, 2] = sigma2 * (2 * (1 - c3 * c3))
        S[0, 1] = S[1, 0] = sigma2 * (c3 - c1 * c2)
        S[0, 2] = S[2, 0] = sigma2 * (c2 - c1 * c3)
        S[1, 2] = S[2, 1] = sigma2 * (c1 - c2 * c3)
        _inv3(S, W[n])
        # the prediction, F P F^T in the blocks numpy adds: [[Ppp + Ppv + Pvp + Pvv, ...]]
        m, P, Pm = mean[n], cov[n], prior_P[n]
        for i in range(3):
            prior_m[n, i] = m[i] + m[i + 3]
            prior_m[n, i + 3] = m[i + 3]
            for j in range(3):
                Pm[i, j] = ((P[i, j] + P[i, j + 3]) + P[i + 3, j]) + P[i + 3, j + 3]
                Pm[i, j + 3] = P[i, j + 3] + P[i + 3, j + 3]
                Pm[i + 3, j] = P[i + 3, j] + P[i + 3, j + 3]
                Pm[i + 3, j + 3] = P[i + 3, j + 3]
        for i in range(6):
            for j in range(6):
                Pm[i, j] = Pm[i, j] + Q[i, j]
        for i in range(3):
            p[n, i] = p_prior[n, i] = prior_m[n, i]
            for j in range(3):
                Ppp[i, j] = Pm[i, j]
        _inv3(Ppp, Pinv[n])
        ok[n] = unit and eta2 >= 1e-12 and _off_band(prior_m[n, 0], prior_m[n, 1], band)
    # Only the rows that pass so far go on (a frame in the points' plane, say, would make the
    # Gauss-Newton system singular, as the general path, which predicts only there, never sees).
    live = np.nonzero(ok)[0]
    if live.shape[0] < N:
        p, p_prior, Pinv, c_meas, W, S_c = (p[live], p_prior[live], Pinv[live], c_meas[live],
                                            W[live], S_c[live])
        prior_m, prior_P = prior_m[live], prior_P[live]
    L = live.shape[0]
    f, post_m, post_P = np.empty(L), np.empty((L, 6)), np.empty((L, 6, 6))
    map_position_rows(p, p_prior, Pinv, c_meas, W, k, iterations, f)
    loglik, Hp = np.empty(L), np.empty((L, 3, 3))
    update_rows(p, f, prior_m, prior_P, c_meas, S_c, k, post_m, post_P, loglik, Hp)
    ok_live = np.ones(L, np.bool_)
    if manoeuvre_pi > 0.0:
        _manoeuvre(p, f, prior_m, prior_P, c_meas, S_c, W, k, iterations, band, Q_extra,
                   manoeuvre_pi, test, post_m, post_P, loglik, ok_live)
    for r in range(L):
        n = live[r]
        ok[n] = ok_live[r] and math.isfinite(f[r]) and math.isfinite(loglik[r]) and \
            _off_band(post_m[r, 0], post_m[r, 1], band)
        if ok[n]:
            t = idx[n]
            for i in range(6):
                new_mean[t, 0, i], new_prior_m[t, 0, i] = post_m[r, i], prior_m[r, i]
                for j in range(6):
                    new_cov[t, 0, i, j], new_prior_P[t, 0, i, j] = post_P[r, i, j], prior_P[r, i, j]
            new_logw[t, 0], new_parent[t, 0], new_surprised[t] = 0.0, 0, f[r] > surprise
            for h in range(1, new_mean.shape[1]):  # the other slots empty
                new_logw[t, h], new_parent[t, h] = -np.inf, -1
                for i in range(6):
                    new_mean[t, h, i] = new_prior_m[t, h, i] = 0.0
                    for j in range(6):
                        new_cov[t, h, i, j] = new_prior_P[t, h, i, j] = 0.0
            _to_world(post_m[r], post_P[r], world, pose[n, 0], pose[n, 1:4])
            b = B[t]
            R = _rotation(((b[0, 0], b[0, 1], b[0, 2]), (b[1, 0], b[1, 1], b[1, 2]),
                           (b[2, 0], b[2, 1], b[2, 2])),
                          (pose[n, 0, 0], pose[n, 0, 1], pose[n, 0, 2]),
                          ((points[0, 0], points[0, 1], points[0, 2]),
                           (points[1, 0], points[1, 1], points[1, 2]),
                           (points[2, 0], points[2, 1], points[2, 2])))
            for i in range(3):
                for j in range(3):
                    pose[n, 4 + i, j] = R[i][j]
            pose[n, 7, 0] = abs(math.hypot(post_m[r, 0], post_m[r, 1]) - 1.0)


@numba.njit(inline="always", error_model="numpy")
def _to_world(m, P, world, C, Pw):
    """Position m[:3] and covariance P[:3, :3] (canonical) into the world: C = centre + r (m R),
    the sum in order as numpy's einsum forms it; Pw = (r r) sum_kl R_ki P_kl R_lj, the terms
    added in (k, l) order from zero, as einsum's three-operand loop does."""
    r = world[4, 0]
    for i in range(3):
        C[i] = world[3, i] + r * ((m[0] * world[0, i] + m[1] * world[1, i]) + m[2] * world[2, i])
    r2 = r * r
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for a in range(3):
                for b in range(3):
                    acc = acc + (world[a, i] * P[a, b]) * world[b, j]
            Pw[i, j] = r2 * acc


@numba.njit(**_OPTS)
def _manoeuvre(p, f, prior_m, prior_P, c_meas, S_c, W, k, iterations, band, Q_extra, pi,
               test, post_m, post_P, loglik, ok):
    """:func:`track.tracker.update.manoeuvre` for the rows whose MAP cost exceeds ``test``, in
    place: each keeps the model with the larger evidence. A row whose MAP lies within the band
    (where the manoeuvre's velocity change is cut to the plane across u) is flagged not ok."""
    N = p.shape[0]
    log1m = math.log1p(-pi)
    rows = [n for n in range(N) if f[n] > test]
    for n in range(N):
        loglik[n] = loglik[n] + log1m
    M = len(rows)
    if M == 0:
        return
    p_m, pp, Pinv_m = np.empty((M, 3)), np.empty((M, 3)), np.empty((M, 3, 3))
    pm, Pm = np.empty((M, 6)), np.empty((M, 6, 6))
    cm, Sm, Wm = np.empty((M, 3)), np.empty((M, 3, 3)), np.empty((M, 3, 3))
    Ppp = np.empty((3, 3))
    for r in range(M):
        n = rows[r]
        if not _off_band(p[n, 0], p[n, 1], band):
            ok[n] = False
        for i in range(6):
            pm[r, i] = prior_m[n, i]
            for j in range(6):
                Pm[r, i, j] = prior_P[n, i, j] + Q_extra[i, j]
        for i in range(3):
            p_m[r, i], pp[r, i], cm[r, i] = p[n, i], prior_m[n, i], c_meas[n, i]
            for j in range(3):
                Ppp[i, j] = Pm[r, i, j]
                Sm[r, i, j], Wm[r, i, j] = S_c[n, i, j], W[n, i, j]
        _inv3(Ppp, Pinv_m[r])
    f_m = np.empty(M)
    map_position_rows(p_m, pp, Pinv_m, cm, Wm, k, iterations, f_m)
    m_m, P_m, ll_m, H_m = np.empty((M, 6)), np.empty((M, 6, 6)), np.empty(M), np.empty((M, 3, 3))
    update_rows(p_m, f_m, pm, Pm, cm, Sm, k, m_m, P_m, ll_m, H_m)
    log_pi = math.log(pi)
    for r in range(M):
        n = rows[r]
        ll = ll_m[r] + log_pi
        use = ll > loglik[n]
        loglik[n] = np.logaddexp(loglik[n], ll)
        if use:
            f[n] = f_m[r]
            for i in range(3):
                p[n, i] = p_m[r, i]
            for i in range(6):
                post_m[n, i] = m_m[r, i]
                for j in range(6):
                    post_P[n, i, j] = P_m[r, i, j]
                    prior_P[n, i, j] = Pm[r, i, j]
