"""What a tracker's ``step`` returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNLOCKED = "unlocked"
LOCKED = "locked"

# Bits of Estimate.flags.
IN_PLANE = 1        # eta ~ 0: camera in the control points' plane; frame not used, pose kept
NEGATIVE_Z = 2      # system (2) gave z^2 < 0; clamped to the plane (z = 0)
DIVERGED = 4        # the Newton step was not finite; the prediction was kept
BAD_BEARINGS = 8    # bearings not finite or not unit length; frame not used, pose kept
FLAG_NAMES = {IN_PLANE: "in-plane", NEGATIVE_Z: "negative-Z", DIVERGED: "diverged",
              BAD_BEARINGS: "bad-bearings"}


def describe_flags(flags: int) -> tuple[str, ...]:
    """Names of the bits set in one track's flags."""
    return tuple(name for bit, name in FLAG_NAMES.items() if int(flags) & bit)


@dataclass(slots=True)
class Hypotheses:
    """Competing positions a tracker keeps beside the one it reports, best first.

    C_world : (H, 3) world positions, or (N, H, 3) for a batch (NaN rows where a track has
        fewer than H).
    weight : (H,) or (N, H) posterior weights (the reported hypothesis holds the rest of 1).

    Iterating over one track's hypotheses gives (C_world (3,), weight) pairs.
    """

    C_world: np.ndarray
    weight: np.ndarray

    def __iter__(self):
        if np.ndim(self.weight) != 1:
            raise TypeError("iterate over one track's hypotheses, not a batch's")
        return iter([(c, float(w)) for c, w in zip(self.C_world, self.weight)])

    def __len__(self):
        return int(np.shape(self.weight)[-1])


@dataclass(slots=True)
class Estimate:
    """A tracker's estimate for one frame, for one track or a batch of N tracks.

    Attributes
    ----------
    C_world : (3,) or (N, 3) optical centre in world coordinates.
    R_world_cam : (3, 3) or (N, 3, 3) camera-to-world rotation.
    state : ``"unlocked"`` or ``"locked"`` (str, or (N,) array of str for a batch).
    candidates : (2, 3) or (N, 2, 3) world positions of the two exit candidates on a frame where
        the tracker left the cylinder, else None (NaN rows for batch members that did not).
    event : what the step did (str or (N,) array): ``"basic"`` (basic-iteration),
        ``"lock"`` (on, or staying on, the cylinder), ``"lock-rejected"`` (near the cylinder but
        the cosines did not match: basic-iteration), ``"exit"`` (exit-cylinder), ``"coast"``
        (frame unusable, pose kept).
    flags : int bitmask (or (N,) array) of :data:`IN_PLANE`, :data:`NEGATIVE_Z`,
        :data:`DIVERGED`, :data:`BAD_BEARINGS`; :func:`describe_flags` names them. A frame with
        bad bearings (not finite, not unit) is not used: event ``"coast"``, the position kept
        and R_world_cam NaN.
    covariance : (3, 3) or (N, 3, 3) world-frame covariance of C_world (world units squared),
        or None for trackers that carry no uncertainty.
    hypotheses : :class:`Hypotheses`, the competing positions other than the one reported, or
        None for trackers that keep a single answer.
    """

    C_world: np.ndarray
    R_world_cam: np.ndarray
    state: str | np.ndarray
    candidates: np.ndarray | None = None
    event: str | np.ndarray = "basic"
    flags: int | np.ndarray = 0
    covariance: np.ndarray | None = None
    hypotheses: "Hypotheses | None" = None

    @property
    def locked(self):
        return np.asarray(self.state) == LOCKED
