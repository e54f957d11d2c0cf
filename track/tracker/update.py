"""The filter's update of each hypothesis: the MAP position under the prior and the frame's
cosines (an iterated EKF), the Kalman moments linearised there, the quiet model's evidence, the
manoeuvre's retry, and the posterior along the weak direction u profiled instead of linearised.

Positions are canonical (units of R, :class:`track.cylinder.DangerCylinder`); a hypothesis's
state is s = (p, v), (M, 6), with covariance (M, 6, 6); cosines c (M, 3) as in
:mod:`track.cosines`. The loops over hypotheses (the Gauss-Newton, the Kalman update, the
profile, the 3 x 3 inverses) run compiled in :mod:`track.tracker._kernels`, one row at a time,
for one track and for a batch alike.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import _kernels

#: Hypotheses with at least this weight make up the reported covariance.
SIGNIFICANT = 0.05
#: A hypothesis whose MAP cost exceeds this (the chi-square 99 % quantile, 3 dof) is also tried
#: under the manoeuvre's process noise; below it the frame is explained and the retry is skipped.
MANOEUVRE_TEST = 11.345


# -- the measurement: cosines of a position, their Jacobian and their covariance ---------------
def cosines_at(p_can, k):
    """c(p) (..., 3) at canonical positions p (..., 3)."""
    p = _kernels.as_rows(p_can)
    c = np.empty(p.shape)
    _kernels.cosines_rows(p, _constants(k), c)
    return c.reshape(np.shape(p_can))


def cosines_and_jacobian(p_can, k):
    """c(p) (..., 3) and H = dc/dp (..., 3, 3) at canonical positions p (..., 3).

    H = J G with J = dc/dr (zero diagonal, :func:`track.cosines.jacobian`) and G's rows
    g_j = (p - P_j) / r_j.
    """
    p = _kernels.as_rows(p_can)
    c, H = np.empty(p.shape), np.empty(p.shape + (3,))
    _kernels.cosines_jacobian_rows(p, _constants(k), c, H)
    shape = np.shape(p_can)
    return c.reshape(shape), H.reshape(shape + (3,))


def inv3(A):
    """The inverses (..., 3, 3) of 3 x 3 matrices A (..., 3, 3), the bits numpy's inv gives."""
    A = np.asarray(A, dtype=float)
    rows = np.ascontiguousarray(A).reshape(-1, 3, 3)
    out = np.empty(rows.shape)
    _kernels.inv_rows(rows, out)
    return out.reshape(A.shape)


@functools.lru_cache(maxsize=64)
def _constants(k):
    return _kernels.constants(k)


def cosine_covariance(c, sigma_rad):
    """Covariance (..., 3, 3) of the cosines c_j = b_k . b_l under isotropic bearing noise.

    A perturbation d_k of b_k, orthogonal to it with sigma^2 per axis, moves c_j by d_k . b_l,
    whose variance is sigma^2 |b_l - (b_l . b_k) b_k|^2 = sigma^2 (1 - c_j^2). Hence
    var(c_j) = 2 sigma^2 (1 - c_j^2) and cov(c_1, c_2) = sigma^2 (c_3 - c_1 c_2), cyclically.
    """
    c1, c2, c3 = c[..., 0], c[..., 1], c[..., 2]
    s2 = np.asarray(sigma_rad, float) ** 2
    M = np.empty(c.shape + (3,))
    M[..., 0, 0] = 2 * (1 - c1 * c1)
    M[..., 1, 1] = 2 * (1 - c2 * c2)
    M[..., 2, 2] = 2 * (1 - c3 * c3)
    M[..., 0, 1] = M[..., 1, 0] = c3 - c1 * c2
    M[..., 0, 2] = M[..., 2, 0] = c2 - c1 * c3
    M[..., 1, 2] = M[..., 2, 1] = c1 - c2 * c3
    return s2[..., None, None] * M if np.ndim(s2) else s2 * M


