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


def test_only_the_kernels_run_with_the_jit_disabled(monkeypatch):
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    assert mutation.INTERPRETED <= set(mutation.MODULES)
    assert mutation.environment("track/tracker/_kernels.py")["NUMBA_DISABLE_JIT"] == "1"
    env = mutation.environment("track/tracker/exit.py")
    assert "NUMBA_DISABLE_JIT" not in env and env["OMP_NUM_THREADS"] == "1"


TOY = '''import numba


@numba.njit(nogil=True)
def f(x):
    return x + 1


@numba.njit
def g(x):
    return f(x) * 2


@staticmethod
def h(x):
    return x


@numba.njit(inline="always",
            error_model="numpy")
def i(x):
    return g(x) - 1
'''


def test_numba_decorators_become_assignments_after_the_functions():
    out = mutation.undecorate_njit(TOY)
    assert "@numba.njit" not in out and "@staticmethod\ndef h(x):" in out
    assert "f = numba.njit(nogil=True)(f)" in out and "g = numba.njit(g)" in out
    assert 'i = numba.njit(inline="always",\n            error_model="numpy")(i)' in out
    namespace = {}
    exec(compile(out, "toy.py", "exec"), namespace)
    assert namespace["i"](1) == 3


def test_the_kernels_copy_is_undecorated(tmp_path):
    module = "track/tracker/_kernels.py"
    work = tmp_path / "track.tracker._kernels"
    mutation.prepare(module, work)
    original, copy = (mutation.ROOT / module).read_text(), (work / module).read_text()
    assert original.count("@numba.njit") > 10 and "@numba.njit" not in copy
    assert copy == mutation.undecorate_njit(original)
    assert "\ncosines_rows = numba.njit(**_OPTS)(cosines_rows)\n" in copy
    assert "@intrinsic\ndef _fma" in copy          # other decorators stay
    config = tomllib.loads((work / "pyproject.toml").read_text())["tool"]["mutmut"]
    assert config["pytest_add_cli_args_test_selection"] == mutation.MODULES[module]
