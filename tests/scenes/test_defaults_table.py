"""The README's table of scene keys is the one generated from scenes/schema.py."""

import pytest

from scenes import defaults_table as dt
from scenes.schema import SceneFile, SensorTable


def test_the_readmes_table_is_the_generated_one():
    # regenerate with: python -m scenes.defaults_table
    text = dt.README.read_text(encoding="utf-8")
    assert dt.replace_table(text, dt.defaults_table()) == text, (
        f"{dt.README}'s table of defaults is stale: run python -m scenes.defaults_table")


def test_every_key_of_the_scene_file_has_a_row():
    table = dt.defaults_table()
    for name in SceneFile.model_fields:
        assert f"`{name}`" in table or f"`[{name}]`" in table or f"`[[{name}]]`" in table
    assert "| `shutter` | `0.5` | exposure, fraction of the frame interval" in table
    assert '| `family` | `"tag36h11"` | one of `"tag16h5"`' in table
    assert "`frames` (required)" in table


def test_a_changed_default_makes_the_check_fail(tmp_path, monkeypatch, capsys):
    readme = tmp_path / "README.md"
    readme.write_text(dt.README.read_text(encoding="utf-8"), encoding="utf-8")
    assert dt.main(["--check", "--readme", str(readme)]) == 0
    monkeypatch.setattr(SensorTable.model_fields["shutter"], "default", 0.25)
    assert "| `shutter` | `0.25` |" in dt.defaults_table()
    assert dt.main(["--check", "--readme", str(readme)]) == 1
    assert "stale" in capsys.readouterr().err
    assert dt.main(["--readme", str(readme)]) == 0   # rewrites it
    assert dt.main(["--check", "--readme", str(readme)]) == 0
    assert "| `shutter` | `0.25` |" in readme.read_text(encoding="utf-8")


def test_a_readme_without_markers_is_an_error():
    with pytest.raises(ValueError, match="lacks the lines"):
        dt.replace_table("# no table\n", dt.defaults_table())
