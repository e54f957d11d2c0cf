"""The filter's update (track/tracker/update.py) piece by piece, each against an independent
computation: the cosines from the bearings' geometry, their Jacobian by finite differences,
their covariance by linearising the bearings' noise numerically, the profile's mode split on
hand-made densities, the moments' replacement by the Gaussian conditional written out, the
manoeuvre's choice by the two models' evidences, the profile's variance where the frame
resolves u to one grid cell, and the quiet model's evidence by the Laplace approximation written
in position space."""

import math

import numpy as np
import pytest

from track import DangerCylinder
from track.testing import points_on_circle
from track.tracker import update
from track.tracker.filter import FilterConfig, MeasurementModel

K = DangerCylinder(points_on_circle(radius=1.5)).canonical


def _points():
    return np.array([[K.x1, K.y1, 0.0], [K.x2, K.y2, 0.0], [K.x3, K.y3, 0.0]])


def _geometric_cosines(p):
    """c1 = b2 . b3, c2 = b3 . b1, c3 = b1 . b2 for the unit bearings from p (..., 3) to the
    canonical control points."""
    b = _points() - np.asarray(p, float)[..., None, :]
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([np.einsum("...i,...i->...", b[..., 1, :], b[..., 2, :]),
                     np.einsum("...i,...i->...", b[..., 2, :], b[..., 0, :]),
                     np.einsum("...i,...i->...", b[..., 0, :], b[..., 1, :])], axis=-1)


@pytest.mark.parametrize("shape", [(3,), (4, 3), (2, 3, 3)])
def test_the_cosines_and_their_jacobian_are_the_geometrys(shape):
    rng = np.random.default_rng(0)
    p = rng.uniform(-1.5, 1.5, size=shape) + [0.0, 0.0, 2.0]
    c = update.cosines_at(p, K)
    assert c.shape == shape
    assert np.allclose(c, _geometric_cosines(p), rtol=0, atol=1e-14)
    c2, H = update.cosines_and_jacobian(p, K)
    assert c2.shape == shape and H.shape == shape + (3,)
    assert np.array_equal(c2, c)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        fd = (_geometric_cosines(p + e) - _geometric_cosines(p - e)) / (2 * h)
        assert np.allclose(H[..., :, i], fd, rtol=0, atol=1e-8)