def map_position(p_start, p_prior, Pinv, c_meas, W, k, iterations):
    """Gauss-Newton for min_p |c^ - c(p)|^2_W + |p - p^-|^2_Pinv, with step halving.

    Returns the MAP positions (M, 3) and their cost f (M,).
    """
    p = np.array(p_start, dtype=float, order="C")
    f = np.empty(len(p))
    c_meas, W, Pinv, p_prior = (np.ascontiguousarray(a, dtype=float)
                                for a in (c_meas, W, Pinv, p_prior))
    _kernels.map_position_rows(p, p_prior, Pinv, c_meas, W, _constants(k), int(iterations), f)
    return p, f


def profile_along_weak(p_hat, Hp, p_prior, Pinv, c_meas, W, k, span, points=41, Vt=None):
    """The posterior along the weak direction, evaluated instead of linearised.

    Along u the cost is a quartic well (or two wells, one per nearby P3P solution), which a
    linearisation at the MAP gets wrong. For each hypothesis the cost is profiled on a grid of
    ``points`` offsets alpha in [-span, span] along u from the MAP, each grid point moved to the
    cost's minimum across u (two Gauss-Newton steps in the plane orthogonal to u, so the grid
    follows the curved valley). Returns u (M, 3), alpha (G,) scaled per row as (M, G), the
    valley points (M, G, 3) and the unnormalised density exp(-(f - min f) / 2) (M, G).
    ``Vt`` (M, 3, 3): Hp's right singular vectors, where the caller has them already.
    """
    M = len(p_hat)
    if Vt is None:
        _, _, Vt = np.linalg.svd(Hp)
    u, E = Vt[:, 2, :], Vt[:, :2, :]                       # weak direction, the plane across it
    alpha = np.linspace(-1.0, 1.0, points)[None, :] * span[:, None]        # (M, G)
    q, f = np.empty((M, points, 3)), np.empty((M, points))
    rows = (np.ascontiguousarray(a, dtype=float)
            for a in (p_hat, u, E, alpha, p_prior, Pinv, c_meas, W))
    _kernels.profile_rows(*rows, _constants(k), 2, q, f)
    f = np.where(np.isfinite(f), f, np.inf)
    dens = np.exp(-0.5 * (f - f.min(axis=1, keepdims=True)))
    return u, alpha, q, dens


def modes(dens):
    """Split points of a density on a grid (M, G): index of the dip between its two heaviest
    local maxima where both sides hold at least :data:`SIGNIFICANT` of the mass, else -1."""
    M, G = dens.shape
    split = np.full(M, -1)
    peak = np.zeros_like(dens, bool)
    peak[:, 1:-1] = (dens[:, 1:-1] >= dens[:, :-2]) & (dens[:, 1:-1] > dens[:, 2:])
    peak[:, 0] = dens[:, 0] > dens[:, 1]
    peak[:, -1] = dens[:, -1] > dens[:, -2]
    for m in np.nonzero(peak.sum(axis=1) >= 2)[0]:
        idx = np.nonzero(peak[m])[0]
        top = idx[np.argsort(dens[m, idx])[-2:]]
        a, b = sorted(top)
        dip = a + int(np.argmin(dens[m, a:b + 1]))
        total = dens[m].sum()
        left = dens[m, :dip].sum() + 0.5 * dens[m, dip]
        if min(left, total - left) >= SIGNIFICANT * total and dens[m, dip] < 0.5 * min(
                dens[m, a], dens[m, b]):
            split[m] = dip
    return split


def replace_position_moments(mean, P, p_new, Ppp_new):
    """Moments (M, 6), (M, 6, 6) whose position marginal becomes N(p_new, Ppp_new) while the
    velocity keeps its regression on the position (the conditional of v given p)."""
    Ppp = P[:, :3, :3]
    G = np.linalg.solve(Ppp, P[:, :3, 3:])                  # Ppp^-1 Ppv: v's regression on p
    Gt = np.swapaxes(G, -1, -2)
    mean = mean.copy()
    mean[:, 3:] += np.einsum("mij,mj->mi", Gt, p_new - mean[:, :3])
    mean[:, :3] = p_new
    out = np.empty_like(P)
    out[:, :3, :3] = Ppp_new
    out[:, 3:, :3] = Gt @ Ppp_new
    out[:, :3, 3:] = np.swapaxes(out[:, 3:, :3], -1, -2)
    out[:, 3:, 3:] = P[:, 3:, 3:] - Gt @ P[:, :3, 3:] + Gt @ Ppp_new @ G
    return mean, 0.5 * (out + np.swapaxes(out, -1, -2))


