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
FLAG_NAMES = {IN_PLANE: "in-plane", NEGATIVE_Z: "negative-Z", DIVERGED: "diverged"}


def describe_flags(flags: int) -> tuple[str, ...]:
    """Names of the bits set in one track's flags."""
    return tuple(name for bit, name in FLAG_NAMES.items() if int(flags) & bit)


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
        :data:`DIVERGED`; :func:`describe_flags` names them.
    """

    C_world: np.ndarray
    R_world_cam: np.ndarray
    state: str | np.ndarray
    candidates: np.ndarray | None = None
    event: str | np.ndarray = "basic"
    flags: int | np.ndarray = 0

    @property
    def locked(self):
        return np.asarray(self.state) == LOCKED
