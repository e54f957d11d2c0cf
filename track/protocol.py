"""The tracker protocol: what every method the pipeline runs side by side follows.

:class:`track.RieckTracker` and the solver-based trackers follow it, and so can a user's own
class (``p3p track DIR --methods mypkg.trackers:MyTracker``)::

    class MyTracker:
        def __init__(self, points_world, camera=None): ...  # (3, 3) control points P1..P3;
                                                       # camera (optional): size, K, distortion
        def reset(self, C_world) -> None: ...          # (3,) initial optical centre, world frame
        def step(self, bearings_cam, C_true_world=None) -> track.Estimate: ...

``step`` takes (3, 3) unit bearings (rows P1, P2, P3, camera frame; see
:mod:`track.conventions`) and returns an :class:`track.Estimate` (C_world, R_world_cam, state,
optionally candidates, event, flags). ``C_true_world`` is passed only to methods that declare
``uses_truth = True`` (oracle studies); others receive None.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .estimate import Estimate


@runtime_checkable
class Tracker(Protocol):
    def reset(self, C_world) -> None: ...

    def step(self, bearings_cam, C_true_world=None) -> Estimate: ...
