"""eval.palette: one colour per method in every picture, the ground truth apart from them all."""

import numpy as np

from eval import palette
from eval.methods import DEFAULT_METHODS, builtin_methods


def test_every_method_of_a_run_gets_its_own_colour_and_none_is_the_ground_truths():
    names = builtin_methods() + [m + "+smooth" for m in builtin_methods()] + ["my:Tracker"]
    colours = palette.method_colours(names)
    assert list(colours) == names
    assert len(set(colours.values())) == len(names)
    gt = np.array(palette.GROUND_TRUTH)
    for c in colours.values():
        assert np.abs(np.array(c) - gt).sum() > 150     # far from magenta


def test_a_built_in_method_keeps_its_colour_whatever_runs_beside_it():
    alone = palette.method_colours(["rieck"])["rieck"]
    assert palette.method_colours(list(DEFAULT_METHODS))["rieck"] == alone
    assert palette.method_colours(["zzz", "aaa", "rieck"])["rieck"] == alone
    assert palette.method_colours(["poselib", "rieck-basic"]) == {
        "poselib": palette.method_colours(list(DEFAULT_METHODS))["poselib"],
        "rieck-basic": palette.method_colours(list(DEFAULT_METHODS))["rieck-basic"]}


def test_other_methods_take_colours_by_name_not_by_order():
    assert palette.method_colours(["b:X", "a:Y"]) == palette.method_colours(["a:Y", "b:X"])


def test_matplotlib_gets_the_same_colour_as_rerun():
    assert palette.mpl((255, 0, 255)) == (1.0, 0.0, 1.0)
    assert palette.mpl(palette.with_alpha((10, 20, 30), 51))[3] == 0.2
