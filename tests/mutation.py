"""Mutation testing of the core modules with mutmut: ``./dev.sh mutate [MODULE ...]``.

Each module is mutated on its own, in a copy of the project under ``build/mutation/<module>/``,
against the unit tests named for it in :data:`MODULES`: a mutant counts as killed only when the
tests written for that module notice it. The table printed at the end gives, per module, the
mutants, how many the tests killed, and the score (killed / all). The surviving mutants' diffs are
written to ``build/mutation/<module>/survivors.diff``. Not part of the default test run: it takes
minutes per module (``--jobs`` runs that many mutants at once).

The numba kernels (:data:`INTERPRETED`) are mutated as plain Python: mutmut skips decorated
functions and its trampolines cannot be compiled, so in their copy each top-level
``@numba.njit(...)`` becomes an assignment after the function (:func:`undecorate_njit`) and their
tests run with ``NUMBA_DISABLE_JIT=1``.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("scenes", "render", "detect", "track", "eval")

#: Each mutated module and the tests that are meant to check it.
MODULES = {
    "track/tracker/lock.py": ["tests/track/test_lock.py"],
    "track/tracker/exit.py": ["tests/track/test_exit.py"],
    "track/tracker/basic.py": ["tests/track/test_basic.py"],
    "track/cosines.py": ["tests/track/test_cosines.py", "tests/track/test_basic.py",
                         "tests/track/test_theorem.py"],
    "track/cylinder.py": ["tests/track/test_cylinder.py"],
    "track/tracker/motion.py": ["tests/track/test_filter.py"],
    "track/tracker/filter.py": ["tests/track/test_filter.py", "tests/track/test_filter_estimate.py",
                                "tests/track/test_filter_far_step.py"],
    "track/tracker/update.py": ["tests/track/test_filter.py", "tests/track/test_filter_update.py"],
    "track/tracker/hypotheses.py": ["tests/track/test_filter.py",
                                    "tests/track/test_filter_hypotheses.py"],
    "track/tracker/smoother.py": ["tests/track/test_filter.py", "tests/eval/test_smoothing.py"],
    "track/tracker/_far_step.py": ["tests/track/test_filter_far_step.py"],
    "eval/metrics.py": ["tests/eval/test_metrics.py", "tests/eval/test_covariance.py"],
    "detect/bearings.py": ["tests/detect/test_bearings.py", "tests/detect/test_geometry.py"],
    "track/tracker/_kernels.py": ["tests/track/test_filter_kernels_reference.py"],
}

#: Modules of numba kernels, mutated with the JIT disabled (see the module's docstring).
INTERPRETED = frozenset({"track/tracker/_kernels.py", "track/tracker/_far_step.py"})

#: mutmut's exit-code classes, as `mutmut export-cicd-stats` names them.
COUNTED = ("killed", "survived", "no_tests", "timeout", "suspicious", "skipped", "segfault")


def _slug(module: str) -> str:
    return module.removesuffix(".py").replace("/", ".")


def _is_njit(node: ast.expr) -> bool:
    """Is ``node`` ``numba.njit`` or a call of it?"""
    if isinstance(node, ast.Call):
        node = node.func
    return (isinstance(node, ast.Attribute) and node.attr == "njit"
            and isinstance(node.value, ast.Name) and node.value.id == "numba")


def undecorate_njit(source: str) -> str:
    """``source`` with each top-level function's sole ``@numba.njit(...)`` decorator moved to an
    assignment after the function (``f = numba.njit(...)(f)``): the same module, whose functions
    mutmut mutates (it leaves decorated ones alone)."""
    lines = source.splitlines(keepends=True)
    tree = ast.parse(source)
    functions = [node for node in tree.body if isinstance(node, ast.FunctionDef)
                 and len(node.decorator_list) == 1 and _is_njit(node.decorator_list[0])]
    for node in reversed(functions):   # from the bottom, so the line numbers above stay valid
        decorator = node.decorator_list[0]
        text = ast.get_source_segment(source, decorator)
        lines.insert(node.end_lineno, f"\n\n{node.name} = {text}({node.name})\n")
        del lines[decorator.lineno - 1:decorator.end_lineno]
    return "".join(lines)


def environment(module: str) -> dict:
    """The environment mutmut runs ``module``'s mutants in."""
    # One thread per mutant: --jobs sets the parallelism, and small matrices gain nothing from more.
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    if module in INTERPRETED:
        env["NUMBA_DISABLE_JIT"] = "1"
    return env


