"""The filter's configuration (:class:`track.tracker.filter.FilterTracker`): its parameters
grouped by what they model, each checked where it is made."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import TrackError
from .motion import ConstantVelocity
from .paper import CLOSE

#: The detector's centre error, 2-D RMS in pixels (detect/README.md: 0.016-0.03 px on renders).
DETECTOR_PIXEL_NOISE_PX = 0.03
#: Bearing noise without a camera to derive it from, in rad per axis.
DEFAULT_BEARING_NOISE_RAD = 4e-5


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
    """The state a reset gives: position and velocity standard deviations (R, R per frame).

    known_velocity_std : the velocity's standard deviation when the reset is given a velocity.
    """

    position_std: float = 0.02
    velocity_std: float = 0.02
    known_velocity_std: float = 1e-3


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
        _check_positive("Start.known_velocity_std", self.start.known_velocity_std)
