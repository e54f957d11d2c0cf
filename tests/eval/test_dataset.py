"""eval.Dataset round-trips what p3p render and p3p detect wrote."""

import json

import numpy as np
import pytest

import eval as p3p_eval
from eval.errors import EvalError


def test_dataset_round_trips_render_and_detect_outputs(tracked_dataset):
    ds = p3p_eval.Dataset(tracked_dataset)
    rows = [json.loads(line) for line in (tracked_dataset / "frames.jsonl").read_text().splitlines()]
    assert len(ds) == len(rows) and ds.has_detections
    f = ds[3]
    assert f.index == rows[3]["index"]
    assert np.allclose(f.C_world, rows[3]["C_world"])
    assert np.allclose(f.R_world_cam, rows[3]["R_world_cam"])
    assert np.allclose(f.K, json.loads((tracked_dataset / "camera.json").read_text())["K"])
    proj = f.tag_projections
    assert set(proj) == {int(k) for k in rows[3]["tags"]}
    assert f.image.shape[:2] == (480, 640)
    # Bearings from the detections point at the control points seen from the true pose.
    b = f.bearings_cam
    v = (ds.points_world - f.C_world) @ f.R_world_cam
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.sum(b * v, axis=1), -1, 1))).max() < 0.05
    traj = ds.trajectory()
    assert traj.C_world.shape == (len(ds), 3)
    assert np.allclose(traj.C_world[3], f.C_world)
    assert [fr.index for fr in ds] == list(traj.index)
    assert ds[-1].index == traj.index[-1]


def test_images_are_read_only_when_asked_for(tracked_dataset):
    ds = p3p_eval.Dataset(tracked_dataset)
    f = ds[0]
    assert "image" not in f.__dict__
    f.image
    assert "image" in f.__dict__
    assert "image" not in ds[0].__dict__  # a fresh frame object holds no copy


def test_bad_indexing_and_missing_files_are_clear(tracked_dataset, tmp_path):
    ds = p3p_eval.Dataset(tracked_dataset)
    with pytest.raises(IndexError, match="out of range"):
        ds[len(ds)]
    with pytest.raises(TypeError):
        ds["a"]
    with pytest.raises(EvalError, match="does not exist"):
        p3p_eval.Dataset(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(EvalError, match="frames.jsonl is missing"):
        p3p_eval.Dataset(tmp_path / "empty")
