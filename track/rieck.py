"""Rieck's iterative P3P tracker: the state machine of Appendix A over basic-iteration
(Appendix B), lock-onto-cylinder (Appendix C) and exit-cylinder (section 5.2).

One step per frame, from the measured cosines c^_j of the new bearings:

1. Unlocked and the estimate farther than CLOSE from the cylinder: basic-iteration.
2. Otherwise lock-onto-cylinder. If the point's cosines match (sum of squared differences
   <= COSTOL) the track locks (or stays locked) onto that point.
3. If they do not match: a locked track leaves the cylinder by exit-cylinder (two candidates,
   chosen by ``exit_selection``); an unlocked one uses basic-iteration. Either way it is unlocked.

What this implementation adds to the paper, each switchable in :class:`TrackerConfig`:

- ``exit_selection``, the choice the paper leaves open. ``"motion"``: predict where the camera
  is now by extrapolating, at constant velocity, the track's last unlocked position and velocity
  over the frames spent locked, and take the candidate nearer the prediction. This follows
  straight and gently curved crossings and grazing passes (the prediction stays on the side the
  camera leaves towards). ``"oracle"``: the candidate nearer the true position, passed to
  :meth:`RieckTracker.step` as ``C_true_world`` (the paper's Figure 9 selection, for studies).
- ``predict`` (default on): basic-iteration starts from the constant-velocity prediction
  rather than the last estimate, and the CLOSE test looks at both. A camera that moves more than
  the width of the CLOSE band in one frame (2 CLOSE = 0.06 R) jumps from one side of the
  cylinder to the other without ever being tested for locking; Newton from the old estimate then
  converges to the ghost solution on the old side, while from the prediction it lands on the
  right one. The band test on the prediction also catches such a jump and tries to lock.
- ``lock_refine_steps`` (default 1): a Gauss-Newton step along the cylinder after the closed
  form (see :func:`track.lock.lock_onto_cylinder`); 0 is the paper's closed form alone.
- ``newton_steps`` (default 1, the paper's): basic-iteration steps per frame.
- ``exit_refine_steps`` (default 1): basic-iteration steps that polish each exit candidate.
- ``exit_distance`` (default 0.03 R, the paper's CLOSE; None for the paper's test alone): a
  locked track also leaves the cylinder when exit-cylinder's two candidates around it lie
  farther than this from the cylinder. COSTOL alone holds a track locked far too long: moving
  off the cylinder changes the cosines only at second order (J is singular there), so the best
  point on the cylinder matches them to O(delta^4) and, with exact bearings, a camera 0.1 to
  0.3 R off can still pass COSTOL = 1e-6. The candidates measure delta directly.
- ``max_newton_step`` (default 0.25 R; None for the paper's unbounded step): near the cylinder
  J is nearly singular and with JCLIP = 1e-50 a Newton step can throw the estimate anywhere;
  the step is scaled down so no distance r_j changes by more than this in one frame.

Units: positions in the canonical frame are in units of the circumradius R (the paper's radius-1
frame). CLOSE is a distance in units of R. COSTOL bounds a sum of squared cosine differences,
which is scale-free: the paper's value means the same at any scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .basic import basic_iteration
from .conventions import UNIT_TOLERANCE, check_bearings, check_control_points
from .cosines import eta_squared
from .cylinder import DangerCylinder
from .errors import TrackError
from .estimate import DIVERGED, IN_PLANE, LOCKED, NEGATIVE_Z, UNLOCKED, Estimate
from .exit import exit_points, polish
from .lock import lock_onto_cylinder
from .orientation import rotation_components, rotation_from_bearings_scalar

#: Below this eta^2 the bearings are taken as coplanar: the camera is in the points' plane.
ETA2_MIN = 1e-12

#: A Newton step that lands farther than this (in R) from the cylinder's axis has diverged.
DIVERGED_AT = 1e6

EXIT_SELECTIONS = ("motion", "oracle")
_EVENTS = ("basic", "lock", "lock-rejected", "exit", "coast")
_EVENT_NAMES = np.array(_EVENTS)


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of :class:`RieckTracker` (defaults: the paper's section 5.3 values).

    lock : False gives basic-iteration alone (no lock-onto-cylinder, no exit-cylinder).
    close : CLOSE, in units of the circumradius R: how near the cylinder an estimate must be
        for the tracker to try locking.
    costol : COSTOL: the largest sum of squared cosine differences for which a point on the
        cylinder is accepted (cosines are scale-free, so the value holds at any radius).
    jclip : JCLIP: |J| of Appendix B is kept at least this large.
    exit_selection : ``"motion"`` or ``"oracle"`` (see the module docstring).
    predict : start basic-iteration from the constant-velocity prediction.
    newton_steps, exit_refine_steps, lock_refine_steps, max_newton_step : see the module
        docstring (max_newton_step in units of R, or None).
    """

    lock: bool = True
    close: float = 0.03
    costol: float = 1e-6
    jclip: float = 1e-50
    exit_selection: str = "motion"
    predict: bool = True
    newton_steps: int = 1
    exit_refine_steps: int = 1
    lock_refine_steps: int = 1
    max_newton_step: float | None = 0.25
    exit_distance: float | None = 0.03

    def __post_init__(self):
        for name in ("close", "costol", "jclip"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TrackError(f"TrackerConfig.{name} must be a positive number, got {v!r}")
        if self.exit_selection not in EXIT_SELECTIONS:
            raise TrackError(f"TrackerConfig.exit_selection must be one of {EXIT_SELECTIONS}, "
                             f"got {self.exit_selection!r}")
        m = self.max_newton_step
        if m is not None and not (isinstance(m, (int, float)) and math.isfinite(m) and m > 0):
            raise TrackError(f"TrackerConfig.max_newton_step must be a positive number or None, "
                             f"got {m!r}")
        for name in ("newton_steps", "exit_refine_steps", "lock_refine_steps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0) or (name == "newton_steps" and v < 1):
                raise TrackError(f"TrackerConfig.{name} must be an integer >= "
                                 f"{1 if name == 'newton_steps' else 0}, got {v!r}")


class _Track:
    """State of one track, in canonical coordinates (floats)."""

    __slots__ = ("pos", "vel", "locked", "anchor", "anchor_vel", "frames_locked")

    def __init__(self, pos):
        self.pos = pos              # (x, y, z)
        self.vel = None             # (vx, vy, vz) per frame, or None before two estimates
        self.locked = False
        self.anchor = pos           # last unlocked position before the lock
        self.anchor_vel = None
        self.frames_locked = 0


class RieckTracker:
    """Rieck's P3P tracker for one camera, or N independent cameras at once.

    Parameters
    ----------
    points_world : (3, 3) control points, rows P1, P2, P3 (any non-collinear points).
    config : :class:`TrackerConfig`.

    Use ``reset(C_world)`` with the initial optical centre, (3,) for one track or (N, 3) for N,
    then ``step(bearings_cam)`` once per frame with (3, 3) or (N, 3, 3) unit bearings.
    """

    def __init__(self, points_world, config: TrackerConfig | None = None):
        self.points_world = check_control_points(points_world)
        self.config = config or TrackerConfig()
        if not isinstance(self.config, TrackerConfig):
            raise TrackError(f"config must be a TrackerConfig, got {type(self.config).__name__}")
        self.cylinder = DangerCylinder(self.points_world)
        self._k = self.cylinder.canonical
        self._points_list = self.points_world.tolist()
        self._origin = tuple(self.cylinder.center_world.tolist())
        self._axes = [tuple((self.cylinder.radius * row).tolist())
                      for row in self.cylinder.R_can_world]
        self._one: _Track | None = None
        self._batch: dict | None = None

    # -- set-up --------------------------------------------------------------------------------
    def reset(self, C_world) -> None:
        """Start tracking from the optical centre(s) C_world, (3,) or (N, 3), world coordinates."""
        C = np.asarray(C_world, dtype=float)
        if C.shape == (3,):
            batch = False
        elif C.ndim == 2 and C.shape[1] == 3 and C.shape[0] > 0:
            batch = True
        else:
            raise TrackError(f"C_world must have shape (3,) or (N, 3), got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise TrackError("C_world contains NaN or infinite values")
        can = self.cylinder.to_canonical(C)
        if np.any(np.abs(can[..., 2]) < 1e-9):
            raise TrackError("C_world lies in the control points' plane (eta = 0): P3P has no "
                             "unique answer there; start from a camera above or below it")
        if batch:
            n = len(C)
            self._one = None
            self._batch = dict(
                pos=can.copy(), vel=np.zeros((n, 3)), have_vel=np.zeros(n, bool),
                locked=np.zeros(n, bool), anchor=can.copy(), anchor_vel=np.zeros((n, 3)),
                have_anchor_vel=np.zeros(n, bool), frames_locked=np.zeros(n, np.int64),
            )
        else:
            self._batch = None
            self._one = _Track(tuple(can.tolist()))

    @property
    def n_tracks(self) -> int | None:
        """None for a single track, N for a batch; raises before :meth:`reset`."""
        if self._one is not None:
            return None
        if self._batch is not None:
            return len(self._batch["pos"])
        raise TrackError("call reset(C_world) before step()")

    # -- one frame -----------------------------------------------------------------------------
    def step(self, bearings_cam, C_true_world=None) -> Estimate:
        """Advance by one frame of unit bearings; (3, 3) after a (3,) reset, (N, 3, 3) after (N, 3).

        ``C_true_world`` (same leading shape as the reset) is needed only with
        ``exit_selection="oracle"``.
        """
        n = self.n_tracks
        if self.config.exit_selection == "oracle" and C_true_world is None:
            raise TrackError('exit_selection="oracle" needs C_true_world, the true optical centre')
        if n is None:
            return self._step_one(bearings_cam, C_true_world)
        return self._step_batch(bearings_cam, C_true_world)

    # The single-track path works on Python floats: for one 3 x 3 problem that is several times
    # faster than numpy. It shares every formula with the batch path (the kernels take floats
    # or arrays); only the branching of Appendix A is written twice, as ifs and as masks, and
    # tests/track/test_rieck.py checks that the two agree.

    def _bearings_one(self, bearings_cam):
        if type(bearings_cam) is np.ndarray and bearings_cam.shape == (3, 3):
            rows = bearings_cam.tolist()
        else:
            rows = check_bearings(bearings_cam, batch=False).tolist()
        for i, (bx, by, bz) in enumerate(rows):
            n2 = bx * bx + by * by + bz * bz
            if not abs(n2 - 1.0) <= 2.0 * UNIT_TOLERANCE:  # also False for NaN
                check_bearings(rows, batch=False)  # raises with the precise message
        return rows

    def _step_one(self, bearings_cam, C_true_world) -> Estimate:
        cfg, k, st = self.config, self._k, self._one
        b = self._bearings_one(bearings_cam)
        (b1x, b1y, b1z), (b2x, b2y, b2z), (b3x, b3y, b3z) = b
        c1 = b2x * b3x + b2y * b3y + b2z * b3z
        c2 = b3x * b1x + b3y * b1y + b3z * b1z
        c3 = b1x * b2x + b1y * b2y + b1z * b2z
        x, y, z = st.pos
        flags, candidates = 0, None
        if eta_squared(c1, c2, c3) < ETA2_MIN:
            return self._estimate_one(st.pos, b, "coast", IN_PLANE, None)
        if cfg.predict and st.vel is not None:
            px, py, pz = x + st.vel[0], y + st.vel[1], z + st.vel[2]
        else:
            px, py, pz = x, y, z
        d_now = math.hypot(x, y) - 1.0
        d_pred = math.hypot(px, py) - 1.0
        near = cfg.lock and (st.locked or abs(d_now) <= cfg.close or abs(d_pred) <= cfg.close
                             or d_now * d_pred < 0.0)
        was_locked = st.locked
        if near:
            (lx, ly, lz), _, (l1, l2, l3), _ = lock_onto_cylinder(
                c1, c2, c3, k, 1.0 if z >= 0 else -1.0, cfg.lock_refine_steps)
            match = (l1 - c1) ** 2 + (l2 - c2) ** 2 + (l3 - c3) ** 2 <= cfg.costol
            if was_locked:
                plus, minus, _ = exit_points(x, y, z, c1, c2, c3, k)
                far = cfg.exit_distance is not None and max(
                    abs(math.hypot(plus[0], plus[1]) - 1.0),
                    abs(math.hypot(minus[0], minus[1]) - 1.0)) > cfg.exit_distance
                stay = match and not far
            else:
                stay = match
                if match:
                    st.anchor, st.anchor_vel, st.frames_locked = st.pos, st.vel, 0
            if stay:
                st.locked = True
                st.frames_locked += 1
                st.pos = (lx, ly, lz)
                return self._estimate_one(st.pos, b, "lock", 0, None)
            st.locked = False
        if near and was_locked:
            plus = polish(plus, c1, c2, c3, k, cfg.jclip, cfg.exit_refine_steps)
            minus = polish(minus, c1, c2, c3, k, cfg.jclip, cfg.exit_refine_steps)
            target = self._exit_target_one(st, C_true_world)
            dp = sum((a - t) ** 2 for a, t in zip(plus, target))
            dm = sum((a - t) ** 2 for a, t in zip(minus, target))
            new = plus if dp <= dm else minus
            candidates = (plus, minus)
            event = "exit"
            st.vel = st.anchor_vel
        else:
            nx, ny, nz, _, _, Z = basic_iteration(px, py, pz, c1, c2, c3, k, cfg.jclip,
                                                  cfg.newton_steps, cfg.max_newton_step)
            if Z < 0.0:
                flags |= NEGATIVE_Z
            new = (nx, ny, nz)
            if not (abs(nx) + abs(ny) + abs(nz) < DIVERGED_AT):  # also catches NaN
                new, flags = (px, py, pz), flags | DIVERGED
            event = "lock-rejected" if near else "basic"
            if not was_locked:
                st.vel = (new[0] - x, new[1] - y, new[2] - z)
        st.pos = new
        return self._estimate_one(new, b, event, flags, candidates)

    def _exit_target_one(self, st, C_true_world):
        if self.config.exit_selection == "oracle":
            return tuple(self.cylinder.to_canonical(np.asarray(C_true_world, float)).tolist())
        ax, ay, az = st.anchor
        if st.anchor_vel is None:
            return st.anchor
        m = st.frames_locked + 1
        vx, vy, vz = st.anchor_vel
        return (ax + m * vx, ay + m * vy, az + m * vz)

    def _to_world_one(self, p):
        (ox, oy, oz), (ex, ey, ez) = self._origin, self._axes
        x, y, z = p
        return (ox + x * ex[0] + y * ey[0] + z * ez[0],
                oy + x * ex[1] + y * ey[1] + z * ez[1],
                oz + x * ex[2] + y * ey[2] + z * ez[2])

    def _estimate_one(self, pos, bearings, event, flags, candidates) -> Estimate:
        C = self._to_world_one(pos)
        R = rotation_from_bearings_scalar(bearings, C, self._points_list)
        cand = None
        if candidates is not None:
            cand = np.array([self._to_world_one(candidates[0]), self._to_world_one(candidates[1])])
        state = LOCKED if self._one.locked else UNLOCKED
        return Estimate(np.array(C), np.array(R), state, cand, event, flags)

    # -- N tracks at once ----------------------------------------------------------------------
    def _step_batch(self, bearings_cam, C_true_world) -> Estimate:
        cfg, k, st = self.config, self._k, self._batch
        n = len(st["pos"])
        B = check_bearings(bearings_cam, batch=True)
        if len(B) != n:
            raise TrackError(f"bearings_cam has {len(B)} frames but the tracker was reset with "
                             f"{n} tracks")
        # Components as contiguous (N,) arrays, shared by the cosines and the orientation.
        bc = [tuple(np.ascontiguousarray(B[:, j, i]) for i in range(3)) for j in range(3)]
        (b1x, b1y, b1z), (b2x, b2y, b2z), (b3x, b3y, b3z) = bc
        c1 = b2x * b3x + b2y * b3y + b2z * b3z
        c2 = b3x * b1x + b3y * b1y + b3z * b1z
        c3 = b1x * b2x + b1y * b2y + b1z * b2z
        pos = st["pos"]
        flags = np.zeros(n, np.int64)
        event = np.zeros(n, np.int8)  # index into _EVENTS
        in_plane = eta_squared(c1, c2, c3) < ETA2_MIN
        pred = np.where((cfg.predict & st["have_vel"])[:, None], pos + st["vel"], pos)
        d_now = np.hypot(pos[:, 0], pos[:, 1]) - 1.0
        d_pred = np.hypot(pred[:, 0], pred[:, 1]) - 1.0
        was_locked = st["locked"].copy()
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
            stay = (l1 - c1[idx]) ** 2 + (l2 - c2[idx]) ** 2 + (l3 - c3[idx]) ** 2 <= cfg.costol
            held = was_locked[idx]
            j = idx[held]
            if j.size:
                plus, minus, _ = exit_points(pos[j, 0], pos[j, 1], pos[j, 2],
                                             c1[j], c2[j], c3[j], k)
                if cfg.exit_distance is not None:
                    far = np.maximum(np.abs(np.hypot(plus[0], plus[1]) - 1.0),
                                     np.abs(np.hypot(minus[0], minus[1]) - 1.0)) > cfg.exit_distance
                    stay[held] &= ~far
            j = idx[stay]
            new[j] = np.stack([lx[stay], ly[stay], lz[stay]], axis=1)
            locked_now[j] = True
            event[j] = _EVENTS.index("lock")
            entering = j[~was_locked[j]]
            st["anchor"][entering] = pos[entering]
            st["anchor_vel"][entering] = st["vel"][entering]
            st["have_anchor_vel"][entering] = st["have_vel"][entering]
            st["frames_locked"][entering] = 0
            st["frames_locked"][j] += 1
            leave = ~stay[held]
            j = idx[held][leave]
            exiting[j] = True
            if j.size:
                jc = (c1[j], c2[j], c3[j], k, cfg.jclip, cfg.exit_refine_steps)
                plus = np.stack(polish(tuple(p[leave] for p in plus), *jc), axis=1)
                minus = np.stack(polish(tuple(p[leave] for p in minus), *jc), axis=1)
                if cfg.exit_selection == "oracle":
                    target = self.cylinder.to_canonical(np.asarray(C_true_world, float))[j]
                else:
                    m = (st["frames_locked"][j] + 1)[:, None]
                    target = np.where(st["have_anchor_vel"][j][:, None],
                                      st["anchor"][j] + m * st["anchor_vel"][j], st["anchor"][j])
                use_plus = (np.sum((plus - target) ** 2, axis=1)
                            <= np.sum((minus - target) ** 2, axis=1))
                new[j] = np.where(use_plus[:, None], plus, minus)
                event[j] = _EVENTS.index("exit")
                st["vel"][j] = st["anchor_vel"][j]
                st["have_vel"][j] = st["have_anchor_vel"][j]
                candidates = np.full((n, 2, 3), np.nan)
                candidates[j, 0] = self.cylinder.to_world(plus)
                candidates[j, 1] = self.cylinder.to_world(minus)

        basic = ~in_plane & ~locked_now & ~exiting
        j = np.nonzero(basic)[0]
        if j.size:
            nx, ny, nz, _, _, Z = basic_iteration(pred[j, 0], pred[j, 1], pred[j, 2], c1[j], c2[j],
                                                  c3[j], k, cfg.jclip, cfg.newton_steps,
                                                  cfg.max_newton_step)
            res = np.stack([nx, ny, nz], axis=1)
            flags[j[Z < 0.0]] |= NEGATIVE_Z
            bad = ~(np.abs(res).sum(axis=1) < DIVERGED_AT)
            res[bad] = pred[j][bad]
            flags[j[bad]] |= DIVERGED
            new[j] = res
            event[j[near[j]]] = _EVENTS.index("lock-rejected")
            fresh = j[~was_locked[j]]
            st["vel"][fresh] = new[fresh] - pos[fresh]
            st["have_vel"][fresh] = True

        flags[in_plane] |= IN_PLANE
        event[in_plane] = _EVENTS.index("coast")
        st["locked"] = np.where(in_plane, was_locked, locked_now)
        st["pos"] = new
        C = self.cylinder.to_world(new)
        rows = rotation_components(bc, tuple(np.ascontiguousarray(C[:, i]) for i in range(3)),
                                   self._points_list)
        R = np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)
        state = np.where(st["locked"], LOCKED, UNLOCKED)
        return Estimate(C, R, state, candidates, _EVENT_NAMES[event], flags)
