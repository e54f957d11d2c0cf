"""Inputs the fuzzers found that once ended in another exception (a traceback from ``p3p``), each
now a one-line project error saying what is wrong, or a record left out."""

import json
import tomllib

import pytest

import scenes
from detect import DetectError
from eval.errors import EvalError
from render import RenderError

from .crash import TINY_SCENE
from .test_fuzz_readers import dataset_copy


def _lines(path_bytes, edit):
    rows = [json.loads(line) for line in path_bytes.decode().splitlines()]
    edit(rows[0])
    return "".join(json.dumps(r) + "\n" for r in rows).encode()


def _eval_dataset(root):
    from eval import Dataset

    return Dataset(root)


def _read_dataset(root):
    from detect import read_dataset

    return read_dataset(root)


def _read_control_tags(root):
    from eval.sequence import read_control_tags

    return read_control_tags(root)


def _read_detections(root):
    from detect import read_detections

    return read_detections(root)


def _evaluate(root):
    from eval.metrics import evaluate

    return evaluate(root, ["rieck"])


CASES = {
    "camera.json without K": ("camera.json", lambda b: json.dumps(
        {k: v for k, v in json.loads(b).items() if k != "K"}).encode(), _eval_dataset,
        EvalError, r"camera.json: K: is missing: \[\[fx"),
    "camera.json not UTF-8": ("camera.json", lambda b: b"\xfb" + b, _eval_dataset, EvalError,
                              "not readable JSON"),
    "a tag id that is null": ("tags.json", lambda b: json.dumps(
        {"tags": [dict(t, id=None) if k == 0 else t
                  for k, t in enumerate(json.loads(b)["tags"])]}).encode(), _read_dataset,
        DetectError, r"tags.json: tags\[0\].id: = None is not an integer"),
    "a tag size that is a list": ("tags.json", lambda b: json.dumps(
        {"tags": [dict(t, size=[1]) for t in json.loads(b)["tags"]]}).encode(),
        _read_control_tags, EvalError,
        r"tags.json: tags\[0\].size: = \[1\] is not a finite number"),
    "tags that are null": ("tags.json", lambda b: b'{"tags": [null, null, null]}',
                           _read_control_tags, EvalError,
                           r"tags.json: tags\[0\]: must be a table, got NoneType; "
                           r'expected \{"tags"'),
    "a frame without C_world": ("frames.jsonl", lambda b: _lines(b, lambda r: r.pop("C_world")),
                                _eval_dataset, EvalError,
                                r"line 1: C_world: is missing: \[x, y, z\], the camera centre"),
    "a detection whose index does not fit 64 bits": ("detections.jsonl", lambda b: _lines(
        b, lambda r: r.update(index=1e300)), _read_detections, DetectError,
        r"line 1 is not a detections record: index: = 1e\+300 is not an integer"),
    "a frame whose index does not fit 64 bits": ("frames.jsonl", lambda b: _lines(
        b, lambda r: r.update(index=10 ** 30)), _eval_dataset, EvalError,
        r"line 1: index: = 10+ is impossible: a frame index is a whole number from 0 to 2\^63"),
    "a frame whose index is infinite": ("frames.jsonl", lambda b: _lines(
        b, lambda r: r.update(index=float("inf"))), _read_dataset, DetectError,
        "line 1: index: = inf is not an integer"),
    "a frame whose tag has ragged corners": ("frames.jsonl", lambda b: _lines(
        b, lambda r: r["tags"]["0"].update(corners_px=[[1, 2], [3]])), _eval_dataset, EvalError,
        r"line 1: tags.0.corners_px: = \[\[1, 2\], \[3\]\] is not a 4 x 2 list of finite numbers"),
    "a detection record whose tags are null": ("detections.jsonl", lambda b: _lines(
        b, lambda r: r.update(tags=None)), _read_detections, DetectError,
        "line 1 is not a detections record: tags: must be a table, got NoneType"),
    "a detection with an infinite hamming": ("detections.jsonl", lambda b: _lines(
        b, lambda r: r["tags"]["0"].update(hamming=float("inf"))), _eval_dataset, EvalError,
        "line 1 is not a detections record: ValueError: tags.0.hamming: = inf is not valid: "
        "Input should be a finite number"),
    "an estimate without state": ("estimates/rieck.jsonl", lambda b: _lines(
        b, lambda r: r.pop("state")), _evaluate, EvalError, "line 1: state must be a string"),
    "an estimate with a 2 x 3 covariance": ("estimates/rieck.jsonl", lambda b: _lines(
        b, lambda r: r.update(covariance=[[1, 0, 0], [0, 1, 0]])), _evaluate, EvalError,
        "covariance must be 3 x 3"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_damaged_dataset_file_is_one_line_saying_what_is_wrong(inputs, case):
    name, damage, reader, error, words = CASES[case]
    base = inputs["track"] / "ds"
    with dataset_copy(base, {name: damage((base / name).read_bytes())}) as root:
        with pytest.raises(error, match=words) as info:
            reader(root)
    assert "\n" not in str(info.value)


def test_a_path_sampled_too_finely_is_a_scene_error_not_hours_of_work():
    d = tomllib.loads(TINY_SCENE)
    d["trajectory"][0]["speed_R"] = 1e-7
    with pytest.raises(scenes.SceneError, match=r"trajectory\[0\].speed_R: gives 6e\+06 frames; "
                                                "a scene has at most 100000"):
        scenes.load(d)
    d["trajectory"] = [{"kind": "random", "frames": 10**9}]
    with pytest.raises(scenes.SceneError, match=r"trajectory\[0\].frames: gives 1e\+09"):
        scenes.load(d)


@pytest.mark.parametrize("where", ["top", "background"])
def test_an_unknown_key_holding_a_newline_is_named_on_one_line(where):
    d = tomllib.loads(TINY_SCENE)
    (d if where == "top" else d["background"])["odd\nkey"] = 1
    with pytest.raises(scenes.SceneError, match=r'"odd\\nkey": unknown key') as info:
        scenes.load(d)
    assert "\n" not in str(info.value)


def test_a_sweep_trajectory_named_with_a_newline_is_named_on_one_line(tmp_path):
    from render.sweep import expand_sweep

    (tmp_path / "sweep.toml").write_text('scenes = ["paper-crossing"]\n'
                                         '[trajectories]\n"a\\nb" = 3\n')
    with pytest.raises(RenderError, match=r'trajectories."a\\nb" must be') as info:
        expand_sweep(tmp_path / "sweep.toml", tmp_path / "out")
    assert "\n" not in str(info.value)


def test_a_ground_crowded_with_boxes_is_a_scene_error_not_hours_of_work():
    d = tomllib.loads(TINY_SCENE)
    d["background"]["props"] = 10**7
    with pytest.raises(scenes.SceneError, match=r"background.props: = 10000000 is impossible: "
                                                "give 0 to 1000 boxes"):
        scenes.load(d)


@pytest.mark.parametrize("text,words", [
    (b"\xa2scenes = []", "cannot be read as UTF-8 text"),
    (b'scenes = ["paper-crossing"]\n[render]\nquality = []', r"quality \[\] is unknown"),
    (b'scenes = ["paper-crossing"]\nseeds = 4611686018427387904',
     "expands into 4611686018427387904 sequences .* at most 10000"),
])
def test_a_bad_sweep_is_a_render_error(tmp_path, text, words):
    from render.sweep import expand_sweep

    (tmp_path / "sweep.toml").write_bytes(text)
    with pytest.raises(RenderError, match=words):
        expand_sweep(tmp_path / "sweep.toml", tmp_path / "out")


def test_manifest_lines_that_are_not_sequence_records_are_left_out(tmp_path):
    from render.manifest import Manifest, read_manifest

    good = {"id": "a", "status": "done"}
    (tmp_path / "manifest.jsonl").write_bytes(
        b'{\n{"id": [1]}\n\xfb\xfe\n[1, 2]\n' + json.dumps(good).encode() + b"\n")
    assert read_manifest(tmp_path) == [good]
    assert Manifest(tmp_path, ["a"]).records == {"a": good}
