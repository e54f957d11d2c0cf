"""What a tracker's ``step`` returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

UNLOCKED = "unlocked"
LOCKED = "locked"


@dataclass
class Estimate:
    """A tracker's estimate for one frame, for one track or a batch of N tracks.

    Attributes
    ----------
    C_world : (3,) or (N, 3) optical centre in world coordinates.
    R_world_cam : (3, 3) or (N, 3, 3) camera-to-world rotation.
    state : ``"unlocked"`` or ``"locked"`` (str, or (N,) array of str for a batch).
    candidates : (2, 3) or (N, 2, 3) world positions of the two exit-cylinder candidates on the
        frame where the tracker left the cylinder, else None (all-NaN rows for batch members
        that did not exit this frame).
    event : what the step did: ``"basic"``, ``"lock"`` (on or stayed on the cylinder),
        ``"lock-rejected"`` (near the cylinder, cosines too far: basic-iteration instead),
        ``"exit"``, ``"predicted-crossing"`` (see :mod:`track.rieck`).
    flags : extra remarks, for example ``"negative-Z"`` when system (2) gave z^2 < 0.
    """

    C_world: np.ndarray
    R_world_cam: np.ndarray
    state: str | np.ndarray
    candidates: np.ndarray | None = None
    event: str | np.ndarray = "basic"
    flags: tuple[str, ...] | list = field(default_factory=tuple)

    @property
    def locked(self):
        return np.asarray(self.state) == LOCKED
