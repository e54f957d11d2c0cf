"""The filter's motion model: constant velocity with white acceleration noise.

The state of one hypothesis is s = (p, v): position p and velocity v per frame, in the canonical
frame (units of the circumradius R, time in frames). From one frame to the next

    p' = p + v + a / 2,   v' = v + a,   a ~ N(0, q^2 I3)

so the transition is F = [[I, I], [0, I]] and the process noise the discrete white-noise
acceleration Q = q^2 [[I/4, I/2], [I/2, I]] (Bar-Shalom et al., Estimation with Applications to
Tracking and Navigation, section 6.3.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import TrackError


@dataclass(frozen=True)
class ConstantVelocity:
    """Constant velocity with white acceleration noise.

    process_noise : q, the standard deviation of the acceleration per axis, in R per frame^2.
    """

    process_noise: float = 3e-3

    def __post_init__(self):
        q = self.process_noise
        if not (isinstance(q, (int, float)) and math.isfinite(q) and q > 0):
            raise TrackError(f"ConstantVelocity.process_noise must be a positive number of R per "
                             f"frame^2, got {q!r}")

    @property
    def F(self) -> np.ndarray:
        """(6, 6) transition matrix."""
        F = np.eye(6)
        F[:3, 3:] = np.eye(3)
        return F

    @property
    def Q(self) -> np.ndarray:
        """(6, 6) process noise covariance."""
        q2 = self.process_noise ** 2
        Q = np.zeros((6, 6))
        i = np.arange(3)
        Q[i, i] = q2 / 4.0
        Q[i, i + 3] = Q[i + 3, i] = q2 / 2.0
        Q[i + 3, i + 3] = q2
        return Q

    def predict(self, mean, cov):
        """Moments one frame on: mean (..., 6), cov (..., 6, 6) -> (mean', cov')."""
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
        return m, P + self.Q
