"""Rieck's geometry inside a filter: a multi-hypothesis iterated Kalman filter on the cosines.

Near the danger cylinder one frame's cosines fix the camera in two directions and leave the
third, the weak direction u (:func:`track.cosines.weak_direction`), to second order; there P3P
also has two nearby solutions, one on each side of the cylinder, which merge on it. The
filter carries what one frame cannot decide:

- Each hypothesis is a Gaussian over s = (p, v), position and velocity in the canonical frame
  (units of R, per frame), moved on by :class:`track.tracker.motion.ConstantVelocity`.
- Update: the MAP position under the prior and the frame's cosines,
  min_p |c^ - c(p)|^2_W + |p - p^-|^2_(P^-)^-1, by Gauss-Newton with step halving (an iterated
  EKF), W^-1 the cosines' covariance from the bearing noise (:func:`cosine_covariance`). The
  velocity follows through the joint prior. Far from the cylinder the cosines dominate and the
  answer is basic-iteration's, converged.
- Along u the cost is flat to second order on the cylinder, so the Gauss-Newton information
  (J^T W J) there is near zero while the cosines still bound the camera to a quartic well
  |c^ - c(p)| ~ h alpha^2 / 2. Its width enters as one more zero-innovation measurement of
  u.p with variance 0.956 sigma_l / h (the variance of exp(-h^2 alpha^4 / (8 sigma_l^2))), so
  the covariance along u neither collapses nor grows without bound.
- Manoeuvres: a hypothesis whose prior does not explain the frame is also updated under
  :class:`track.tracker.motion.ConstantVelocity`'s manoeuvre noise (a position jump and a velocity
  change), and keeps the model the evidence prefers. Within the band of the cylinder the
  velocity change is limited to the plane across u, which the frame can see.
- Branches: near the cylinder, Rieck's lock point (Appendix C) and the two exit-cylinder
  candidates around it (section 5.2) start hypotheses of their own, and so do the algebraic
  solutions of :func:`track.solvers.solve_p3p` near a prediction (or anywhere, once the best
  hypothesis no longer explains the cosines). Each hypothesis's weight is multiplied by its
  evidence, the Laplace approximation exp(-f/2) / sqrt(det S) of the frame's likelihood, so
  later frames decide between branches that one frame cannot tell apart. Hypotheses that meet
  are merged, unlikely ones pruned.
- Out: the best hypothesis's position, the orientation from the bearings
  (:func:`track.tracker.orientation.rotation_components`), the covariance of the significant
  hypotheses (weight >= :data:`SIGNIFICANT`) about it, the others as ``Estimate.hypotheses``.

With ``record=True`` (the default for one track) the filter keeps each frame's moments and the
hypotheses' ancestry, and :meth:`FilterTracker.smooth` runs a Rauch-Tung-Striebel smoother along
the final best hypothesis's line (:mod:`track.tracker.smoother`).

One implementation: the single-track step is the batch of one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..conventions import check_control_points, cosines_from_bearings, screen_bearings
from ..cosines import cosines, distances, eta_squared, jacobian
from ..cylinder import DangerCylinder
from ..errors import TrackError
from ..estimate import BAD_BEARINGS, IN_PLANE, LOCKED, UNLOCKED, Estimate, Hypotheses
from ..solvers import solve_p3p
from .exit import exit_points, polish
from .lock import lock_onto_cylinder
from .motion import ConstantVelocity
from .orientation import rotation_components
from .paper import CLOSE
from .smoother import rts_smooth

#: The detector's centre error, 2-D RMS in pixels (detect/README.md: 0.016-0.03 px on renders).
DETECTOR_PIXEL_NOISE_PX = 0.03
#: Bearing noise without a camera to derive it from, in rad per axis.
DEFAULT_BEARING_NOISE_RAD = 4e-5
#: Hypotheses with at least this weight make up the reported covariance.
SIGNIFICANT = 0.05
#: A hypothesis whose MAP cost exceeds this (the chi-square 99 % quantile, 3 dof) is also tried
#: under the manoeuvre's process noise; below it the frame is explained and the retry is skipped.
MANOEUVRE_TEST = 11.345
ETA2_MIN = 1e-12


def _check_positive(name, v):
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and v > 0):
        raise TrackError(f"{name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class MeasurementModel:
    """Bearing noise, rad per axis of isotropic angular noise on each unit bearing.

    bearing_noise_rad : given directly, or None to derive it from ``pixel_noise_px`` and the
        camera's focal length (sigma = pixel_noise_px / sqrt(2) / f, the per-axis share of a
        2-D RMS); without a camera :data:`DEFAULT_BEARING_NOISE_RAD`.
    pixel_noise_px : the detector's 2-D RMS centre error in pixels.
    """

    bearing_noise_rad: float | None = None
    pixel_noise_px: float = DETECTOR_PIXEL_NOISE_PX

    def __post_init__(self):
        if self.bearing_noise_rad is not None:
            _check_positive("MeasurementModel.bearing_noise_rad", self.bearing_noise_rad)
        _check_positive("MeasurementModel.pixel_noise_px", self.pixel_noise_px)

    def sigma_rad(self, camera=None) -> float:
        if self.bearing_noise_rad is not None:
            return float(self.bearing_noise_rad)
        if camera is None:
            return DEFAULT_BEARING_NOISE_RAD
        K = np.asarray(camera.K, float)
        f = 0.5 * (K[0, 0] + K[1, 1])
        return float(self.pixel_noise_px / math.sqrt(2.0) / f)


@dataclass(frozen=True)
class Branches:
    """How hypotheses are born, merged and pruned (distances in R).

    max_hypotheses : hypotheses kept per track.
    band : the lock point and exit candidates start hypotheses when a prediction lies within
        this of the cylinder.
    gate : an algebraic solution starts a hypothesis when it lies within this of a prediction.
    surprise : a best hypothesis whose MAP cost (chi-square, 3 dof) exceeds this no longer
        explains the cosines: the next frame tries every algebraic solution.
    prune : hypotheses less likely than this relative to the best are dropped.
    tempering : the power of each frame's evidence in the weights (1: Bayes' rule). Two branches
        that both explain every frame differ only by their prediction errors, which are not the
        independent draws the evidence assumes; below 1 their weights drift apart more slowly,
        so one frame's noise does not prune the true branch.
    merge : two hypotheses closer than this in position and velocity (Mahalanobis, in their
        summed covariance) merge.
    """

    max_hypotheses: int = 4
    band: float = 0.1
    gate: float = 0.3
    surprise: float = 30.0
    prune: float = 1e-5
    tempering: float = 1.0
    merge: float = 1.0


@dataclass(frozen=True)
class Start:
    """The state a reset gives: position and velocity standard deviations (R, R per frame)."""

    position_std: float = 0.02
    velocity_std: float = 0.02


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of :class:`FilterTracker`, grouped by what they model.

    motion : :class:`track.tracker.motion.ConstantVelocity` (process noise in R per frame^2).
    measurement : :class:`MeasurementModel` (bearing noise).
    branches : :class:`Branches`.
    start : :class:`Start`.
    iterations : Gauss-Newton iterations of each update.
    close : CLOSE (R): within it of the cylinder the estimate's state is ``"locked"``.
    """

    motion: ConstantVelocity = field(default_factory=ConstantVelocity)
    measurement: MeasurementModel = field(default_factory=MeasurementModel)
    branches: Branches = field(default_factory=Branches)
    start: Start = field(default_factory=Start)
    iterations: int = 8
    close: float = CLOSE

    def __post_init__(self):
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise TrackError(f"FilterConfig.iterations must be an integer >= 1, "
                             f"got {self.iterations!r}")
        _check_positive("FilterConfig.close", self.close)
        b = self.branches
        if not (isinstance(b.max_hypotheses, int) and b.max_hypotheses >= 1):
            raise TrackError(f"Branches.max_hypotheses must be an integer >= 1, "
                             f"got {b.max_hypotheses!r}")
        for name in ("band", "gate", "surprise", "prune", "tempering", "merge"):
            _check_positive(f"Branches.{name}", getattr(b, name))
        _check_positive("Start.position_std", self.start.position_std)
        _check_positive("Start.velocity_std", self.start.velocity_std)


