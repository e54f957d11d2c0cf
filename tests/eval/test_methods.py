"""The method registry: names map to the selection rules the README describes."""

import numpy as np
import pytest

from eval.errors import EvalError
from eval.methods import builtin_methods, make_tracker
from track.synthetic import bearings, look_at, points_on_circle


def test_every_solver_comes_in_four_flavours():
    names = set(builtin_methods())
    for solver in ("grunert", "gao-chen", "opencv-p3p", "opencv-ap3p"):
        for suffix in ("", "+cv", "+hold", "+cv+hold"):
            assert solver + suffix in names
    assert "grunert-lock" in names


@pytest.mark.parametrize("name, expected", [("gao-chen", "solve"), ("gao-chen+cv", "solve"),
                                            ("gao-chen+hold", "coast"),
                                            ("gao-chen+cv+hold", "coast")])
def test_the_named_methods_always_take_the_nearest_and_hold_keeps_the_pose(name, expected):
    """The paper's rule takes the nearest solution however far it is; ``+hold`` keeps the
    previous position when that solution is more than 0.25 R away."""
    P = points_on_circle(radius=1.0)
    C = np.array([0.3, 1.8, 2.5])
    b = bearings(P, C, look_at(C, [0, 0, 0]))
    start = C + np.array([0.0, 0.0, 1.0])  # 1 R from every solution near the truth
    trk = make_tracker(name, P)
    trk.reset(start)
    est = trk.step(b)
    assert est.event == expected
    if expected == "coast":
        assert np.allclose(est.C_world, start)
    else:
        assert np.linalg.norm(est.C_world - C) < 1e-6


def test_an_unknown_method_names_the_known_ones():
    with pytest.raises(EvalError, match="gao-chen\\+cv\\+hold"):
        make_tracker("gao-chen+hold+cv", points_on_circle())
