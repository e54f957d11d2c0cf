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
    """

    process_noise: float = 3e-3
    manoeuvre_noise: float = 0.05
    manoeuvre_probability: float = 0.01

    def __post_init__(self):
        for name in ("process_noise", "manoeuvre_noise"):
            q = getattr(self, name)
            if not (isinstance(q, (int, float)) and math.isfinite(q) and q > 0):
                raise TrackError(f"ConstantVelocity.{name} must be a positive number (R, per "
                                 f"frame), got {q!r}")
        pi = self.manoeuvre_probability
        if not (isinstance(pi, (int, float)) and math.isfinite(pi) and 0 <= pi < 1):
            raise TrackError(f"ConstantVelocity.manoeuvre_probability must be a number in "
                             f"[0, 1), got {pi!r}")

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

    @staticmethod
    def _Q(q):
        q2 = q ** 2
        Q = np.zeros((6, 6))
        i = np.arange(3)
        Q[i, i] = q2 / 4.0
        Q[i, i + 3] = Q[i + 3, i] = q2 / 2.0
        Q[i + 3, i + 3] = q2
        return Q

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