# -- the measurement: cosines of a position, their Jacobian and their covariance ---------------
def cosines_and_jacobian(p_can, k):
    """c(p) (..., 3) and H = dc/dp (..., 3, 3) at canonical positions p (..., 3).

    H = J G with J = dc/dr (zero diagonal, :func:`track.cosines.jacobian`) and G's rows
    g_j = (p - P_j) / r_j.
    """
    x, y, z = p_can[..., 0], p_can[..., 1], p_can[..., 2]
    r1, r2, r3 = distances(x, y, z, k)
    c = np.stack(cosines(r1, r2, r3, k), axis=-1)
    a12, a13, a21, a23, a31, a32 = jacobian(r1, r2, r3, k)
    zero = np.zeros_like(a12)
    J = np.stack([np.stack([zero, a12, a13], -1), np.stack([a21, zero, a23], -1),
                  np.stack([a31, a32, zero], -1)], axis=-2)
    G = np.stack([np.stack([(x - px) / r, (y - py) / r, z / r], -1)
                  for px, py, r in ((k.x1, k.y1, r1), (k.x2, k.y2, r2), (k.x3, k.y3, r3))],
                 axis=-2)
    return c, J @ G


def cosine_covariance(c, sigma_rad):
    """Covariance (..., 3, 3) of the cosines c_j = b_k . b_l under isotropic bearing noise.

    A perturbation d_k of b_k, orthogonal to it with sigma^2 per axis, moves c_j by d_k . b_l,
    whose variance is sigma^2 |b_l - (b_l . b_k) b_k|^2 = sigma^2 (1 - c_j^2). Hence
    var(c_j) = 2 sigma^2 (1 - c_j^2) and cov(c_1, c_2) = sigma^2 (c_3 - c_1 c_2), cyclically.
    """
    c1, c2, c3 = c[..., 0], c[..., 1], c[..., 2]
    s2 = np.asarray(sigma_rad, float) ** 2
    rows = [[2 * (1 - c1 * c1), c3 - c1 * c2, c2 - c1 * c3],
            [c3 - c1 * c2, 2 * (1 - c2 * c2), c1 - c2 * c3],
            [c2 - c1 * c3, c1 - c2 * c3, 2 * (1 - c3 * c3)]]
    return s2[..., None, None] * np.stack([np.stack(r, -1) for r in rows], axis=-2) \
        if np.ndim(s2) else s2 * np.stack([np.stack(r, -1) for r in rows], axis=-2)