def prepare(module: str, work: Path) -> None:
    """A fresh copy of the project in ``work`` whose pyproject.toml configures mutmut for ``module``
    (whose numba decorators, for a module in :data:`INTERPRETED`, :func:`undecorate_njit` moves)."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    for package in PACKAGES + ("tests",):
        shutil.copytree(ROOT / package, work / package, ignore=ignore)
    tests = ", ".join(json.dumps(t) for t in MODULES[module])
    config = (
        "\n[tool.mutmut]\n"
        f"source_paths = {json.dumps(list(PACKAGES))}\n"
        f"only_mutate = [{json.dumps(module)}]\n"
        f"pytest_add_cli_args_test_selection = [{tests}]\n"
        'pytest_add_cli_args = ["-p", "no:cacheprovider", "-q"]\n'
    )
    (work / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text() + config)
    if module in INTERPRETED:
        (work / module).write_text(undecorate_njit((ROOT / module).read_text()))


def mutate(module: str, work: Path, jobs: int) -> dict:
    """Runs mutmut for one module in ``work``; returns its counts (``killed``, ``survived``, ...)."""
    prepare(module, work)
    env = environment(module)
    with open(work / "mutmut.log", "w") as log:
        run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs)],
                             cwd=work, stdout=log, stderr=subprocess.STDOUT, env=env)
    if run.returncode != 0:
        raise SystemExit(f"mutmut failed on {module} (exit {run.returncode}); see {work / 'mutmut.log'}")
    subprocess.run([sys.executable, "-m", "mutmut", "export-cicd-stats"], cwd=work, check=True,
                   stdout=subprocess.DEVNULL, env=env)
    stats = json.loads((work / "mutants" / "mutmut-cicd-stats.json").read_text())
    survivors = subprocess.run([sys.executable, "-m", "mutmut", "results"], cwd=work, check=True,
                               capture_output=True, text=True, env=env).stdout.split("\n")
    names = [line.split(":")[0].strip() for line in survivors if line.strip()]
    with open(work / "survivors.diff", "w") as out:
        for name in names:
            shown = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work,
                                   capture_output=True, text=True, env=env).stdout
            out.write(shown + "\n")
    return {key: int(stats.get(key, 0)) for key in COUNTED} | {"total": int(stats["total"])}


def format_table(rows: dict) -> str:
    head = f"{'module':<20} {'mutants':>8} {'killed':>7} {'survived':>9} {'no tests':>9} " \
           f"{'timeout':>8} {'score':>7} {'time':>7}"
    lines = [head, "-" * len(head)]
    for module, r in rows.items():
        score = 100.0 * r["killed"] / r["total"] if r["total"] else float("nan")
        lines.append(f"{module:<20} {r['total']:>8} {r['killed']:>7} {r['survived']:>9} "
                     f"{r['no_tests']:>9} {r['timeout']:>8} {score:>6.1f}% {r['seconds']:>6.0f}s")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="./dev.sh mutate",
        description="Mutation testing of the core modules with mutmut. Each module is mutated in a "
                    "copy under build/mutation/ against its own unit tests; prints the score table "
                    "and writes the surviving mutants' diffs to build/mutation/<module>/survivors.diff.")
    parser.add_argument("modules", nargs="*", metavar="MODULE",
                        help=f"modules to mutate (default: all of {', '.join(MODULES)})")
    parser.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 2) - 1),
                        help="mutants tested at once (default: one less than the CPU count)")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "mutation",
                        help="where the copies, logs and results go (default: build/mutation)")
    args = parser.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        parser.error(f"unknown module(s) {', '.join(unknown)}; choose from {', '.join(MODULES)}")
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    rows = {}
    for module in args.modules or list(MODULES):
        start = time.perf_counter()
        print(f"mutating {module} against {', '.join(MODULES[module])}", file=sys.stderr, flush=True)
        rows[module] = mutate(module, args.out / _slug(module), args.jobs)
        rows[module]["seconds"] = time.perf_counter() - start
        (args.out / "scores.json").write_text(json.dumps(rows, indent=2))
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
