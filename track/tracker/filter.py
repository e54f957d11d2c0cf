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
  velocity change is limited to the plane across u, which the frame can see. The frame's
  evidence without a manoeuvre also mixes in the quiet model's (a nearly straight line,
  :class:`track.tracker.motion.ConstantVelocity`), which weighs but does not move.
- Branches: near the cylinder, Rieck's lock point (Appendix C) and the two exit-cylinder
  candidates around it (section 5.2) start hypotheses of their own, and so do the algebraic
  solutions of :func:`track.solvers.solve_p3p` near a prediction (or anywhere, once the best
  hypothesis no longer explains the cosines). Each hypothesis's weight is multiplied by its
  evidence, the Laplace approximation exp(-f/2) / sqrt(det S) of the frame's likelihood, and
  by the motion model's speed prior 1 / (1 + |v|^2 / sigma_s^2), so later frames decide
  between branches that one frame cannot tell apart. Hypotheses that meet are merged,
  unlikely ones pruned.
- Out: the best hypothesis's position, the orientation from the bearings
  (:func:`track.tracker.orientation.rotation_components`), the covariance of the significant
  hypotheses (weight >= :data:`SIGNIFICANT`) about it, the others as ``Estimate.hypotheses``.

With ``record=True`` (the default for one track) the filter keeps each frame's moments and the
hypotheses' ancestry, and :meth:`FilterTracker.smooth` runs a Rauch-Tung-Striebel smoother along
the final best hypothesis's line (:mod:`track.tracker.smoother`).

