"""The filter's motion model: constant velocity with white acceleration noise.

The state of one hypothesis is s = (p, v): position p and velocity v per frame, in the canonical
frame (units of the circumradius R, time in frames). From one frame to the next

    p' = p + v + a / 2,   v' = v + a,   a ~ N(0, q^2 I3)

so the transition is F = [[I, I], [0, I]] and the process noise the discrete white-noise
acceleration Q = q^2 [[I/4, I/2], [I/2, I]] (Bar-Shalom et al., Estimation with Applications to
Tracking and Navigation, section 6.3.2).

A camera also turns, stops or jumps now and then. In a frame of manoeuvre, with prior
probability pi, the position also jumps by N(0, q_m^2 I3) and the velocity changes by an
independent N(0, q_m^2 I3): Q_m = Q + q_m^2 I6. The two are independent on purpose. With the
white-acceleration form q_m^2 [[I/4, I/2], [I/2, I]] a position surprise d would be read as an
acceleration 2 d, the velocity would overshoot by as much and the next frames would ring (an
alpha-beta filter with beta = 2, on the edge of stability). This is the two-model mixture of
Bar-Shalom's section 11.6, of which the filter keeps, per hypothesis and frame, the model the
frame's evidence prefers.

A camera also often moves in a nearly straight line for many frames, far straighter than the
process noise allows for. A third model, the quiet one, says so: the same constant velocity with
the much smaller acceleration noise q_quiet, Q_quiet = Q(q_quiet), with prior probability p_q
among the frames without a manoeuvre. It enters a hypothesis's weight only (its evidence is
mixed into the frame's evidence); the moments stay those of the plain model or the manoeuvre's.
Near the cylinder it tells apart two P3P branches that both explain every frame: under the
plain model's wide prior each frame's evidence is about the prior's density at the branch's
position divided by |det dc/dp|, which favours the branch where the cosines are less sensitive,
whatever its path; under the quiet prior the evidence is the density of the cosines about the
branch's straight-line prediction, which favours the branch that the past predicts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import TrackError


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class ConstantVelocity:
    """Constant velocity with white acceleration noise.

    process_noise : q, the standard deviation of the acceleration per axis, in R per frame^2.
    manoeuvre_noise : q_m, the standard deviation per axis of the position jump (R) and of the
        velocity change (R per frame) in a frame of manoeuvre.
    manoeuvre_probability : pi, the prior probability of a manoeuvre in a frame, in [0, 1).
    quiet_noise : q_quiet, the acceleration's standard deviation per axis in the quiet model,
        R per frame^2 (meant to be well below process_noise).
    quiet_probability : p_q, the quiet model's prior probability in a frame without a
        manoeuvre, in [0, 1); 0 turns the quiet model off.
    speed_prior : sigma_s, R per frame, or None: a heavy-tailed prior on the velocity,
        p(v) proportional to 1 / (1 + |v|^2 / sigma_s^2), which weighs the branches (each frame
        multiplies a hypothesis's weight by it) and leaves the prediction as it is. Two P3P
        branches that both explain every frame then differ by how fast they move: the other
        solution of a slow camera near the cylinder moves several times faster than the
        camera. Beyond sigma_s the factor depends on the ratio of the speeds only, so a fast
        camera is not outweighed by a slightly slower branch (a Gaussian prior would be).
    """

    process_noise: float = 3e-3
    manoeuvre_noise: float = 0.05
    manoeuvre_probability: float = 0.01
    quiet_noise: float = 3e-4
    quiet_probability: float = 0.5
    speed_prior: float | None = 0.01

    def __post_init__(self):
        for name in ("process_noise", "manoeuvre_noise", "quiet_noise"):
            q = getattr(self, name)
            if not (isinstance(q, (int, float)) and math.isfinite(q) and q > 0):
                raise TrackError(f"ConstantVelocity.{name} must be a positive number (R, per "
                                 f"frame), got {q!r}")
        s = self.speed_prior
        if s is not None and not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
            raise TrackError(f"ConstantVelocity.speed_prior must be a positive number (R per "
                             f"frame) or None, got {s!r}")
        pi = self.manoeuvre_probability
        if not (isinstance(pi, (int, float)) and math.isfinite(pi) and 0 <= pi < 1):
            raise TrackError(f"ConstantVelocity.manoeuvre_probability must be a number in "
                             f"[0, 1), got {pi!r}")
        pq = self.quiet_probability
        if not (isinstance(pq, (int, float)) and math.isfinite(pq) and 0 <= pq < 1):
            raise TrackError(f"ConstantVelocity.quiet_probability must be a number in [0, 1), "
                             f"got {pq!r}")

    # The matrices are computed once per model and read-only (the model is frozen).
    @cached_property
    def F(self) -> np.ndarray:
        """(6, 6) transition matrix."""
        F = np.eye(6)
        F[:3, 3:] = np.eye(3)
        return _read_only(F)

    @cached_property
    def Q(self) -> np.ndarray:
        """(6, 6) process noise covariance."""
        return _read_only(self._Q(self.process_noise))

    @cached_property
    def Q_manoeuvre(self) -> np.ndarray:
        """(6, 6) process noise covariance in a frame of manoeuvre."""
        return _read_only(self.Q + self.manoeuvre_noise ** 2 * np.eye(6))

    @cached_property
    def Q_manoeuvre_extra(self) -> np.ndarray:
        """(6, 6) Q_manoeuvre - Q: what a manoeuvre adds to the process noise."""
        return _read_only(self.Q_manoeuvre - self.Q)

    @cached_property
    def Q_quiet_swap(self) -> np.ndarray:
        """(6, 6) Q(q_quiet) - Q: what the quiet model's prior differs by from the plain one's."""
        return _read_only(self._Q(self.quiet_noise) - self.Q)

    @staticmethod
    def _Q(q):
        q2 = q ** 2
        Q = np.zeros((6, 6))
        i = np.arange(3)
        Q[i, i] = q2 / 4.0
        Q[i, i + 3] = Q[i + 3, i] = q2 / 2.0
        Q[i + 3, i + 3] = q2
        return Q

    def log_speed_prior(self, velocity) -> np.ndarray | float:
        """log of the speed prior's factor, -log(1 + |v|^2 / sigma_s^2), for velocities
        (..., 3); 0 without a prior."""
        if self.speed_prior is None:
            return 0.0
        v = np.asarray(velocity, float)
        return -np.log1p(np.einsum("...i,...i->...", v, v) / self.speed_prior ** 2)

    def predict(self, mean, cov, manoeuvre: bool = False):
        """Moments one frame on: mean (..., 6), cov (..., 6, 6) -> (mean', cov'); with
        ``manoeuvre`` under the manoeuvre's process noise."""
        mean = np.asarray(mean, float)
        cov = np.asarray(cov, float)
        m = mean.copy()
        m[..., :3] += mean[..., 3:]
        # F P F^T written out in blocks: [[Ppp + Ppv + Pvp + Pvv, Ppv + Pvv], [Pvp + Pvv, Pvv]].
        Ppp, Ppv = cov[..., :3, :3], cov[..., :3, 3:]
        Pvp, Pvv = cov[..., 3:, :3], cov[..., 3:, 3:]
        P = np.empty_like(cov)
        P[..., :3, :3] = Ppp + Ppv + Pvp + Pvv
        P[..., :3, 3:] = Ppv + Pvv
        P[..., 3:, :3] = Pvp + Pvv
        P[..., 3:, 3:] = Pvv
        return m, P + (self.Q_manoeuvre if manoeuvre else self.Q)