def update_moments(p_hat, f, prior_m, prior_P, c_meas, S_c, k):
    """The Kalman update linearised at the MAP positions, then the weak direction's width.

    Returns posterior means (M, 6), covariances (M, 6, 6) and log evidence (M,).
    """
    M = len(p_hat)
    mean, P, loglik, Hp = np.empty((M, 6)), np.empty((M, 6, 6)), np.empty(M), np.empty((M, 3, 3))
    rows = (np.ascontiguousarray(a, dtype=float)
            for a in (p_hat, f, prior_m, prior_P, c_meas, S_c))
    _kernels.update_rows(*rows, _constants(k), mean, P, loglik, Hp)
    return mean, P, loglik, Hp


def quiet_evidence(motion, p_hat, loglik, prior_m, prior_P, c_meas, W, S_c, k):
    """The frame's log evidence (M,) without a manoeuvre: the plain model's ``loglik`` mixed
    with the quiet model's (:class:`track.tracker.motion.ConstantVelocity`), prior p_q.

    The quiet model's evidence is the Laplace approximation taken at each row's own MAP point
    p_hat, not re-optimised under the quiet prior, -f_q/2 - log det S_q / 2 with
    f_q = |c^ - c(p_hat)|^2_W + |p_hat - p^-|^2 under the quiet prior's position covariance
    and S_q = H P_q H^T + S_c: it weighs how well the quiet prior explains the position the
    hypothesis holds. (Re-optimised, it would also reward a hypothesis stuck in a worse fit
    that the quiet prior would pull elsewhere.)
    """
    pq = motion.quiet_probability
    if pq == 0.0:
        return loglik
    Pq = prior_P + motion.Q_quiet_swap
    d = p_hat - prior_m[:, :3]
    r = c_meas - cosines_at(p_hat, k)
    f_q = (np.einsum("mi,mij,mj->m", r, W, r)
           + np.einsum("mi,mij,mj->m", d, inv3(Pq[:, :3, :3]), d))
    _, _, ll_q, _ = update_moments(p_hat, f_q, prior_m, Pq, c_meas, S_c, k)
    return np.logaddexp(loglik + math.log1p(-pq), ll_q + math.log(pq))


def manoeuvre(config, k, tr, prior_m, c_meas, S_c, W, p_hat, f, post_m, post_P, loglik, Hp,
              prior_P, Pinv, evidence=None):
    """Rows whose prior does not explain the frame (MAP cost above :data:`MANOEUVRE_TEST`)
    are updated again under the manoeuvre's process noise; each keeps the model with the
    larger evidence (the manoeuvre's against the plain model's ``loglik``), and its weight the
    mixture evidence of the manoeuvre and ``evidence``, the frame's evidence without a
    manoeuvre (:func:`quiet_evidence`; None: the plain model's)."""
    mot = config.motion
    pi = mot.manoeuvre_probability
    if evidence is None:
        evidence = loglik
    if pi == 0.0:
        return p_hat, f, post_m, post_P, evidence, Hp, prior_P, Pinv
    plain = loglik + math.log1p(-pi)
    loglik = evidence + math.log1p(-pi)
    test = np.nonzero(f > MANOEUVRE_TEST)[0]
    if test.size == 0:
        return p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv
    t = tr[test]
    Pm = prior_P[test] + mot.Q_manoeuvre_extra
    # Near the cylinder one frame cannot see a velocity change along the weak direction u,
    # so a manoeuvre there changes the velocity across u only and keeps what the past
    # says along u.
    d = np.abs(np.hypot(p_hat[test, 0], p_hat[test, 1]) - 1.0)
    band = np.nonzero(d <= config.branches.band)[0]
    if band.size:
        _, _, Vt = np.linalg.svd(Hp[test[band]])
        u = Vt[:, 2, :]
        Pm[band, 3:, 3:] -= mot.manoeuvre_noise ** 2 * u[:, :, None] * u[:, None, :]
    Pinv_m = inv3(Pm[:, :3, :3])
    p_m, f_m = map_position(p_hat[test], prior_m[test, :3], Pinv_m, c_meas[t], W[t], k,
                            config.iterations)
    m_m, P_m, ll_m, H_m = update_moments(p_m, f_m, prior_m[test], Pm, c_meas[t], S_c[t], k)
    ll_m = ll_m + math.log(pi)
    use = ll_m > plain[test]
    loglik[test] = np.logaddexp(loglik[test], ll_m)
    rows = test[use]
    p_hat, f, post_m, post_P, Hp, prior_P, Pinv = (a.copy() for a in (
        p_hat, f, post_m, post_P, Hp, prior_P, Pinv))
    p_hat[rows], f[rows], post_m[rows], post_P[rows] = p_m[use], f_m[use], m_m[use], P_m[use]
    Hp[rows], prior_P[rows], Pinv[rows] = H_m[use], Pm[use], Pinv_m[use]
    return p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv


