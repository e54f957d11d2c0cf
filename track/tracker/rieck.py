"""Rieck's iterative P3P tracker (method ``rieck-rules``): the state machine of Appendix A over
basic-iteration (Appendix B), lock-onto-cylinder (Appendix C) and exit-cylinder (section 5.2).

Per frame, from the measured cosines c^_j of the new bearings:

1. Unlocked and farther than CLOSE from the cylinder: basic-iteration.
2. Otherwise lock-onto-cylinder; if the point's cosines match (sum of squared differences
   <= COSTOL) the track locks (or stays locked) onto it.
3. Otherwise a locked track leaves by exit-cylinder (two candidates, one chosen by
   ``exit_selection``), an unlocked one by basic-iteration; either way it is unlocked after.

Additions to the paper, each a :class:`TrackerConfig` field (the paper's values turn them off):

- an alpha-beta motion model (:class:`AlphaBetaMotion`) that learns only from well-conditioned
  basic-iteration estimates (outside the CLOSE band, beyond ``learn_distance``) and coasts
  near the cylinder;
- ``exit_selection``: the exit candidate nearer the motion model's prediction (``"motion"``)
  or the true position (``"oracle"``, the paper's Figure 9);
- ``predict``: basic-iteration starts from the prediction, and the CLOSE test also looks at
  it, so a camera that jumps across the band in one frame is still tested for locking;
- ``exit_distance`` and ``exit_frames``: a locked track also leaves when exit-cylinder's
  candidates lie farther than ``exit_distance`` from the cylinder on ``exit_frames``
  consecutive frames (COSTOL alone matches to O(delta^4) off the cylinder, since J is
  singular on it);
- ``lock_follow``: the point on the cylinder is the least-squares fit nearest the track
  where it converges and matches COSTOL, else the closed form of Appendix C;
- ``max_exit_jump``, ``max_newton_step``: bounds on an exit candidate's distance and on a
  Newton step (0.5 R, 0.25 R);
- ``lock_refine_steps``, ``newton_steps``, ``exit_refine_steps``: Gauss-Newton steps after
  the closed form, per frame, and per exit candidate.

Positions in the canonical frame are in units of the circumradius R; CLOSE and the other
distances are in R; COSTOL bounds a sum of squared cosine differences (scale-free).
Appendix A's branching is written once, as masks over (N,) arrays (``_step_batch``); one
track is a batch of one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..conventions import check_control_points, screen_bearings
from ..cosines import eta_squared
from ..cylinder import DangerCylinder
from ..errors import TrackError
from ..estimate import BAD_BEARINGS, DIVERGED, IN_PLANE, LOCKED, NEGATIVE_Z, UNLOCKED, Estimate
from .basic import basic_iteration
from .exit import exit_points, polish
from .lock import follow_on_cylinder, lock_onto_cylinder
from .orientation import rotation_components
from .paper import CLOSE, COSTOL, JCLIP

#: Below this eta^2 the bearings are taken as coplanar: the camera is in the points' plane.
ETA2_MIN = 1e-12
#: A Newton step that lands farther than this (in R) from the cylinder's axis has diverged.
DIVERGED_AT = 1e6
#: Gauss-Newton steps that follow the track's point along the cylinder (``lock_follow``), and
#: the last step (in R) below which it has converged; a converged point takes further steps
#: (at most FOLLOW_POLISH_STEPS) until one is below FOLLOW_EXACT (in R), so that on exact
#: bearings it is as exact as Appendix C's closed form.
FOLLOW_STEPS = 3
FOLLOW_CONVERGED = 1e-3
FOLLOW_EXACT = 1e-12
FOLLOW_POLISH_STEPS = 8
#: A frame that fails the exit-distance test holds the lock (``exit_frames``) only while its
#: point on the cylinder lies within this (in R) of the track's start point (the prediction).
HOLD_WITHIN = 0.25

EXIT_SELECTIONS = ("motion", "oracle")
_EVENTS = ("basic", "lock", "lock-rejected", "exit", "coast")
_EVENT_NAMES = np.array(_EVENTS)


def _positive(name, v, upper=None):
    if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and v > 0 and (upper is None or v <= upper)):
        rng = "a positive number" if upper is None else f"a number in (0, {upper}]"
        raise TrackError(f"TrackerConfig.{name} must be {rng}, got {v!r}")


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of :class:`RieckTracker`; defaults are the paper's section 5.3 values where
    the paper has one. Distances are in units of the circumradius R.

    lock : False gives basic-iteration alone (no lock-onto-cylinder, no exit-cylinder).
    close : CLOSE, in R: how near the cylinder an estimate must be for a locking attempt.
    costol : COSTOL: the largest sum of squared cosine differences at which a point on the
        cylinder is accepted (cosines are scale-free, so the value holds at any radius).
    jclip : JCLIP: |J| of Appendix B is kept at least this large.
    exit_selection : ``"motion"`` or ``"oracle"``.
    predict, exit_distance, max_exit_jump, max_newton_step, motion_alpha, motion_beta,
    learn_distance, newton_steps, exit_refine_steps, lock_refine_steps, exit_frames,
    lock_follow : see :mod:`track.tracker.rieck`.
    """

    lock: bool = True
    close: float = CLOSE
    costol: float = COSTOL
    jclip: float = JCLIP
    exit_selection: str = "motion"
    predict: bool = True
    exit_distance: float | None = 0.045
    max_exit_jump: float = 0.5
    max_newton_step: float | None = 0.25
    motion_alpha: float = 0.5
    motion_beta: float = 0.2
    newton_steps: int = 1
    exit_refine_steps: int = 1
    lock_refine_steps: int = 1
    learn_distance: float = 0.045
    exit_frames: int = 2
    lock_follow: bool = True

    @classmethod
    def as_printed(cls, **changes) -> "TrackerConfig":
        """The paper's algorithm as printed: no prediction, Appendix C's closed form alone, the
        COSTOL test alone for leaving, unbounded Newton steps (other fields as given)."""
        paper = dict(predict=False, exit_distance=None, max_newton_step=None,
                     lock_refine_steps=0, lock_follow=False, exit_frames=1)
        paper.update(changes)
        return cls(**paper)

    def __post_init__(self):
        for name in ("close", "costol", "jclip", "max_exit_jump", "learn_distance"):
            _positive(name, getattr(self, name))
        for name in ("exit_distance", "max_newton_step"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))
        for name in ("motion_alpha", "motion_beta"):
            _positive(name, getattr(self, name), upper=1)
        if self.exit_selection not in EXIT_SELECTIONS:
            raise TrackError(f"TrackerConfig.exit_selection must be one of {EXIT_SELECTIONS}, "
                             f"got {self.exit_selection!r}")
        for name, low in (("newton_steps", 1), ("exit_refine_steps", 0), ("lock_refine_steps", 0),
                          ("exit_frames", 1)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
                raise TrackError(f"TrackerConfig.{name} must be an integer >= {low}, got {v!r}")


class AlphaBetaMotion:
    """The motion model of :class:`RieckTracker` for N tracks: an alpha-beta filter on the
    estimates, in canonical coordinates (units of R), as described in :mod:`track.tracker.rieck`.

    Each frame, :meth:`predict` gives the prediction (coasting at constant velocity, or the last
    estimate before a track has a velocity) and restarts a track whose prediction has coasted
    too far; :meth:`update` then learns from the tracks' well-conditioned estimates and coasts
    the others.

    Parameters
    ----------
    pos_can : (N, 3) the tracks' starting positions (the reset), canonical frame.
    alpha, beta : the filter's gains on the position and the velocity.
    max_jump : in R: a prediction farther than this from the last estimate restarts the model.

    Attributes
    ----------
    smooth_can : (N, 3) the model's position for the last frame.
    vel_can : (N, 3) its velocity per frame, meaningful where ``have_vel``.
    have_vel : (N,) bool: the track has a velocity (from two consecutive learned estimates).
    learned_at : (N,) the last frame whose estimate the model learned from (-2: none).
    frame : frames stepped since the reset.
    """

    def __init__(self, pos_can, alpha, beta, max_jump):
        n = len(pos_can)
        self.alpha, self.beta, self.max_jump = alpha, beta, max_jump
        self.smooth_can = np.array(pos_can, dtype=float)
        self.vel_can = np.zeros((n, 3))
        self.have_vel = np.zeros(n, bool)
        self.learned_at = np.full(n, -2)
        self.frame = 0

    def predict(self, pos_can):
        """The prediction (N, 3) for this frame from the last estimates pos_can (N, 3).

        A track whose prediction lies farther than ``max_jump`` from its last estimate (a
        velocity learned from wrong estimates, or a long stay near the cylinder) restarts from
        that estimate: it loses its velocity and predicts the estimate itself.
        """
        have = self.have_vel
        pred = np.where(have[:, None], self.smooth_can + self.vel_can, pos_can)
        away = have & (np.sum((pred - pos_can) ** 2, axis=1) > self.max_jump ** 2)
        if np.any(away):
            self.have_vel = have & ~away
            self.smooth_can[away] = pos_can[away]
            pred[away] = pos_can[away]
        return pred

    def update(self, new_can, pred_can, learn, coast):
        """End of a frame: learn from the estimates new_can (N, 3) where ``learn``, coast at
        constant velocity where ``coast`` (and not ``learn``); pred_can is :meth:`predict`'s.

        The first velocity comes from two consecutive learned estimates (not from one after a
        reset, a lock or an exit: a wrong one would send the prediction anywhere); after that
        the alpha-beta update on the residual from the prediction.
        """
        self.frame += 1
        have = self.have_vel
        begin = learn & ~have
        first = begin & (self.learned_at == self.frame - 1)
        self.vel_can[first] = new_can[first] - self.smooth_can[first]
        self.smooth_can[begin] = new_can[begin]
        self.learned_at[learn] = self.frame
        more = learn & have
        r = new_can[more] - pred_can[more]
        self.smooth_can[more] = pred_can[more] + self.alpha * r
        self.vel_can[more] += self.beta * r
        coasting = coast & ~learn & have
        self.smooth_can[coasting] = pred_can[coasting]
        self.have_vel = have | first


class RieckTracker:
    """Rieck's P3P tracker for one camera, or N independent cameras at once.

    Parameters
    ----------
    points_world : (3, 3) control points, rows P1, P2, P3 (any non-collinear points).
    config : :class:`TrackerConfig`.
    t_hint : optional (t1, t2, t3) choosing the canonical frame (see :class:`DangerCylinder`).

    Use ``reset(C_world)`` with the initial optical centre, (3,) for one track or (N, 3) for N,
    then ``step(bearings_cam)`` once per frame with (3, 3) or (N, 3, 3) unit bearings. One track
    is stepped as a batch of one.
    """

    def __init__(self, points_world, config: TrackerConfig | None = None, t_hint=None):
        self.points_world = check_control_points(points_world)
        self.config = TrackerConfig() if config is None else config
        if not isinstance(self.config, TrackerConfig):
            raise TrackError(f"config must be a TrackerConfig, got {type(self.config).__name__}")
        self.cylinder = DangerCylinder(self.points_world, t_hint)
        self._k = self.cylinder.canonical
        self._points_list = self.points_world.tolist()
        self._single: bool | None = None  # None before reset
        self._pos_can: np.ndarray | None = None  # (N, 3) the last estimates
        self._locked: np.ndarray | None = None  # (N,) bool
        self._leaving: np.ndarray | None = None  # (N,) locked frames failing the exit distance
        self.motion: AlphaBetaMotion | None = None

    # -- set-up --------------------------------------------------------------------------------
    def reset(self, C_world) -> None:
        """Start tracking from the optical centre(s) C_world, (3,) or (N, 3), world coordinates."""
        C = np.asarray(C_world, dtype=float)
        if C.shape == (3,):
            single = True
        elif C.ndim == 2 and C.shape[1] == 3 and C.shape[0] > 0:
            single = False
        else:
            raise TrackError(f"C_world must have shape (3,) or (N, 3), got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise TrackError("C_world contains NaN or infinite values")
        can = self.cylinder.to_canonical(C)
        if np.any(np.abs(can[..., 2]) < 1e-9):
            raise TrackError("C_world lies in the control points' plane (eta = 0): P3P has no "
                             "unique answer there; start from a camera above or below it")
        can = np.array(can, dtype=float).reshape(-1, 3)
        n = len(can)
        self._single = single
        self._pos_can = can
        self._locked = np.zeros(n, bool)
        self._leaving = np.zeros(n, np.int64)
        cfg = self.config
        self.motion = AlphaBetaMotion(can, cfg.motion_alpha, cfg.motion_beta, cfg.max_exit_jump)

    @property
    def n_tracks(self) -> int | None:
        """None for a single track, N for a batch; raises before :meth:`reset`."""
        if self._single is None:
            raise TrackError("call reset(C_world) before step()")
        return None if self._single else len(self._pos_can)

    # -- one frame -----------------------------------------------------------------------------
    def step(self, bearings_cam, C_true_world=None) -> Estimate:
        """Advance by one frame of unit bearings; (3, 3) after a (3,) reset, (N, 3, 3) after (N, 3).

        ``C_true_world`` (same leading shape as the reset) is needed only with
        ``exit_selection="oracle"``.
        """
        n = self.n_tracks
        if self.config.exit_selection == "oracle" and C_true_world is None:
            raise TrackError('exit_selection="oracle" needs C_true_world, the true optical centre')
        if n is not None:
            return self._step_batch(bearings_cam, C_true_world)
        # one track: the batch of one, returned with one track's shapes and types
        B, _ = screen_bearings(bearings_cam, batch=False)
        C_true = None if C_true_world is None else np.asarray(C_true_world, float).reshape(1, 3)
        e = self._step_batch(np.asarray(bearings_cam, float)[None], C_true)
        event = str(e.event[0])
        cand = e.candidates[0] if event == "exit" else None
        return Estimate(e.C_world[0], e.R_world_cam[0], str(e.state[0]), cand, event,
                        int(e.flags[0]))

    # -- the state machine of Appendix A on (N,) arrays ----------------------------------------
    def _step_batch(self, bearings_cam, C_true_world) -> Estimate:
        """One frame for all N tracks: the branching of Appendix A as masks (module docstring)."""
        cfg, k, motion = self.config, self._k, self.motion
        n = len(self._pos_can)
        B, unusable = screen_bearings(bearings_cam, batch=True)
        if len(B) != n:
            raise TrackError(f"bearings_cam has {len(B)} frames but the tracker was reset with "
                             f"{n} tracks")
        # Components as contiguous (N,) arrays, shared by the cosines and the orientation.
        bc = [tuple(np.ascontiguousarray(B[:, j, i]) for i in range(3)) for j in range(3)]
        (b1x, b1y, b1z), (b2x, b2y, b2z), (b3x, b3y, b3z) = bc
        c1 = b2x * b3x + b2y * b3y + b2z * b3z
        c2 = b3x * b1x + b3y * b1y + b3z * b1z
        c3 = b1x * b2x + b1y * b2y + b1z * b2z
        pos = self._pos_can
        flags = np.zeros(n, np.int64)
        event = np.zeros(n, np.int8)  # index into _EVENTS
        # frames in the points' plane, or with bad bearings, are not used: the pose is kept
        in_plane = (eta_squared(c1, c2, c3) < ETA2_MIN) | unusable
        pred = motion.predict(pos)  # the motion model's prediction for this frame
        start = pred if cfg.predict else pos
        d_now = np.hypot(pos[:, 0], pos[:, 1]) - 1.0
        d_pred = np.hypot(start[:, 0], start[:, 1]) - 1.0
        was_locked = self._locked.copy()
        near = (was_locked | (np.abs(d_now) <= cfg.close) | (np.abs(d_pred) <= cfg.close)
                | (d_now * d_pred < 0.0)) & ~in_plane & cfg.lock
        new = pos.copy()
        side = np.where(pos[:, 2] >= 0, 1.0, -1.0)
        locked_now = np.zeros(n, bool)
        exiting = np.zeros(n, bool)
        candidates = None

        idx = np.nonzero(near)[0]
        if idx.size:
            (lx, ly, lz), _, (l1, l2, l3), _ = lock_onto_cylinder(
                c1[idx], c2[idx], c3[idx], k, side[idx], cfg.lock_refine_steps)
            res = (l1 - c1[idx]) ** 2 + (l2 - c2[idx]) ** 2 + (l3 - c3[idx]) ** 2
            if cfg.lock_follow:  # the track's own place on the cylinder, if the cosines fit
                ref = start[idx]
                (fx, fy, fz), fres, moved = follow_on_cylinder(ref[:, 0], ref[:, 1], ref[:, 2],
                                                               c1[idx], c2[idx], c3[idx], k,
                                                               FOLLOW_STEPS, FOLLOW_CONVERGED,
                                                               FOLLOW_EXACT, FOLLOW_POLISH_STEPS)
                use = (fres <= cfg.costol) & (moved < FOLLOW_CONVERGED)
                lx, ly, lz = (np.where(use, fx, lx), np.where(use, fy, ly),
                              np.where(use, fz, lz))
                res = np.where(use, fres, res)
            fits = res <= cfg.costol
            stay = fits.copy()
            held = was_locked[idx]
            jh = idx[held]
            if jh.size:
                plus, minus, _ = exit_points(pos[jh, 0], pos[jh, 1], pos[jh, 2],
                                             c1[jh], c2[jh], c3[jh], k)
                if cfg.exit_distance is not None:
                    far = np.maximum(np.abs(np.hypot(plus[0], plus[1]) - 1.0),
                                     np.abs(np.hypot(minus[0], minus[1]) - 1.0)) > cfg.exit_distance
                    stay[held] &= ~far
            fail = fits & ~stay  # the candidates are far, but the point still fits
            leaving = self._leaving
            leaving[idx[fail]] += 1
            leaving[idx[~fail]] = 0
            if np.any(fail):
                moved2 = ((lx - start[idx, 0]) ** 2 + (ly - start[idx, 1]) ** 2
                          + (lz - start[idx, 2]) ** 2)
                # not yet, if the prediction and the point on the cylinder stay where the track
                # is: one frame's noise is no exit (a crossing that goes on, or a point that
                # jumped away, says the camera has left)
                stay |= (fail & (leaving[idx] < cfg.exit_frames)
                         & (np.abs(d_pred[idx]) <= cfg.exit_distance)
                         & (moved2 <= HOLD_WITHIN ** 2))
            leaving[idx[~stay]] = 0
            j = idx[stay]
            new[j] = np.stack([lx[stay], ly[stay], lz[stay]], axis=1)
            locked_now[j] = True
            event[j] = _EVENTS.index("lock")
            leave = ~stay[held]
            j = jh[leave]
            exiting[j] = True
            if j.size:
                plus = tuple(p[leave] for p in plus)
                minus = tuple(p[leave] for p in minus)
                # without a velocity, the side the track came from: the last estimate the
                # motion model learned (or the reset position), not the point on the cylinder
                toward = np.where(motion.have_vel[:, None], pred, motion.smooth_can)
                new[j], flags[j], (pp, mm) = self._exit_batch(j, plus, minus, pos, (c1, c2, c3),
                                                              toward, C_true_world)
                event[j] = _EVENTS.index("exit")
                candidates = np.full((n, 2, 3), np.nan)
                candidates[j, 0] = self.cylinder.to_world(pp)
                candidates[j, 1] = self.cylinder.to_world(mm)

        basic = ~in_plane & ~locked_now & ~exiting
        j = np.nonzero(basic)[0]
        learn = np.zeros(n, bool)
        if j.size:
            s = start[j]
            nx, ny, nz, _, _, Z = basic_iteration(s[:, 0], s[:, 1], s[:, 2], c1[j], c2[j], c3[j],
                                                  k, cfg.jclip, cfg.newton_steps,
                                                  cfg.max_newton_step, False)
            res = np.stack([nx, ny, nz], axis=1)
            flags[j[Z < 0.0]] |= NEGATIVE_Z
            bad = ~(np.abs(res).sum(axis=1) < DIVERGED_AT)
            res[bad] = s[bad]
            flags[j[bad]] |= DIVERGED
            new[j] = res
            event[j[near[j]]] = _EVENTS.index("lock-rejected")
            far = ~near[j] & (np.abs(np.hypot(res[:, 0], res[:, 1]) - 1.0) > cfg.learn_distance
                              if cfg.lock else True)
            learn[j[far]] = True

        # Motion model: learn from basic-iteration estimates outside the band, else coast.
        motion.update(new, pred, learn, ~in_plane)

        flags[in_plane & ~unusable] |= IN_PLANE
        flags[unusable] |= BAD_BEARINGS
        event[in_plane] = _EVENTS.index("coast")
        self._locked = np.where(in_plane, was_locked, locked_now)
        self._pos_can = new
        C = self.cylinder.to_world(new)
        rows = rotation_components(bc, tuple(np.ascontiguousarray(C[:, i]) for i in range(3)),
                                   self._points_list)
        R = np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)
        R[unusable] = np.nan
        state = np.where(self._locked, LOCKED, UNLOCKED)
        return Estimate(C, R, state, candidates, _EVENT_NAMES[event], flags)

    def _exit_batch(self, j, plus, minus, pos, c, pred, C_true_world):
        cfg, k = self.config, self._k
        cj = (c[0][j], c[1][j], c[2][j])
        pol = (*cj, k, cfg.jclip, cfg.exit_refine_steps, cfg.max_newton_step)
        plus = np.stack(polish(plus, *pol), axis=1)
        minus = np.stack(polish(minus, *pol), axis=1)
        if cfg.exit_selection == "oracle":
            target = self.cylinder.to_canonical(np.asarray(C_true_world, float))[j]
        else:
            target = pred[j]
        jump2 = cfg.max_exit_jump ** 2
        dp = np.sum((plus - target) ** 2, axis=1)
        dm = np.sum((minus - target) ** 2, axis=1)
        dp[~(np.sum((plus - pos[j]) ** 2, axis=1) < jump2)] = np.inf
        dm[~(np.sum((minus - pos[j]) ** 2, axis=1) < jump2)] = np.inf
        chosen = np.where((dp <= dm)[:, None], plus, minus)
        flags = np.zeros(len(j), np.int64)
        none = np.isinf(dp) & np.isinf(dm)
        if np.any(none):
            t = target[none]
            res = np.stack(basic_iteration(t[:, 0], t[:, 1], t[:, 2], cj[0][none], cj[1][none],
                                           cj[2][none], k, cfg.jclip, cfg.newton_steps,
                                           cfg.max_newton_step)[:3], axis=1)
            bad = ~(np.abs(res).sum(axis=1) < DIVERGED_AT)
            res[bad] = t[bad]
            flags[np.nonzero(none)[0][bad]] |= DIVERGED
            chosen[none] = res
        return chosen, flags, (plus, minus)