def _quad(A, x):
    """x^T A x over leading axes."""
    return np.einsum("...i,...ij,...j->...", x, A, x)


def _map_position(p_start, p_prior, Pinv, c_meas, W, k, iterations):
    """Gauss-Newton for min_p |c^ - c(p)|^2_W + |p - p^-|^2_Pinv, with step halving.

    Returns the MAP positions (M, 3) and their cost f (M,).
    """
    p = p_start.copy()

    def cost(q):
        c, _ = cosines_and_jacobian(q, k)
        return _quad(W, c_meas - c) + _quad(Pinv, q - p_prior)

    f = cost(p)
    for _ in range(iterations):
        c, H = cosines_and_jacobian(p, k)
        r = c_meas - c
        HtW = np.swapaxes(H, -1, -2) @ W
        A = HtW @ H + Pinv
        g = np.einsum("...ij,...j->...i", HtW, r) - np.einsum("...ij,...j->...i", Pinv,
                                                              p - p_prior)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        n = np.linalg.norm(step, axis=-1)
        step *= np.minimum(1.0, 0.25 / np.maximum(n, 1e-300))[:, None]  # at most 0.25 R
        t = np.ones(len(p))
        for _halve in range(4):
            q = p + t[:, None] * step
            fq = cost(q)
            worse = ~(fq <= f)
            if not np.any(worse):
                break
            t = np.where(worse, 0.5 * t, t)
        better = fq <= f
        p = np.where(better[:, None], q, p)
        f = np.where(better, fq, f)
        if np.all(n < 1e-12):
            break
    return p, f


def _profile_along_weak(p_hat, Hp, p_prior, Pinv, c_meas, W, k, span, points=41):
    """The posterior along the weak direction, evaluated instead of linearised.

    Along u the cost is a quartic well (or two wells, one per nearby P3P solution), which a
    linearisation at the MAP gets wrong. For each hypothesis the cost is profiled on a grid of
    ``points`` offsets alpha in [-span, span] along u from the MAP, each grid point moved to the
    cost's minimum across u (two Gauss-Newton steps in the plane orthogonal to u, so the grid
    follows the curved valley). Returns u (M, 3), alpha (G,) scaled per row as (M, G), the
    valley points (M, G, 3) and the unnormalised density exp(-(f - min f) / 2) (M, G).
    """
    M = len(p_hat)
    _, _, Vt = np.linalg.svd(Hp)
    u, E = Vt[:, 2, :], Vt[:, :2, :]                       # weak direction, the plane across it
    alpha = np.linspace(-1.0, 1.0, points)[None, :] * span[:, None]        # (M, G)
    q = p_hat[:, None, :] + alpha[..., None] * u[:, None, :]               # (M, G, 3)
    pm = np.broadcast_to(p_prior[:, None, :], q.shape)
    Wg = np.broadcast_to(W[:, None], (M, points, 3, 3))
    Pg = np.broadcast_to(Pinv[:, None], (M, points, 3, 3))
    cg = np.broadcast_to(c_meas[:, None, :], q.shape)
    Eg = np.broadcast_to(E[:, None], (M, points, 2, 3))
    for _ in range(2):
        c, H = cosines_and_jacobian(q, k)
        r = cg - c
        HtW = np.swapaxes(H, -1, -2) @ Wg
        A = HtW @ H + Pg
        g = np.einsum("...ij,...j->...i", HtW, r) - np.einsum("...ij,...j->...i", Pg, q - pm)
        A2 = Eg @ A @ np.swapaxes(Eg, -1, -2)
        g2 = np.einsum("...ij,...j->...i", Eg, g)
        beta = np.linalg.solve(A2, g2[..., None])[..., 0]
        q = q + np.einsum("...ji,...j->...i", Eg, beta)
    c, _ = cosines_and_jacobian(q, k)
    f = _quad(Wg, cg - c) + _quad(Pg, q - pm)
    f = np.where(np.isfinite(f), f, np.inf)
    dens = np.exp(-0.5 * (f - f.min(axis=1, keepdims=True)))
    return u, alpha, q, dens