def _tangent_basis(b):
    a = np.array([1.0, 0.0, 0.0]) if abs(b[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(b, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(b, t1)


def _numeric_cosine_covariance(B, sigma):
    """J diag(sigma^2) J^T for the cosines of unit bearings B (3, 3), each turned about two
    axes across it by sigma, J by central differences of the cosines in those six angles."""
    def cos_of(Bx):
        return np.array([Bx[1] @ Bx[2], Bx[2] @ Bx[0], Bx[0] @ Bx[1]])
    J = []
    h = 1e-6
    for j in range(3):
        for t in _tangent_basis(B[j]):
            Bp, Bm = B.copy(), B.copy()
            Bp[j] = (B[j] + h * t) / np.linalg.norm(B[j] + h * t)
            Bm[j] = (B[j] - h * t) / np.linalg.norm(B[j] - h * t)
            J.append((cos_of(Bp) - cos_of(Bm)) / (2 * h))
    J = np.array(J).T                                    # (3 cosines, 6 angles)
    return sigma ** 2 * J @ J.T


def test_the_cosines_covariance_is_the_bearings_noise_linearised():
    rng = np.random.default_rng(1)
    B = rng.normal(size=(4, 3, 3)) + [0.0, 0.0, 3.0]
    B /= np.linalg.norm(B, axis=-1, keepdims=True)
    c = np.stack([np.einsum("mi,mi->m", B[:, 1], B[:, 2]), np.einsum("mi,mi->m", B[:, 2], B[:, 0]),
                  np.einsum("mi,mi->m", B[:, 0], B[:, 1])], axis=1)
    sigma = np.array([1e-5, 3e-5, 2e-4, 1e-3])           # one per row ...
    S = update.cosine_covariance(c, sigma)
    assert S.shape == (4, 3, 3)
    for m in range(4):
        want = _numeric_cosine_covariance(B[m], sigma[m])
        assert np.allclose(S[m], want, rtol=1e-6, atol=0)
    S1 = update.cosine_covariance(c, 3e-5)               # ... or one for all
    for m in range(4):
        assert np.allclose(S1[m], _numeric_cosine_covariance(B[m], 3e-5), rtol=1e-6, atol=0)


# -- the profile's modes -----------------------------------------------------------------------
def _bumps(G, *bumps):
    """A density on G grid points: the sum of Gaussian bumps (centre, width, height)."""
    x = np.arange(G, dtype=float)
    return sum(h * np.exp(-0.5 * ((x - c) / w) ** 2) for c, w, h in bumps)


def test_two_separated_modes_split_at_the_dip_between_them():
    dens = _bumps(41, (10, 3, 1.0), (30, 3, 0.8))
    split = update.modes(dens[None])
    assert split.tolist() == [int(np.argmin(dens[10:31])) + 10]
    # one mode, or two that a shallow dip joins, do not split
    assert update.modes(_bumps(41, (20, 4, 1.0))[None]).tolist() == [-1]
    # two peaks of 1 and of 2 (the lower decides), the lowest point between them at 12
    for low, dip, splits in ((1.0, 0.75, False), (2.0, 0.6, True)):
        dens = np.full(41, 0.1)
        dens[9:12] = [0.9 * low, low, 0.9 * low]
        dens[29:32] = [0.9 * low, low, 0.9 * low]
        dens[12:29] = dip + 0.001 * np.arange(17)
        dens[30] = 2.0 if low == 2.0 else 1.0
        assert update.modes(dens[None]).tolist() == [12 if splits else -1]


def test_the_dip_next_to_the_second_peak_is_found():
    """The dip lies right beside the second peak, so the search must reach the peak itself."""
    dens = np.full(41, 0.01)
    dens[5], dens[6], dens[7] = 0.5, 1.0, 0.5              # first peak at 6
    dens[30], dens[31], dens[32] = 0.3, 0.001, 0.9          # the dip at 31 beside the peak at 32
    dens[33] = 0.4
    assert update.modes(dens[None]).tolist() == [31]
    # and it stops at the second peak: a deeper fall right after it is no dip between the two
    dens = np.full(41, 0.5)
    dens[10], dens[20], dens[30], dens[31] = 1.0, 0.2, 1.0, 0.01
    assert update.modes(dens[None]).tolist() == [20]


@pytest.mark.parametrize("edge", ["left", "right"])
def test_a_mode_at_the_grids_edge_counts(edge):
    """A density that rises to the grid's end has a mode there."""
    dens = _bumps(41, (12, 3, 1.0), (44, 4, 2.0))          # the second bump's peak is off the grid
    if edge == "left":
        dens = dens[::-1].copy()
    split = update.modes(dens[None])
    interior = 12 if edge == "right" else 28
    lo, hi = sorted((interior, 40 if edge == "right" else 0))
    assert split.tolist() == [lo + int(np.argmin(dens[lo:hi + 1]))]


@pytest.mark.parametrize("edge", ["left", "right"])
def test_a_one_point_mode_at_the_edge_beside_the_dip(edge):
    """The grid's first point is a mode of its own (above its neighbour, below the point after):
    the dip is its neighbour."""
    dens = np.full(41, 0.05)
    dens[:5] = [0.5, 0.01, 0.8, 0.6, 0.4]                  # the edge's mode, the dip, a mode
    dens[18:23] = [0.1, 0.2, 0.3, 0.2, 0.1]                 # and a third, lighter one
    want = 1
    if edge == "right":
        dens, want = dens[::-1].copy(), 39
    assert update.modes(dens[None]).tolist() == [want]


def test_the_right_edges_mode_is_compared_with_its_own_neighbour():
    """A right edge above its neighbour is a mode even where the grid's third point is higher
    still."""
    dens = np.full(41, 0.05)
    dens[2] = 1.2                                          # the heaviest mode, near the left edge
    dens[37:41] = [0.4, 0.6, 0.01, 1.0]                    # a mode, the dip, the edge's mode
    assert update.modes(dens[None]).tolist() == [39]


def test_a_plateau_peak_counts_once():
    """Two equal neighbours at the top of a bump make one peak (the plateau's right end)."""
    dens = _bumps(41, (10, 3, 1.0), (30, 3, 1.0))
    dens[29] = dens[30]
    split = update.modes(dens[None])
    assert split.tolist() == [10 + int(np.argmin(dens[10:31]))]


def _light_and_heavy(light):
    """41 grid points, summing to 1: a light mode on points 0-6 holding ``light``, the dip at
    point 7 (0.004, below half the light mode's peak of 0.012), and a heavy mode beyond."""
    dens = np.zeros(41)
    dens[:7] = light
    dens[7] = 0.004
    x = np.arange(8, 41)
    bump = np.exp(-0.5 * ((x - 25) / 6.0) ** 2)
    rest = 1.0 - dens[:8].sum() - 0.005 * len(x)
    dens[8:] = 0.005 + rest * bump / bump.sum()
    return dens


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("light, splits", [
    ([0.003, 0.005, 0.009, 0.012, 0.009, 0.006, 0.005], True),    # 0.049 + 0.002 >= 5 %
    ([0.003, 0.005, 0.008, 0.012, 0.008, 0.005, 0.005], False),   # 0.046 + 0.002 < 5 %
])
def test_the_lighter_side_needs_its_share_of_the_mass(side, light, splits):
    """Split only where each side holds at least 5 % of the mass, the dip's own mass shared
    half and half between the sides; on either side of the grid."""
    dens = _light_and_heavy(light)
    dip = 7
    if side == "right":
        dens, dip = dens[::-1].copy(), 40 - 7
    assert update.modes(dens[None]).tolist() == [dip if splits else -1]


# -- the moments ---------------------------------------------------------------------------------
def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.5 * np.eye(n)


def test_replacing_the_position_keeps_the_velocitys_regression_on_it():
    """The new joint is N(p_new, P_new) for the position and the old conditional of v given p,
    written out with explicit inverses; the covariance comes back exactly symmetric."""
    rng = np.random.default_rng(4)
    M = 5
    mean = rng.normal(size=(M, 6))
    P = np.stack([_spd(rng, 6) for _ in range(M)])
    p_new = rng.normal(size=(M, 3))
    P_new = np.stack([_spd(rng, 3) for _ in range(M)])
    m2, P2 = update.replace_position_moments(mean, P, p_new, P_new)
    for m in range(M):
        Ppp, Ppv, Pvv = P[m, :3, :3], P[m, :3, 3:], P[m, 3:, 3:]
        A = Ppv.T @ np.linalg.inv(Ppp)                  # E[v | p] = m_v + A (p - m_p)
        cond = Pvv - A @ Ppv                            # cov[v | p]
        assert np.allclose(m2[m, :3], p_new[m], rtol=0, atol=1e-12)
        assert np.allclose(m2[m, 3:], mean[m, 3:] + A @ (p_new[m] - mean[m, :3]), atol=1e-10)
        want = np.block([[P_new[m], P_new[m] @ A.T], [A @ P_new[m], cond + A @ P_new[m] @ A.T]])
        assert np.allclose(P2[m], want, rtol=1e-10, atol=1e-10)
    assert np.array_equal(P2, np.swapaxes(P2, -1, -2))
    # the position's own moments given back change nothing
    m3, P3 = update.replace_position_moments(mean, P, mean[:, :3], P[:, :3, :3])
    assert np.allclose(m3, mean, rtol=0, atol=1e-12) and np.allclose(P3, P, rtol=0, atol=1e-10)


# -- the manoeuvre and the profile, on one frame far from / near the cylinder ---------------------
def _frame_rows(p_true, p_prior, sigma, prior_sd):
    """Rows of one frame each: exact cosines at p_true (M, 3), a resting prior at p_prior with
    covariance prior_sd^2 I6 predicted one frame on; the MAP and the Kalman moments there."""
    cfg = FilterConfig(measurement=MeasurementModel(bearing_noise_rad=sigma))
    M = len(p_true)
    mean0 = np.concatenate([p_prior, np.zeros((M, 3))], axis=1)
    cov0 = np.broadcast_to(np.asarray(prior_sd, float)[..., None, None] ** 2 * np.eye(6),
                           (M, 6, 6))
    prior_m, prior_P = cfg.motion.predict(mean0, cov0)
    c_meas = update.cosines_at(p_true, K)
    S_c = update.cosine_covariance(c_meas, sigma)
    W = update.inv3(S_c)
    Pinv = update.inv3(prior_P[:, :3, :3])
    p_hat, f = update.map_position(prior_m[:, :3], prior_m[:, :3], Pinv, c_meas, W, K,
                                   cfg.iterations)
    post_m, post_P, loglik, Hp = update.update_moments(p_hat, f, prior_m, prior_P, c_meas, S_c, K)
    return cfg, dict(prior_m=prior_m, prior_P=prior_P, c_meas=c_meas, S_c=S_c, W=W, Pinv=Pinv,
                     p_hat=p_hat, f=f, post_m=post_m, post_P=post_P, loglik=loglik, Hp=Hp)


def test_the_manoeuvre_is_taken_where_its_evidence_is_the_larger():
    """Three frames far from the cylinder: a jump the plain model explains (cost below the
    test: not tried), one just above the test that the plain model still explains better, and
    a large jump the manoeuvre explains. Each keeps the model whose evidence times its prior
    probability is the larger; the weight is the two models' mixture evidence."""
    base = np.array([1.6, 0.3, 2.0])
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    # the smallest jump (on a grid) whose MAP cost exceeds the test
    for delta in np.arange(1e-3, 0.02, 2e-4):
        _, r = _frame_rows((base + delta * direction)[None], base[None], 3e-5, 1e-3)
        if r["f"][0] > update.MANOEUVRE_TEST:
            break
    jumps = np.array([0.0, delta, 0.05])
    cfg, r = _frame_rows(base + jumps[:, None] * direction, np.tile(base, (3, 1)), 3e-5, 1e-3)
    assert r["f"][0] < update.MANOEUVRE_TEST < r["f"][1] < r["f"][2]
    pi = cfg.motion.manoeuvre_probability
    # the manoeuvre's own update of each row, from the plain MAP, under Q + Q_extra
    Pm = r["prior_P"] + cfg.motion.Q_manoeuvre_extra
    Pinv_m = update.inv3(Pm[:, :3, :3])
    p_m, f_m = update.map_position(r["p_hat"], r["prior_m"][:, :3], Pinv_m, r["c_meas"], r["W"],
                                   K, cfg.iterations)
    m_m, P_m, ll_m, _ = update.update_moments(p_m, f_m, r["prior_m"], Pm, r["c_meas"], r["S_c"], K)
    plain = r["loglik"] + math.log1p(-pi)
    manoeuvre = ll_m + math.log(pi)
    assert plain[1] > manoeuvre[1] and manoeuvre[2] > plain[2]
    out = update.manoeuvre(cfg, K, np.arange(3), r["prior_m"], r["c_meas"], r["S_c"], r["W"],
                           r["p_hat"], r["f"], r["post_m"], r["post_P"], r["loglik"], r["Hp"],
                           r["prior_P"], r["Pinv"])
    p_hat, f, post_m, post_P, loglik, _, prior_P, _ = out
    for m in (0, 1):                                      # the plain model's numbers
        assert np.array_equal(p_hat[m], r["p_hat"][m]) and np.array_equal(post_P[m], r["post_P"][m])
        assert np.array_equal(prior_P[m], r["prior_P"][m])
    assert np.allclose(p_hat[2], p_m[2], rtol=0, atol=1e-12)
    assert np.allclose(post_m[2], m_m[2], rtol=0, atol=1e-12)
    assert np.allclose(post_P[2], P_m[2], rtol=1e-9, atol=0) and np.array_equal(prior_P[2], Pm[2])
    assert np.isclose(loglik[0], plain[0], rtol=0, atol=1e-9)
    for m in (1, 2):
        assert np.isclose(loglik[m], np.logaddexp(plain[m], manoeuvre[m]), rtol=0, atol=1e-9)


@pytest.mark.parametrize("prior_sd", [0.01, 0.1])
def test_a_profile_the_frame_resolves_to_one_cell_has_the_cells_variance(prior_sd):
    """0.08 R from the cylinder (within the band) with nearly exact bearings, the frame fixes u
    far below the profile's grid step, so the whole density sits on the grid point at the MAP:
    the posterior's variance along u is then that of the cell, step^2 / 12, with the grid over
    +-span, span = min(4 sd_prior, 0.3 R) on 41 points."""
    p = np.array([[1.08 * math.cos(0.4), 1.08 * math.sin(0.4), 2.0]])
    cfg, r = _frame_rows(p, p, 1e-8, prior_sd)
    out = update.weak_posterior(cfg.branches.band, K, np.zeros(1, np.int64), np.zeros(1, np.int64),
                                r["post_m"].copy(), r["post_P"].copy(), np.zeros(1), r["f"],
                                r["Hp"], r["prior_m"], r["prior_P"], r["Pinv"], r["c_meas"],
                                r["W"])
    _, _, mean, P, _, _, src = out
    assert src.tolist() == [0]                              # one mode: no split
    u = np.linalg.svd(r["Hp"][0])[2][2]
    sd_prior = math.sqrt(u @ r["prior_P"][0, :3, :3] @ u)
    span = min(4.0 * sd_prior, 0.3)
    step = 2.0 * span / 40
    assert np.isclose(u @ P[0, :3, :3] @ u, step ** 2 / 12, rtol=1e-3, atol=0)
    # across u: the Kalman posterior given the position along u, the inverse of its precision
    # restricted to the plane across u
    E = np.linalg.svd(r["Hp"][0])[2][:2]
    Lam = np.linalg.inv(r["post_P"][0, :3, :3])
    assert np.allclose(E @ P[0, :3, :3] @ E.T, np.linalg.inv(E @ Lam @ E.T), rtol=1e-6, atol=0)
    assert np.allclose(mean[0, :3], r["post_m"][0, :3], rtol=0, atol=1e-3 * step)


def test_the_profiles_valley_points_are_two_gauss_newton_steps_across_u():
    """Each grid point p_hat + alpha u is moved by two Gauss-Newton steps on the MAP cost within
    the plane across u (E's rows), as the profile's docstring says: written out here with numpy's
    solver, and a third step would move the points further."""
    from track.cosines import cosines, distances

    p_hat = np.array([[1.02 * np.cos(0.7), 1.02 * np.sin(0.7), 2.0],
                      [0.97 * np.cos(-2.0), 0.97 * np.sin(-2.0), 1.2]])
    c_meas = np.array([cosines(*distances(*p, K), K) for p in p_hat]) + 2e-5
    _, Hp = update.cosines_and_jacobian(p_hat, K)
    W = np.stack([np.eye(3) / 1e-5 ** 2] * 2)
    Pinv = np.stack([np.eye(3) / 0.05 ** 2] * 2)
    prior = p_hat + [[0.01, 0.0, 0.0], [0.0, -0.02, 0.01]]
    span = np.array([0.15, 0.3])
    u, alpha, q, _ = update.profile_along_weak(p_hat, Hp, prior, Pinv, c_meas, W, K, span,
                                               points=11)
    E = np.linalg.svd(Hp)[2][:, :2, :]

    def step(m, x):
        c, H = update.cosines_and_jacobian(x, K)
        A = H.T @ W[m] @ H + Pinv[m]
        g = H.T @ W[m] @ (c_meas[m] - c) - Pinv[m] @ (x - prior[m])
        return x + E[m].T @ np.linalg.solve(E[m] @ A @ E[m].T, E[m] @ g)

    third = 0.0
    for m in range(2):
        for gi, a in enumerate(alpha[m]):
            x = step(m, step(m, p_hat[m] + a * u[m]))
            assert np.allclose(q[m, gi], x, rtol=0, atol=1e-12)
            third = max(third, float(np.linalg.norm(step(m, x) - x)))
    assert third > 1e-9


def _laplace_log_evidence(p, prior_mean, prior_cov, c_meas, S_c):
    """The Laplace approximation of log int N(c^; c(q), S_c) N(q; prior_mean, prior_cov) dq
    taken at the point p (3,), written in position space: the integrand at p times the volume
    (2 pi)^(3/2) det(H^T S_c^-1 H + prior_cov^-1)^(-1/2), c from the bearings' geometry and H
    by central differences."""
    h = 1e-6
    H = np.stack([(_geometric_cosines(p + h * e) - _geometric_cosines(p - h * e)) / (2 * h)
                  for e in np.eye(3)], axis=1)
    r = c_meas - _geometric_cosines(p)
    d = p - prior_mean

    def log_normal(x, S):
        return (-0.5 * x @ np.linalg.solve(S, x) - 0.5 * np.linalg.slogdet(S)[1]
                - 1.5 * math.log(2 * math.pi))

    info = H.T @ np.linalg.solve(S_c, H) + np.linalg.inv(prior_cov)
    return (log_normal(r, S_c) + log_normal(d, prior_cov) + 1.5 * math.log(2 * math.pi)
            - 0.5 * np.linalg.slogdet(info)[1])


def test_the_quiet_evidence_mixes_the_laplace_evidence_of_both_priors_at_the_rows_own_map():
    """Far from the cylinder and 0.01 R from it, with noisy cosines and a prior off the camera:
    the evidence without a manoeuvre is (1 - p_q) L + p_q L_q, each the Laplace evidence at the
    row's MAP point under its own prior, F P F^T + Q(q) with q the plain or the quiet model's
    noise (the update's evidence omits the 1.5 log 2 pi both share)."""
    from track.tracker.motion import ConstantVelocity

    rng = np.random.default_rng(21)
    p_true = np.array([[1.6, 0.4, 2.0], [1.01 * math.cos(0.7), 1.01 * math.sin(0.7), 1.5]])
    p_prior = p_true + rng.normal(scale=3e-4, size=p_true.shape)
    sigma, prior_sd = 2e-5, np.array([1e-4, 3e-4])
    cfg, r = _frame_rows(p_true, p_prior, sigma, prior_sd)
    c_noisy = r["c_meas"] + rng.normal(scale=3 * sigma, size=r["c_meas"].shape)
    S_c = update.cosine_covariance(c_noisy, sigma)
    W = update.inv3(S_c)
    p_hat, f = update.map_position(r["prior_m"][:, :3], r["prior_m"][:, :3], r["Pinv"], c_noisy,
                                   W, K, cfg.iterations)
    _, _, loglik, _ = update.update_moments(p_hat, f, r["prior_m"], r["prior_P"], c_noisy, S_c, K)
    model = ConstantVelocity(quiet_noise=5e-4, quiet_probability=0.3)
    got = update.quiet_evidence(model, p_hat, loglik, r["prior_m"], r["prior_P"], c_noisy, W,
                                S_c, K)
    F = np.block([[np.eye(3), np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])

    def prior_cov(m, q):
        Qq = q ** 2 * np.block([[np.eye(3) / 4, np.eye(3) / 2], [np.eye(3) / 2, np.eye(3)]])
        return (F @ (prior_sd[m] ** 2 * np.eye(6)) @ F.T + Qq)[:3, :3]

    for m in range(2):
        plain = _laplace_log_evidence(p_hat[m], r["prior_m"][m, :3],
                                      prior_cov(m, model.process_noise), c_noisy[m], S_c[m])
        quiet = _laplace_log_evidence(p_hat[m], r["prior_m"][m, :3],
                                      prior_cov(m, model.quiet_noise), c_noisy[m], S_c[m])
        shift = 1.5 * math.log(2 * math.pi)
        assert loglik[m] == pytest.approx(plain + shift, abs=1e-5)
        assert quiet != pytest.approx(plain, abs=0.1)              # the two priors differ
        expected = np.logaddexp(math.log(0.7) + plain, math.log(0.3) + quiet) + shift
        assert got[m] == pytest.approx(expected, abs=1e-5)
    # p_q = 0: the plain model's evidence as it is
    off = ConstantVelocity(quiet_probability=0.0)
    assert update.quiet_evidence(off, p_hat, loglik, r["prior_m"], r["prior_P"], c_noisy, W,
                                 S_c, K) is loglik


def test_the_manoeuvre_is_chosen_against_the_plain_model_and_weighed_against_the_evidence():
    """Given the frame's evidence without a manoeuvre (the quiet mixture), the manoeuvre is
    still chosen where its evidence beats the plain model's, and the weight is the mixture of
    the given evidence and the manoeuvre's: (1 - pi) E + pi L_m."""
    from track.tracker.motion import ConstantVelocity

    base = np.array([1.6, 0.3, 2.0])
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    jumps = np.array([0.0, 0.05])
    cfg, r = _frame_rows(base + jumps[:, None] * direction, np.tile(base, (2, 1)), 3e-5, 1e-3)
    assert r["f"][0] < update.MANOEUVRE_TEST < r["f"][1]
    pi = cfg.motion.manoeuvre_probability
    # the manoeuvre's own evidence for row 1, under Q + Q_extra from the plain MAP
    Pm = r["prior_P"][1:] + cfg.motion.Q_manoeuvre_extra
    p_m, f_m = update.map_position(r["p_hat"][1:], r["prior_m"][1:, :3],
                                   update.inv3(Pm[:, :3, :3]), r["c_meas"][1:], r["W"][1:], K,
                                   cfg.iterations)
    _, _, ll_m, _ = update.update_moments(p_m, f_m, r["prior_m"][1:], Pm, r["c_meas"][1:],
                                          r["S_c"][1:], K)
    lm = ll_m[0] + math.log(pi)
    assert lm > r["loglik"][1] + math.log1p(-pi)        # the manoeuvre beats the plain model
    # an evidence far above the manoeuvre's: the weight follows it, the choice does not
    evidence = r["loglik"] + 300.0
    assert evidence[1] + math.log1p(-pi) > lm
    args = (K, np.arange(2), r["prior_m"], r["c_meas"], r["S_c"], r["W"], r["p_hat"], r["f"],
            r["post_m"], r["post_P"], r["loglik"], r["Hp"], r["prior_P"], r["Pinv"])
    plain_out = update.manoeuvre(cfg, *args)
    out = update.manoeuvre(cfg, *args, evidence)
    for a, b in zip(out[:4] + out[5:], plain_out[:4] + plain_out[5:]):
        assert np.array_equal(a, b)                      # the same rows took the manoeuvre
    assert np.allclose(out[0][1], p_m[0], rtol=0, atol=1e-12)     # row 1 is one of them
    assert np.array_equal(out[0][0], r["p_hat"][0])
    assert out[4][0] == pytest.approx(evidence[0] + math.log1p(-pi), abs=1e-9)
    assert out[4][1] == pytest.approx(np.logaddexp(evidence[1] + math.log1p(-pi), lm), abs=1e-9)
    # without a manoeuvre probability the evidence is the weight
    none = FilterConfig(motion=ConstantVelocity(manoeuvre_probability=0.0))
    assert update.manoeuvre(none, *args, evidence)[4] is evidence


def test_the_manoeuvre_is_taken_where_its_evidence_beats_the_plain_models_by_a_fraction_of_a_nat():
    """With pi = 0.5 both models have the same prior, so the manoeuvre's moments are kept
    exactly where L_m > L: a jump (found on a grid) whose manoeuvre evidence is 0.1-0.9 nats
    above the plain model's takes the manoeuvre, one 0.1-0.9 nats below keeps the plain update."""
    from track.tracker.motion import ConstantVelocity

    base = np.array([1.6, 0.3, 2.0])
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    pi = 0.5
    cfg = FilterConfig(motion=ConstantVelocity(manoeuvre_probability=pi),
                       measurement=MeasurementModel(bearing_noise_rad=3e-5))

    def margin(delta):
        """L_m - L (nats) of a frame after a jump delta, and the frame's rows."""
        _, r = _frame_rows((base + delta * direction)[None], base[None], 3e-5, 1e-3)
        Pm = r["prior_P"] + cfg.motion.Q_manoeuvre_extra
        p_m, f_m = update.map_position(r["p_hat"], r["prior_m"][:, :3],
                                       update.inv3(Pm[:, :3, :3]), r["c_meas"], r["W"], K,
                                       cfg.iterations)
        _, _, ll_m, _ = update.update_moments(p_m, f_m, r["prior_m"], Pm, r["c_meas"], r["S_c"],
                                              K)
        return ll_m[0] - r["loglik"][0], r, p_m[0]

    deltas = np.arange(2e-3, 0.03, 1e-4)
    margins = [margin(d)[0] for d in deltas]
    above = next(d for d, m in zip(deltas, margins) if 0.1 < m < 0.9)
    below = next(d for d, m in zip(deltas[::-1], margins[::-1]) if -0.9 < m < -0.1)
    for delta, taken in ((above, True), (below, False)):
        m, r, p_m = margin(delta)
        assert r["f"][0] > update.MANOEUVRE_TEST
        out = update.manoeuvre(cfg, K, np.zeros(1, np.int64), r["prior_m"], r["c_meas"], r["S_c"],
                               r["W"], r["p_hat"], r["f"], r["post_m"], r["post_P"], r["loglik"],
                               r["Hp"], r["prior_P"], r["Pinv"])
        expected = p_m if taken else r["p_hat"][0]
        assert np.allclose(out[0][0], expected, rtol=0, atol=1e-12), (delta, m)
        assert not np.allclose(p_m, r["p_hat"][0], rtol=0, atol=1e-9)