One implementation: the single-track step is the batch of one. The update of each hypothesis
is :mod:`track.tracker.update`; where hypotheses start and which survive a frame,
:mod:`track.tracker.hypotheses`. A track that holds a single hypothesis far from the cylinder
(the common frame, which needs none of the branches) steps through one compiled kernel,
:mod:`track.tracker._far_step`, built from the same row kernels and giving the same bits; a
frame the kernel flags takes the general path. The configuration is
:mod:`track.tracker.filter_config`.
"""

from __future__ import annotations

import math

import numpy as np

from ..conventions import check_control_points, cosines_from_bearings, screen_bearings
from ..cosines import eta_squared
from ..cylinder import DangerCylinder
from ..errors import TrackError
from ..estimate import BAD_BEARINGS, IN_PLANE, LOCKED, UNLOCKED, Estimate, Hypotheses
from . import _far_step
# the configuration's classes are the filter's API too: track.tracker.filter.FilterConfig, ...
from .filter_config import (DEFAULT_BEARING_NOISE_RAD, DETECTOR_PIXEL_NOISE_PX,  # noqa: F401
                            Branches, FilterConfig, MeasurementModel, Start)
from .hypotheses import candidates, nearest_parent, select_hypotheses
from .orientation import rotation_components
from .smoother import rts_smooth
from .update import (MANOEUVRE_TEST, SIGNIFICANT, cosine_covariance, inv3, manoeuvre,
                     map_position, quiet_evidence, update_moments, weak_posterior)

ETA2_MIN = 1e-12
_ONE = np.zeros(1, np.int64)
_NOT_BAD = np.zeros(1, bool)
_NOT_BAD.flags.writeable = False


def _NO_HYPOTHESES():
    return Hypotheses(np.empty((0, 3)), np.empty(0))


class FilterTracker:
    """Rieck's geometry inside a multi-hypothesis iterated Kalman filter
    (:mod:`track.tracker.filter`).

    Parameters
    ----------
    points_world : (3, 3) control points P1, P2, P3 (rows), world frame.
    config : :class:`FilterConfig`.
    camera : optional :class:`detect.Camera`; its focal length turns the detector's pixel noise
        into bearing noise (:class:`MeasurementModel`).
    record : keep every frame's moments for :meth:`smooth` (default: for one track only).

    ``reset(C_world)`` with (3,) or (N, 3), then ``step(bearings_cam)`` per frame with (3, 3) or
    (N, 3, 3). The estimate carries ``covariance`` (world frame) and ``hypotheses``. A start on
    the cylinder leaves the side the camera leaves it by to the velocity:
    ``reset(C_world, velocity_world)`` gives it where it is known.
    """

    uses_truth = False
    #: Step the tracks that hold one hypothesis far from the cylinder compiled whole
    #: (:mod:`track.tracker._far_step`); False steps every track on the general path, which
    #: gives the same bits, only slower.
    compiled_far_step = True

    def __init__(self, points_world, config: FilterConfig | None = None, camera=None,
                 record: bool | None = None):
        self.points_world = check_control_points(points_world)
        self.config = FilterConfig() if config is None else config
        if not isinstance(self.config, FilterConfig):
            raise TrackError(f"config must be a FilterConfig, got {type(self.config).__name__}")
        self.cylinder = DangerCylinder(self.points_world)
        self._k = self.cylinder.canonical
        self.sigma_rad = self.config.measurement.sigma_rad(camera)
        self._sigma2 = float(np.asarray(self.sigma_rad, float) ** 2)
        cfg = self.config
        self._model = _far_step.model_rows(cfg.motion, self._sigma2, cfg.iterations,
                                           cfg.branches.band, MANOEUVRE_TEST, cfg.branches.surprise)
        self._geometry = _far_step.geometry_rows(self.cylinder, self.points_world)
        self._points_list = self.points_world.tolist()
        self._record = record
        self._state = None

    # -- set-up --------------------------------------------------------------------------------
    def reset(self, C_world, velocity_world=None) -> None:
        """Start from optical centre(s) C_world, (3,) for one track or (N, 3) for N tracks.

        velocity_world : optional velocity of the centre(s), world units per frame, the shape of
            C_world; the start then has :attr:`Start.known_velocity_std` about it instead of
            :attr:`Start.velocity_std` about zero.
        """
        C = np.asarray(C_world, dtype=float)
        if C.shape == (3,):
            batch = False
        elif C.ndim == 2 and C.shape[1] == 3 and len(C):
            batch = True
        else:
            raise TrackError(f"C_world must have shape (3,) or (N, 3), got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise TrackError("C_world contains NaN or infinite values")
        if velocity_world is not None:
            V = np.asarray(velocity_world, dtype=float)
            if V.shape != C.shape:
                raise TrackError(f"velocity_world must have the shape of C_world, {C.shape}, "
                                 f"got {V.shape}")
            if not np.all(np.isfinite(V)):
                raise TrackError("velocity_world contains NaN or infinite values")
        can = self.cylinder.to_canonical(C.reshape(-1, 3))
        if np.any(np.abs(can[:, 2]) < 1e-9):
            raise TrackError("C_world lies in the control points' plane (eta = 0): P3P has no "
                             "unique answer there; start from a camera above or below it")
        n, H = len(can), self.config.branches.max_hypotheses
        st = self.config.start
        mean = np.zeros((n, H, 6))
        mean[:, 0, :3] = can
        v_std = st.velocity_std
        if velocity_world is not None:
            v_can = self.cylinder.directions_to_canonical(V.reshape(-1, 3))
            mean[:, 0, 3:] = v_can / self.cylinder.radius
            v_std = st.known_velocity_std
        cov = np.zeros((n, H, 6, 6))
        cov[:, :] = np.diag([st.position_std ** 2] * 3 + [v_std ** 2] * 3)
        logw = np.full((n, H), -np.inf)
        logw[:, 0] = 0.0
        self._state = dict(batch=batch, mean=mean, cov=cov, logw=logw,
                           surprised=np.zeros(n, bool))
        record = (not batch) if self._record is None else self._record
        self._history = [] if record else None
        # the new-state arrays of the last two frames (the state holds the newer)
        self._older = self._newer = None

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
        st, H = self._state, self.config.branches.max_hypotheses
        if not st["batch"] and self.compiled_far_step:
            est = self._step_one(bearings_cam)
            if est is not None:
                return est
        B, bad = screen_bearings(bearings_cam, batch=st["batch"])
        n = len(st["mean"])
        if len(B) != n:
            raise TrackError(f"bearings_cam has {len(B)} frames but the tracker was reset with "
                             f"{n} tracks")
        self._bad = bad
        # A track holding one hypothesis far from the cylinder steps compiled whole
        # (track.tracker._far_step); the others, and any it flags, on the general path.
        logw = st["logw"]
        single = ~bad & ~st["surprised"] & np.isfinite(logw[:, 0])
        if H > 1:
            single &= ~np.any(np.isfinite(logw[:, 1:]), axis=1)
        far = np.nonzero(single)[0] if self.compiled_far_step else np.zeros(0, np.int64)
        new = None
        if far.size:
            new, ok, _ = self._step_far(far, np.ascontiguousarray(B), n, H)
            far = far[ok]
        if far.size == n:
            in_plane = np.zeros(n, bool)
        else:
            rest = np.ones(n, bool)
            rest[far] = False
            rest = np.nonzero(rest)[0]
            sub, in_plane_rest = self._step_general(rest, B, bad, H)
            if new is None:
                new = sub
            else:
                for key, value in sub.items():
                    new[key][rest] = value
            in_plane = np.zeros(n, bool)
            in_plane[rest] = in_plane_rest
        self._keep(new, B, bad)
        return self._estimate(B, st["mean"], st["cov"], st["logw"], in_plane)

    def _keep(self, new, B, bad):
        """The frame's new state becomes the filter's (and its history's, when it keeps one)."""
        if self._history is not None:
            self._history.append(dict(prior_m=new["prior_m"], prior_P=new["prior_P"],
                                      parent=new["parent"], mean=new["mean"], cov=new["cov"],
                                      logw=new["logw"], bearings=B, bad=bad))
        self._older, self._newer = self._newer, new
        self._state.update(mean=new["mean"], cov=new["cov"], logw=new["logw"],
                           surprised=new["surprised"])

    def _step_far(self, idx, B, n, H, new=None):
        """The tracks ``idx`` that hold one hypothesis (in slot 0), stepped by
        :func:`track.tracker._far_step.far_rows` into ``new`` (the new state's arrays for all n
        tracks; allocated when None). Returns new, with the rows of idx written where ok, ok
        (len(idx),) and the ok rows' poses ((len(idx), 8, 3), as far_rows writes them)."""
        st = self._state
        if new is None:
            new = dict(mean=np.empty((n, H, 6)), cov=np.empty((n, H, 6, 6)),
                       prior_m=np.empty((n, H, 6)), prior_P=np.empty((n, H, 6, 6)),
                       logw=np.empty((n, H)), parent=np.empty((n, H), np.int64),
                       surprised=np.empty(n, bool))
        ok, pose = np.empty(len(idx), bool), np.empty((len(idx), 8, 3))
        _far_step.far_rows(idx, st["mean"], st["cov"], B, self._model, self._geometry,
                           new["mean"], new["cov"], new["prior_m"], new["prior_P"], new["logw"],
                           new["parent"], new["surprised"], pose, ok)
        return new, ok, pose

    def _step_one(self, bearings_cam):
        """One track's frame on the compiled path alone, or None where it does not apply (more
        than one hypothesis, a surprised track, bad input, or a frame the kernel flags); the
        general path then takes the frame from the same state."""
        st = self._state
        B = np.asarray(bearings_cam, dtype=float)
        logw = st["logw"][0].tolist()
        if B.shape != (3, 3) or st["surprised"][0] or not math.isfinite(logw[0]) or any(
                math.isfinite(w) for w in logw[1:]):
            return None
        B = np.ascontiguousarray(B).reshape(1, 3, 3)
        # Without a history nothing but the state holds its arrays, so the arrays of two frames
        # back are free to be written again.
        spare = self._older if self._history is None else None
        new, ok, pose = self._step_far(_ONE, B, 1, len(logw), spare)
        if not ok[0]:
            return None
        self._bad = _NOT_BAD
        self._keep(new, B, _NOT_BAD)
        pose = pose[0]
        return Estimate(pose[0], pose[4:7], LOCKED if pose[7, 0] <= self.config.close
                        else UNLOCKED, None, "basic", 0, pose[1:4], _NO_HYPOTHESES())

    def _step_general(self, idx, B_all, bad_all, H):
        """The tracks ``idx``: every hypothesis predicted, the candidates near the cylinder
        started, each updated, the posterior along u profiled, the survivors selected. Returns
        their new state and which of them had bearings in the control points' plane."""
        st, cfg, k = self._state, self.config, self._k
        n = len(idx)
        st_mean, st_cov, st_logw, st_surprised = (st[key][idx] for key in
                                                  ("mean", "cov", "logw", "surprised"))
        B, bad = B_all[idx], bad_all[idx]
        c_meas = cosines_from_bearings(B)
        # frames in the points' plane, or with bad bearings, are not used: predict only
        in_plane = (eta_squared(c_meas[:, 0], c_meas[:, 1], c_meas[:, 2]) < ETA2_MIN) | bad
        S_c = cosine_covariance(c_meas, self.sigma_rad)
        W = inv3(S_c)

        active = np.isfinite(st_logw)
        mean_p, cov_p = cfg.motion.predict(st_mean, st_cov)

        # Starting points: every hypothesis's own prediction, and the candidates near them.
        tr, par = np.nonzero(active & ~in_plane[:, None])
        starts = [mean_p[tr, par, :3]]
        tracks, parents = [tr], [par]
        for cand_tr, cand_p in candidates(cfg.branches, k, self.cylinder, self.points_world, B,
                                          st_logw, st_surprised, mean_p, active, c_meas,
                                          in_plane):
            j = nearest_parent(cand_tr, cand_p, mean_p, cov_p, active)
            starts.append(cand_p)
            tracks.append(cand_tr)
            parents.append(j)
        tr = np.concatenate(tracks)
        par = np.concatenate(parents)
        p0 = np.concatenate(starts)

        prior_m, prior_P = mean_p[tr, par], cov_p[tr, par]
        Ppp = prior_P[:, :3, :3]
        Pinv = inv3(Ppp)
        p_hat, f = map_position(p0, prior_m[:, :3], Pinv, c_meas[tr], W[tr], k, cfg.iterations)
        post_m, post_P, loglik, Hp = update_moments(p_hat, f, prior_m, prior_P, c_meas[tr],
                                                    S_c[tr], k)
        evidence = quiet_evidence(cfg.motion, p_hat, loglik, prior_m, prior_P, c_meas[tr], W[tr],
                                  S_c[tr], k)
        p_hat, f, post_m, post_P, loglik, Hp, prior_P, Pinv = manoeuvre(
            cfg, k, tr, prior_m, c_meas, S_c, W, p_hat, f, post_m, post_P, loglik, Hp, prior_P,
            Pinv, evidence)
        logw = (st_logw[tr, par] + cfg.branches.tempering * loglik
                + cfg.motion.log_speed_prior(post_m[:, 3:]))
        tr, par, post_m, post_P, logw, f, src = weak_posterior(
            cfg.branches.band, k, tr, par, post_m, post_P, logw, f, Hp, prior_m, prior_P, Pinv,
            c_meas, W)

        new = select_hypotheses(cfg.branches, tr, par, post_m, post_P, logw, f, prior_m[src],
                                prior_P[src], n, H)
        # Frames in the points' plane: predict only (the cosines say nothing).
        if np.any(in_plane):
            new["mean"][in_plane] = mean_p[in_plane]
            new["cov"][in_plane] = cov_p[in_plane]
            new["prior_m"][in_plane] = mean_p[in_plane]
            new["prior_P"][in_plane] = cov_p[in_plane]
            new["logw"][in_plane] = st_logw[in_plane]
            new["parent"][in_plane] = np.arange(H)
            new["surprised"][in_plane] = st_surprised[in_plane]
        return new, in_plane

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
        R = None
        if len(C) == 1:  # one frame on floats: the same operations, without numpy's overhead
            try:
                R = np.array([rotation_components(B[0].tolist(), C[0].tolist(),
                                                  self._points_list)])
            except ZeroDivisionError:  # a centre on a control point: numpy's inf and NaN
                pass
        if R is None:
            bc = [tuple(np.ascontiguousarray(B[:, j, i]) for i in range(3)) for j in range(3)]
            R = rotation_components(bc, tuple(np.ascontiguousarray(C[:, i]) for i in range(3)),
                                    self._points_list)
            R = np.stack([np.stack(row, axis=-1) for row in R], axis=-2)
        R[bad] = np.nan
        return C, R, P_world

    def _estimate(self, B, mean, cov, logw, in_plane) -> Estimate:
        if not self._state["batch"] and logw[0, 0] == 0.0 and not np.isfinite(logw[0, 1:]).any():
            # one track with one hypothesis: it is the estimate, its covariance the estimate's
            p = mean[0, 0, :3]
            C, R, P_world = self._world_pose(p[None], cov[:1, 0, :3, :3], B, self._bad)
            d0 = abs(float(np.hypot(p[0], p[1])) - 1.0)
            plane, bad = bool(in_plane[0]), bool(self._bad[0])
            close, band = self.config.close, self.config.branches.band
            return Estimate(C[0], R[0], LOCKED if d0 <= close else UNLOCKED, None,
                            "coast" if plane else ("lock" if d0 <= band else "basic"),
                            BAD_BEARINGS if bad else (IN_PLANE if plane else 0), P_world[0],
                            Hypotheses(np.empty((0, 3)), np.empty(0)))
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
        close, band = self.config.close, self.config.branches.band
        if not self._state["batch"]:  # one track: the same decisions on Python scalars
            d0, plane, bad = float(dist[0]), bool(in_plane[0]), bool(self._bad[0])
            others = np.argsort(-logw[0])[1:]
            ow = w[0, others]
            m = ow > 0
            hyp = Hypotheses(self.cylinder.to_world(mean[0, others[m], :3]), ow[m])
            return Estimate(C[0], R[0], LOCKED if d0 <= close else UNLOCKED, None,
                            "coast" if plane else ("lock" if d0 <= band else "basic"),
                            BAD_BEARINGS if bad else (IN_PLANE if plane else 0), P_world[0], hyp)
        state = np.where(dist <= close, LOCKED, UNLOCKED)
        event = np.where(in_plane, "coast", np.where(dist <= band, "lock", "basic"))
        flags = np.where(self._bad, BAD_BEARINGS, np.where(in_plane, IN_PLANE, 0)).astype(np.int64)
        # the other hypotheses, most likely first
        others = np.argsort(-logw, axis=1)[:, 1:]
        ow = np.take_along_axis(w, others, axis=1)
        oC = self.cylinder.to_world(np.take_along_axis(mean[:, :, :3], others[..., None], axis=1))
        oC = np.where((ow > 0)[..., None], oC, np.nan)
        return Estimate(C, R, state, None, event, flags, P_world, Hypotheses(oC, ow))


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the filter's kernels: one track and a batch of
    two step far from the cylinder and on it, and are smoothed. Set-up calls this once, so the
    first run does not pay the compilation."""
    from ..testing import bearings, look_at, points_on_circle

    P = points_on_circle()
    for rho in (1.6, 1.0):
        C = np.array([[rho, 0.0, 2.0], [rho * np.cos(0.01), rho * np.sin(0.01), 2.0]])
        B = np.stack([bearings(P, c, look_at(c, P.mean(axis=0))) for c in C])
        one, two = FilterTracker(P), FilterTracker(P)
        one.reset(C[0])
        two.reset(C)
        for _ in range(3):
            one.step(B[0])
            two.step(B)
        one.smooth()