def _modes(dens):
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


def _replace_position_moments(mean, P, p_new, Ppp_new):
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


class FilterTracker:
    """Rieck's geometry inside a multi-hypothesis iterated Kalman filter (:mod:`track.tracker.filter`).

    Parameters
    ----------
    points_world : (3, 3) control points P1, P2, P3 (rows), world frame.
    config : :class:`FilterConfig`.
    camera : optional :class:`detect.Camera`; its focal length turns the detector's pixel noise
        into bearing noise (:class:`MeasurementModel`).
    record : keep every frame's moments for :meth:`smooth` (default: for one track only).

    ``reset(C_world)`` with (3,) or (N, 3), then ``step(bearings_cam)`` per frame with (3, 3) or
    (N, 3, 3). The estimate carries ``covariance`` (world frame) and ``hypotheses``.
    """

    uses_truth = False

    def __init__(self, points_world, config: FilterConfig | None = None, camera=None,
                 record: bool | None = None):
        self.points_world = check_control_points(points_world)
        self.config = FilterConfig() if config is None else config
        if not isinstance(self.config, FilterConfig):
            raise TrackError(f"config must be a FilterConfig, got {type(self.config).__name__}")
        self.cylinder = DangerCylinder(self.points_world)
        self._k = self.cylinder.canonical
        self.sigma_rad = self.config.measurement.sigma_rad(camera)
        self._points_list = self.points_world.tolist()
        self._record = record
        self._state = None

    # -- set-up --------------------------------------------------------------------------------
    def reset(self, C_world) -> None:
        """Start from optical centre(s) C_world, (3,) for one track or (N, 3) for N tracks."""
        C = np.asarray(C_world, dtype=float)
        if C.shape == (3,):
            batch = False
        elif C.ndim == 2 and C.shape[1] == 3 and len(C):
            batch = True
        else:
            raise TrackError(f"C_world must have shape (3,) or (N, 3), got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise TrackError("C_world contains NaN or infinite values")
        can = self.cylinder.to_canonical(C.reshape(-1, 3))
        if np.any(np.abs(can[:, 2]) < 1e-9):
            raise TrackError("C_world lies in the control points' plane (eta = 0): P3P has no "
                             "unique answer there; start from a camera above or below it")
        n, H = len(can), self.config.branches.max_hypotheses
        st = self.config.start
        mean = np.zeros((n, H, 6))
        mean[:, 0, :3] = can
        cov = np.zeros((n, H, 6, 6))
        cov[:, :] = np.diag([st.position_std ** 2] * 3 + [st.velocity_std ** 2] * 3)
        logw = np.full((n, H), -np.inf)
        logw[:, 0] = 0.0
        self._state = dict(batch=batch, mean=mean, cov=cov, logw=logw,
                           surprised=np.zeros(n, bool))
        record = (not batch) if self._record is None else self._record
        self._history = [] if record else None

    @property
    def n_tracks(self) -> int | None:
        if self._state is None:
            raise TrackError("call reset(C_world) before step()")
        return len(self._state["mean"]) if self._state["batch"] else None

    # -- one frame -----------------------------------------------------------------------------
    def step(self, bearings_cam, C_true_world=None) -> Estimate:
        """One frame: (3, 3) bearings after a (3,) reset, (N, 3, 3) after an (N, 3) reset."""
        if self._state is None:
            raise TrackError("call reset(C_world) before step()")
        st, cfg, k = self._state, self.config, self._k
        B, bad = screen_bearings(bearings_cam, batch=st["batch"])
        n, H = st["mean"].shape[:2]
        if len(B) != n:
            raise TrackError(f"bearings_cam has {len(B)} frames but the tracker was reset with "
                             f"{n} tracks")
        c_meas = cosines_from_bearings(B)
        # frames in the points' plane, or with bad bearings, are not used: predict only
        in_plane = (eta_squared(c_meas[:, 0], c_meas[:, 1], c_meas[:, 2]) < ETA2_MIN) | bad
        self._bad = bad
        S_c = cosine_covariance(c_meas, self.sigma_rad)
        W = np.linalg.inv(S_c)

        active = np.isfinite(st["logw"])
        mean_p, cov_p = cfg.motion.predict(st["mean"], st["cov"])

        # Starting points: every hypothesis's own prediction, and the candidates near them.
        tr, par = np.nonzero(active & ~in_plane[:, None])
        starts = [mean_p[tr, par, :3]]
        tracks, parents = [tr], [par]
        self._frame_bearings = B
        for cand_tr, cand_p in self._candidates(mean_p, cov_p, active, c_meas, in_plane):
            j = self._nearest_parent(cand_tr, cand_p, mean_p, cov_p, active)
            starts.append(cand_p)
            tracks.append(cand_tr)
            parents.append(j)
        tr = np.concatenate(tracks)
        par = np.concatenate(parents)
        p0 = np.concatenate(starts)

        prior_m, prior_P = mean_p[tr, par], cov_p[tr, par]
        Ppp = prior_P[:, :3, :3]
        Pinv = np.linalg.inv(Ppp)
        p_hat, f = _map_position(p0, prior_m[:, :3], Pinv, c_meas[tr], W[tr], k, cfg.iterations)
        post_m, post_P, loglik, Hp = self._update_moments(p_hat, f, prior_m, prior_P,
                                                          c_meas[tr], S_c[tr])
        p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv = self._manoeuvre(
            tr, prior_m, c_meas, S_c, W, p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv)
        logw = st["logw"][tr, par] + cfg.branches.tempering * loglik
        tr, par, post_m, post_P, logw, f, src = self._weak_posterior(
            tr, par, post_m, post_P, logw, f, Hp, prior_m, prior_P, Pinv, c_meas, W)

        new = self._select(tr, par, post_m, post_P, logw, f, prior_m[src], prior_P[src], n, H)
        # Frames in the points' plane: predict only (the cosines say nothing).
        if np.any(in_plane):
            new["mean"][in_plane] = mean_p[in_plane]
            new["cov"][in_plane] = cov_p[in_plane]
            new["prior_m"][in_plane] = mean_p[in_plane]
            new["prior_P"][in_plane] = cov_p[in_plane]
            new["logw"][in_plane] = st["logw"][in_plane]
            new["parent"][in_plane] = np.arange(H)
            new["surprised"][in_plane] = st["surprised"][in_plane]
        if self._history is not None:
            self._history.append(dict(prior_m=new["prior_m"], prior_P=new["prior_P"],
                                      parent=new["parent"], mean=new["mean"], cov=new["cov"],
                                      logw=new["logw"], bearings=B, bad=bad))
        st.update(mean=new["mean"], cov=new["cov"], logw=new["logw"], surprised=new["surprised"])
        return self._estimate(B, st["mean"], st["cov"], st["logw"], in_plane)

    # -- branches ------------------------------------------------------------------------------
    def _candidates(self, mean_p, cov_p, active, c_meas, in_plane):
        """Yield (track index (K,), canonical start positions (K, 3)) of candidate branches."""
        cfg, k = self.config.branches, self._k
        st = self._state
        best = np.argmax(st["logw"], axis=1)
        n = len(best)
        pb = mean_p[np.arange(n), best, :3]
        d = np.abs(np.hypot(mean_p[..., 0], mean_p[..., 1]) - 1.0)
        near = np.any(active & (d <= cfg.band), axis=1) & ~in_plane
        i = np.nonzero(near)[0]
        if i.size:
            with np.errstate(all="ignore"):  # far exit candidates overflow; they are gated out
                found = list(self._geometry_candidates(i, pb, c_meas))
            yield from found
        alg = (near | st["surprised"]) & ~in_plane
        i = np.nonzero(alg)[0]
        if i.size:
            sol = solve_p3p(self._frame_bearings[i], self.points_world, method="gao-chen")
            Cc = self.cylinder.to_canonical(sol.C_world)  # (K, 4, 3)
            dist = np.linalg.norm(Cc[:, :, None, :] - mean_p[i][:, None, :, :3], axis=-1)
            dist = np.where(active[i][:, None, :], dist, np.inf).min(axis=-1)  # (K, 4)
            keep = sol.valid & np.all(np.isfinite(Cc), axis=-1)
            keep &= (dist <= cfg.gate) | st["surprised"][i][:, None]
            ti, si = np.nonzero(keep)
            if ti.size:
                yield i[ti], Cc[ti, si]

    def _geometry_candidates(self, i, pb, c_meas):
        """Rieck's lock point (Appendix C) and the two exit-cylinder candidates around it
        (section 5.2), within the gate of the best prediction pb."""
        cfg, k = self.config.branches, self._k
        side = np.where(pb[i, 2] >= 0, 1.0, -1.0)
        c1, c2, c3 = c_meas[i, 0], c_meas[i, 1], c_meas[i, 2]
        (lx, ly, lz), *_ = lock_onto_cylinder(c1, c2, c3, k, side, refine_steps=2)
        plus, minus, _ = exit_points(lx, ly, lz, c1, c2, c3, k)
        plus = polish(plus, c1, c2, c3, k, steps=1, max_step=0.25)
        minus = polish(minus, c1, c2, c3, k, steps=1, max_step=0.25)
        for pt in ((lx, ly, lz), plus, minus):
            P = np.stack(pt, axis=-1)
            ok = np.all(np.isfinite(P), axis=1) & (np.linalg.norm(P - pb[i], axis=1)
                                                   <= cfg.gate)
            yield i[ok], P[ok]

    def _nearest_parent(self, tr, p, mean_p, cov_p, active):
        """Index of the active hypothesis of track tr whose prediction is nearest p (Mahalanobis)."""
        if tr.size == 0:
            return np.zeros(0, np.int64)
        m = mean_p[tr, :, :3]                                   # (K, H, 3)
        Pinv = np.linalg.inv(cov_p[tr][:, :, :3, :3])
        d = p[:, None, :] - m
        md = np.einsum("khi,khij,khj->kh", d, Pinv, d)
        md = np.where(active[tr], md, np.inf)
        return np.argmin(md, axis=1)

    def _update_moments(self, p_hat, f, prior_m, prior_P, c_meas, S_c):
        """The Kalman update linearised at the MAP positions, then the weak direction's width.

        Returns posterior means (M, 6), covariances (M, 6, 6) and log evidence (M,).
        """
        k = self._k
        c, Hp = cosines_and_jacobian(p_hat, k)
        M = len(p_hat)
        He = np.zeros((M, 3, 6))
        He[:, :, :3] = Hp
        S = Hp @ prior_P[:, :3, :3] @ np.swapaxes(Hp, -1, -2) + S_c
        Sinv = np.linalg.inv(S)
        K = prior_P @ np.swapaxes(He, -1, -2) @ Sinv                      # (M, 6, 3)
        innov = c_meas - c + np.einsum("mij,mj->mi", Hp, p_hat - prior_m[:, :3])
        mean = prior_m + np.einsum("mij,mj->mi", K, innov)
        mean[:, :3] = p_hat                                              # the MAP itself
        IKH = np.eye(6) - K @ He
        P = IKH @ prior_P @ np.swapaxes(IKH, -1, -2) + K @ S_c @ np.swapaxes(K, -1, -2)
        P = 0.5 * (P + np.swapaxes(P, -1, -2))
        _, logdet = np.linalg.slogdet(S)
        return mean, P, -0.5 * f - 0.5 * logdet, Hp

    def _manoeuvre(self, tr, prior_m, c_meas, S_c, W, p_hat, f, post_m, post_P, loglik, Hp,
                   prior_P, Pinv):
        """Rows whose prior does not explain the frame (MAP cost above :data:`MANOEUVRE_TEST`)
        are updated again under the manoeuvre's process noise; each keeps the model with the
        larger evidence, and its weight the two models' mixture evidence."""
        mot = self.config.motion
        pi = mot.manoeuvre_probability
        if pi == 0.0:
            return p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv
        loglik = loglik + math.log1p(-pi)
        test = np.nonzero(f > MANOEUVRE_TEST)[0]
        if test.size == 0:
            return p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv
        t = tr[test]
        Pm = prior_P[test] + (mot.Q_manoeuvre - mot.Q)
        # Near the cylinder one frame cannot see a velocity change along the weak direction u,
        # so a manoeuvre there changes the velocity across u only and keeps what the past
        # says along u.
        d = np.abs(np.hypot(p_hat[test, 0], p_hat[test, 1]) - 1.0)
        band = np.nonzero(d <= self.config.branches.band)[0]
        if band.size:
            _, _, Vt = np.linalg.svd(Hp[test[band]])
            u = Vt[:, 2, :]
            Pm[band, 3:, 3:] -= mot.manoeuvre_noise ** 2 * u[:, :, None] * u[:, None, :]
        Pinv_m = np.linalg.inv(Pm[:, :3, :3])
        p_m, f_m = _map_position(p_hat[test], prior_m[test, :3], Pinv_m, c_meas[t], W[t],
                                 self._k, self.config.iterations)
        m_m, P_m, ll_m, H_m = self._update_moments(p_m, f_m, prior_m[test], Pm, c_meas[t], S_c[t])
        ll_m = ll_m + math.log(pi)
        use = ll_m > loglik[test]
        loglik[test] = np.logaddexp(loglik[test], ll_m)
        rows = test[use]
        p_hat, f, post_m, post_P, Hp, prior_P, Pinv = (a.copy() for a in (
            p_hat, f, post_m, post_P, Hp, prior_P, Pinv))
        p_hat[rows], f[rows], post_m[rows], post_P[rows] = p_m[use], f_m[use], m_m[use], P_m[use]
        Hp[rows], prior_P[rows], Pinv[rows] = H_m[use], Pm[use], Pinv_m[use]
        return p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv

    def _weak_posterior(self, tr, par, mean, P, logw, f, Hp, prior_m, prior_P, Pinv, c_meas, W):
        """Near the cylinder: the moments along u from the profiled cost, and a hypothesis split
        in two where the profile has two modes (the two exit-cylinder branches).

        Returns the rows, extended by the split-off pieces, and ``src``: each row's source row.
        """
        d = np.abs(np.hypot(mean[:, 0], mean[:, 1]) - 1.0)
        near = np.nonzero(d <= self.config.branches.band)[0]
        src = np.arange(len(mean))
        if near.size == 0:
            return tr, par, mean, P, logw, f, src
        Ppp = prior_P[near, :3, :3]
        _, _, Vt = np.linalg.svd(Hp[near])
        u0 = Vt[:, 2, :]
        sd_prior = np.sqrt(np.einsum("mi,mij,mj->m", u0, Ppp, u0))
        span = np.minimum(4.0 * sd_prior, 0.3)
        u, alpha, q, dens = _profile_along_weak(mean[near, :3], Hp[near], prior_m[near, :3],
                                                Pinv[near], c_meas[tr[near]], W[tr[near]],
                                                self._k, span)
        split = _modes(dens)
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
            m_new, P_new = _replace_position_moments(mean0[j], P0[j], qbar, across + spread)
            lw = logw0[j] + np.log(np.maximum(mass / total[rows], 1e-300))
            if piece == 0:
                mean[j], P[j], logw[j] = m_new, P_new, lw
            else:
                extra.append((tr[j], par[j], m_new, P_new, lw, f[j], j))
        for e in extra:
            tr, par, mean, P, logw, f, src = (np.concatenate([a, b]) for a, b in
                                              zip((tr, par, mean, P, logw, f, src), e))
        return tr, par, mean, P, logw, f, src

    def _select(self, tr, par, mean, cov, logw, f, prior_m, prior_P, n, H):
        """Per track: merge hypotheses that met, keep the H most likely, normalise weights.

        Each kept hypothesis also keeps the prior it was updated from (for the smoother)."""
        cfg = self.config.branches
        out_m = np.zeros((n, H, 6))
        out_P = np.zeros((n, H, 6, 6))
        out_pm = np.zeros((n, H, 6))
        out_pP = np.zeros((n, H, 6, 6))
        out_w = np.full((n, H), -np.inf)
        out_par = np.full((n, H), -1)
        surprised = np.zeros(n, bool)
        order = np.lexsort((-logw, tr))  # by track, most likely first
        tr, par, mean, cov, logw, f = tr[order], par[order], mean[order], cov[order], \
            logw[order], f[order]
        prior_m, prior_P = prior_m[order], prior_P[order]
        bounds = np.searchsorted(tr, np.arange(n + 1))
        log_prune = math.log(cfg.prune)
        for t in range(n):
            a, b = bounds[t], bounds[t + 1]
            if a == b:
                continue
            kept = []
            for j in range(a, b):
                if logw[j] < logw[a] + log_prune:
                    break
                merged = False
                for slot, i in enumerate(kept):
                    # position and velocity: where two branches meet (a crossing and its
                    # mirror touching on the cylinder) they move apart again, and stay two
                    d = mean[j] - mean[i]
                    Psum = cov[i] + cov[j]
                    if d @ np.linalg.solve(Psum, d) < cfg.merge ** 2:
                        if par[j] != par[i]:  # two branches met: one hypothesis, both weights
                            out_w[t, slot] = np.logaddexp(out_w[t, slot], logw[j])
                        merged = True
                        break
                if merged:
                    continue
                if len(kept) == H:
                    continue
                out_m[t, len(kept)], out_P[t, len(kept)] = mean[j], cov[j]
                out_pm[t, len(kept)], out_pP[t, len(kept)] = prior_m[j], prior_P[j]
                out_w[t, len(kept)], out_par[t, len(kept)] = logw[j], par[j]
                kept.append(j)
            out_w[t] -= np.logaddexp.reduce(out_w[t][np.isfinite(out_w[t])])
            surprised[t] = f[a] > cfg.surprise
        return dict(mean=out_m, cov=out_P, logw=out_w, parent=out_par, surprised=surprised,
                    prior_m=out_pm, prior_P=out_pP)

    # -- offline -------------------------------------------------------------------------------
    def smooth(self) -> list[Estimate]:
        """The frames stepped since the last reset, smoothed (one track only).

        Follows the final best hypothesis back through its ancestors and runs
        :func:`track.tracker.smoother.rts_smooth` over their filtered and predicted moments. Each
        estimate carries the smoothed position, the orientation from that frame's bearings and
        the smoothed covariance.
        """
        if self._state is None:
            raise TrackError("call reset(C_world) and step() before smooth()")
        if self._state["batch"]:
            raise TrackError("smooth() works on one track; reset with a (3,) position")
        if self._history is None:
            raise TrackError("smooth() needs the frames' moments: construct with record=True")
        hist = self._history
        if not hist:
            return []
        T = len(hist)
        slot = int(np.argmax(hist[-1]["logw"][0]))
        xf, Pf, xp, Pp = (np.zeros((T, 6)), np.zeros((T, 6, 6)), np.zeros((T, 6)),
                          np.zeros((T, 6, 6)))
        for t in range(T - 1, -1, -1):
            h = hist[t]
            parent = int(h["parent"][0, slot])
            xf[t], Pf[t] = h["mean"][0, slot], h["cov"][0, slot]
            xp[t], Pp[t] = h["prior_m"][0, slot], h["prior_P"][0, slot]
            slot = parent
        xs, Ps = rts_smooth(self.config.motion.F, xf, Pf, xp, Pp)
        B = np.concatenate([h["bearings"] for h in hist])
        bad = np.concatenate([h["bad"] for h in hist])
        C, R, P_world = self._world_pose(xs[:, :3], Ps[:, :3, :3], B, bad)
        dist = np.abs(np.hypot(xs[:, 0], xs[:, 1]) - 1.0)
        return [Estimate(C[t], R[t], LOCKED if dist[t] <= self.config.close else UNLOCKED,
                         None, "smooth", 0, P_world[t]) for t in range(T)]

    # -- out -----------------------------------------------------------------------------------
    def _world_pose(self, p_can, P_can, B, bad):
        """World centres (N, 3), orientations from the bearings (N, 3, 3; NaN where the frame's
        bearings were bad) and position covariances (N, 3, 3) of canonical moments."""
        Rc = self.cylinder.R_can_world  # world -> canonical rows
        r = self.cylinder.radius
        P_world = r * r * np.einsum("ki,nkl,lj->nij", Rc, P_can, Rc)
        C = self.cylinder.to_world(p_can)
        bc = [tuple(np.ascontiguousarray(B[:, j, i]) for i in range(3)) for j in range(3)]
        R = rotation_components(bc, tuple(np.ascontiguousarray(C[:, i]) for i in range(3)),
                                self._points_list)
        R = np.stack([np.stack(row, axis=-1) for row in R], axis=-2)
        R[bad] = np.nan
        return C, R, P_world

    def _estimate(self, B, mean, cov, logw, in_plane) -> Estimate:
        n = len(mean)
        w = np.exp(logw)
        best = np.argmax(logw, axis=1)
        rows = np.arange(n)
        p = mean[rows, best, :3]
        # covariance of the significant hypotheses about the best one
        d = mean[:, :, :3] - p[:, None, :]
        sig = w >= SIGNIFICANT
        sig[rows, best] = True
        ws = np.where(sig, w, 0.0)
        ws /= ws.sum(axis=1, keepdims=True)
        P_can = np.einsum("nh,nhij->nij", ws, cov[:, :, :3, :3] + d[..., :, None] * d[..., None, :])
        C, R, P_world = self._world_pose(p, P_can, B, self._bad)
        dist = np.abs(np.hypot(p[:, 0], p[:, 1]) - 1.0)
        state = np.where(dist <= self.config.close, LOCKED, UNLOCKED)
        event = np.where(in_plane, "coast", np.where(dist <= self.config.branches.band, "lock",
                                                     "basic"))
        flags = np.where(self._bad, BAD_BEARINGS, np.where(in_plane, IN_PLANE, 0)).astype(np.int64)
        # the other hypotheses, most likely first
        others = np.argsort(-logw, axis=1)[:, 1:]
        ow = np.take_along_axis(w, others, axis=1)
        oC = self.cylinder.to_world(np.take_along_axis(mean[:, :, :3], others[..., None], axis=1))
        oC = np.where((ow > 0)[..., None], oC, np.nan)
        if self._state["batch"]:
            return Estimate(C, R, state, None, event, flags, P_world, Hypotheses(oC, ow))
        m = ow[0] > 0
        hyp = Hypotheses(oC[0][m], ow[0][m])
        return Estimate(C[0], R[0], str(state[0]), None, str(event[0]), int(flags[0]),
                        P_world[0], hyp)
