"""``p3p render`` and ``p3p dataset``: thin over render_sequence / render_datasets."""

import json

import pytest

from eval.cli import main

from .conftest import small_scene_dict


def _write_scene(path, **changes):
    d = small_scene_dict()
    d.update(changes)
    lines = []

    def emit(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, (dict, list)) or (
            isinstance(v, list) and not (v and isinstance(v[0], dict)))}
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {json.dumps(v)}")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}" if prefix else k, v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{k}]]")
                    lines.extend(f"{kk} = {json.dumps(vv)}" for kk, vv in item.items())
    emit("", d)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_render_command_writes_a_dataset(tmp_path, capsys, llvm_variant):
    scene = _write_scene(tmp_path / "small.toml")
    rc = main(["render", "--scene", str(scene), "--out", str(tmp_path / "out"), "--frames", "2",
               "--no-progress"])
    assert rc == 0
    assert len(list((tmp_path / "out" / "images").iterdir())) == 2
    assert "2 frames" in capsys.readouterr().out


def test_a_bad_scene_is_one_line_on_stderr_and_exit_code_2(tmp_path, capsys):
    scene = _write_scene(tmp_path / "bad.toml", fps=-1.0)
    rc = main(["render", "--scene", str(scene), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "fps" in err and len(err.strip().splitlines()) == 1


def test_dataset_command_renders_sequences_in_parallel_processes(tmp_path, llvm_variant):
    a = _write_scene(tmp_path / "a.toml", name="a")
    b = _write_scene(tmp_path / "b.toml", name="b", seed=5)
    rc = main(["dataset", "--scenes", str(a), str(b), "--out", str(tmp_path / "root"),
               "--frames", "1", "--jobs", "2", "--no-progress"])
    assert rc == 0
    index = json.loads((tmp_path / "root" / "datasets.json").read_text())
    assert sorted(s["out_dir"].rsplit("/", 1)[1] for s in index["sequences"]) == ["a", "b"]
    for name in ("a", "b"):
        meta = json.loads((tmp_path / "root" / name / "metadata.json").read_text())
        assert meta["complete"] is True


def test_scenes_command_lists_the_presets(capsys):
    assert main(["scenes"]) == 0
    assert "paper-crossing" in capsys.readouterr().out


@pytest.mark.parametrize("argv,missing", [(["render", "--out", "x"], "--scene"),
                                          (["render", "--scene", "default"], "--out")])
def test_render_needs_scene_and_out(argv, missing, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"the following arguments are required: {missing}" in err
