"""Scale: the same scene at R = 1e-3 m, 1 m and 1e3 m gives the same track in units of R, for
every tracker and solver (exact bearings, a path that keeps away from the danger cylinder; on
the cylinder the peers' double root is found or lost by round-off, whatever the scale)."""

import numpy as np
import pytest

from eval.methods import builtin_methods, make_tracker
from track import DangerCylinder
from track.testing import bearings, look_at, points_on_circle


def _track(name, scale):
    P = points_on_circle(radius=1.0) * scale
    cyl = DangerCylinder(P)
    t = np.arange(25)
    rho = 1.6 - 0.015 * t                       # 1.6 R to 1.24 R: never near the cylinder
    can = np.stack([rho * np.cos(0.7 + 0.01 * t), rho * np.sin(0.7 + 0.01 * t),
                    2.0 + 0.01 * t], axis=1)
    C = cyl.to_world(can)
    B = bearings(P, C, look_at(C, P.mean(axis=0)))
    trk = make_tracker(name, P, bearing_noise_rad=1e-6)
    kw = {"C_true_world": None}
    trk.reset(C[0])
    out = []
    for i, b in enumerate(B):
        if getattr(trk, "uses_truth", False) or name == "rieck-oracle":
            kw = {"C_true_world": C[i]}
        out.append(trk.step(b, **kw).C_world)
    return (np.array(out) - cyl.center_world) / cyl.radius


@pytest.mark.parametrize("name", builtin_methods())
def test_the_track_in_units_of_R_does_not_depend_on_the_scene_scale(name):
    ref = _track(name, 1.0)
    for scale in (1e-3, 1e3):
        assert np.abs(_track(name, scale) - ref).max() <= 1e-9, scale
