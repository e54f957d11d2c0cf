"""The method registry: names map to the selection rules the README describes."""

import numpy as np
import pytest

from eval.errors import EvalError
from eval.methods import builtin_methods, make_tracker
from track.testing import bearings, look_at, points_on_circle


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


def _frame_on_the_cylinder(noise_rad, seed):
    """A frame 2.6 R up on the danger cylinder of the paper's layout, with bearing noise."""
    from eval.tracking import FrameInput
    from track import DangerCylinder

    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    C = cyl.to_world(np.array([np.cos(0.4), np.sin(0.4), 2.6]))
    b = bearings(P, C, look_at(C, P.mean(axis=0)))
    b = b + np.random.default_rng(seed).normal(scale=noise_rad, size=b.shape)
    return P, C, FrameInput(0, True, b / np.linalg.norm(b, axis=1, keepdims=True), None)


def test_tag_initialisation_falls_back_to_the_tag_pose_without_a_nearby_solution(monkeypatch):
    """On the cylinder noise can leave only far solutions; the nearest of them must not become
    the start, the tag's own pose (here 0.02 R off) is better."""
    import eval.tracking as tracking
    from eval.sequence import ControlTags
    from track.solvers import solve_p3p

    for seed in range(50):
        P, C, frame = _frame_on_the_cylinder(5e-5, seed)
        sol = solve_p3p(frame.bearings[None], P[None], method="gao-chen")
        Cs = sol.C_world[0][sol.valid[0]]
        if Cs.size == 0 or np.min(np.linalg.norm(Cs - C, axis=1)) > 0.5:
            break
    else:
        pytest.fail("no frame without a solution near the truth in 50 seeds")
    guess = C + np.array([0.03, 0.0, 0.0])
    monkeypatch.setattr(tracking, "tag_pose", lambda *a: guess)
    tags = ControlTags(ids=(0, 1, 2), sizes=(0.1, 0.1, 0.1), points_world=P,
                       corners_world=np.zeros((3, 4, 3)))
    start = tracking.initial_centre(frame, 0, "tag", None, tags, None)
    assert np.allclose(start, guess)
    # and with exact bearings the solution nearest the tag's pose is taken, not the pose
    P, C, frame = _frame_on_the_cylinder(0.0, 0)
    start = tracking.initial_centre(frame, 0, "tag", None, tags, None)
    assert np.linalg.norm(start - C) < 1e-6