def weak_posterior(band, k, tr, par, mean, P, logw, f, Hp, prior_m, prior_P, Pinv, c_meas, W):
    """Near the cylinder: the moments along u from the profiled cost, and a hypothesis split
    in two where the profile has two modes (the two exit-cylinder branches).

    Returns the rows, extended by the split-off pieces, and ``src``: each row's source row.
    """
    d = np.abs(np.hypot(mean[:, 0], mean[:, 1]) - 1.0)
    near = np.nonzero(d <= band)[0]
    src = np.arange(len(mean))
    if near.size == 0:
        return tr, par, mean, P, logw, f, src
    Ppp = prior_P[near, :3, :3]
    _, _, Vt = np.linalg.svd(Hp[near])
    u0 = Vt[:, 2, :]
    sd_prior = np.sqrt(np.einsum("mi,mij,mj->m", u0, Ppp, u0))
    span = np.minimum(4.0 * sd_prior, 0.3)
    u, alpha, q, dens = profile_along_weak(mean[near, :3], Hp[near], prior_m[near, :3],
                                           Pinv[near], c_meas[tr[near]], W[tr[near]], k,
                                           span, Vt=Vt)
    split = modes(dens)
    G = dens.shape[1]
    two = split >= 0
    # one piece per hypothesis, or two where the profile splits: the left piece replaces
    # the hypothesis, the right one becomes a new hypothesis with the same parent
    left = np.arange(G)[None, :] < np.where(two, split, G)[:, None]
    pieces = [(np.arange(len(near)), left), (np.nonzero(two)[0], ~left)]
    extra = []
    total = dens.sum(axis=1)
    mean0, P0, logw0 = mean.copy(), P.copy(), logw.copy()
    for piece, (rows, mask) in enumerate(pieces):
        if rows.size == 0:
            continue
        w = np.where(mask[rows], dens[rows], 0.0)
        mass = w.sum(axis=1)
        w = w / mass[:, None]
        j = near[rows]
        # the valley's points under the profile: their mean and spread, which bends with
        # the valley (a straight ellipsoid along u alone would miss the truth across it)
        qbar = np.einsum("mg,mgi->mi", w, q[rows])
        dq = q[rows] - qbar[:, None, :]
        spread = np.einsum("mg,mgi,mgj->mij", w, dq, dq)
        step = 2.0 * span[rows] / (G - 1)
        ur = u[rows]
        spread += (step ** 2 / 12.0)[:, None, None] * ur[:, :, None] * ur[:, None, :]
        Ppp = P0[j, :3, :3]
        Pu = np.einsum("mij,mj->mi", Ppp, ur)
        uPu = np.einsum("mi,mi->m", ur, Pu)
        across = Ppp - Pu[:, :, None] * Pu[:, None, :] / uPu[:, None, None]
        m_new, P_new = replace_position_moments(mean0[j], P0[j], qbar, across + spread)
        lw = logw0[j] + np.log(np.maximum(mass / total[rows], 1e-300))
        if piece == 0:
            mean[j], P[j], logw[j] = m_new, P_new, lw
        else:
            extra.append((tr[j], par[j], m_new, P_new, lw, f[j], j))
    for e in extra:
        tr, par, mean, P, logw, f, src = (np.concatenate([a, b]) for a, b in
                                          zip((tr, par, mean, P, logw, f, src), e))
    return tr, par, mean, P, logw, f, src
