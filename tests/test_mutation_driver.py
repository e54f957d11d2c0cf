"""The mutation-testing driver (./dev.sh mutate): its options, copies and table; mutmut itself
is not run here (minutes per module)."""

import tomllib

import pytest

from tests import mutation


def test_unknown_modules_and_bad_jobs_are_refused_naming_the_choices(capsys):
    with pytest.raises(SystemExit) as e:
        mutation.main(["track/nope.py"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "unknown module(s) track/nope.py; choose from track/tracker/lock.py" in err
    with pytest.raises(SystemExit) as e:
        mutation.main(["--jobs", "0"])
    assert e.value.code == 2 and "--jobs must be at least 1, got 0" in capsys.readouterr().err


def test_every_module_and_its_tests_exist():
    for module, tests in mutation.MODULES.items():
        assert (mutation.ROOT / module).is_file(), module
        assert tests and all((mutation.ROOT / t).is_file() for t in tests), tests


def test_the_copy_configures_mutmut_for_one_module(tmp_path):
    work = tmp_path / "track.tracker.exit"
    mutation.prepare("track/tracker/exit.py", work)
    config = tomllib.loads((work / "pyproject.toml").read_text())["tool"]["mutmut"]
    assert config["only_mutate"] == ["track/tracker/exit.py"]
    assert config["pytest_add_cli_args_test_selection"] == \
        mutation.MODULES["track/tracker/exit.py"]
    assert set(config["source_paths"]) == set(mutation.PACKAGES)
    module = "track/tracker/exit.py"
    assert (work / module).read_text() == (mutation.ROOT / module).read_text()
    assert (work / "tests" / "track" / "test_exit.py").is_file()
    assert not list(work.rglob("__pycache__"))


def test_the_table_gives_the_share_killed():
    rows = {"track/tracker/exit.py": {"total": 200, "killed": 170, "survived": 30, "no_tests": 0,
                                      "timeout": 0, "seconds": 12.0}}
    line = mutation.format_table(rows).splitlines()[-1].split()
    assert line == ["track/tracker/exit.py", "200", "170", "30", "0", "0", "85.0%", "12s"]
