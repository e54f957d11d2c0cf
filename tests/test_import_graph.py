"""The project's modules import one another without cycles: the graph of imports between the
modules of scenes/, render/, detect/, track/ and eval/, read from the source with ``ast``, those
inside functions included, is acyclic. Importing a submodule is an edge to that module, not to
the packages above it."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("scenes", "render", "detect", "track", "eval")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    """Module name -> source file, for every module of the project's packages."""
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
            if "__pycache__" not in p.parts}


def _imported(node, name: str, is_package: bool, modules) -> set[str]:
    """Project modules one import statement in module ``name`` refers to."""
    if isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
    else:
        if node.level:
            base = name.split(".") if is_package else name.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module
        # ``from pkg import sub`` imports the submodule; ``from mod import name`` the module
        targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod
                   for a in node.names]
    out = set()
    for t in targets:
        while t and t not in modules:  # ``import a.b.c`` of a name inside a.b: the module a.b
            t = t.rpartition(".")[0]
        if t:
            out.add(t)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports, at module level or inside functions."""
    modules = project_modules()
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        edges = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges |= _imported(node, name, path.name == "__init__.py", modules)
        edges.discard(name)
        graph[name] = edges
    return graph


def strongly_connected(graph) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan), each a cycle or
    several cycles through the same modules."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def a_cycle(graph, comp) -> list[str]:
    """One cycle through the modules of ``comp``, as a path that ends where it starts."""
    start = min(comp)
    path, seen = [start], {start}
    while True:
        nxt = sorted(w for w in graph[path[-1]] if w in comp)
        if start in nxt and len(path) > 1:
            return path + [start]
        fresh = [w for w in nxt if w not in seen]
        if not fresh:  # revisit: the cycle is the path from w's first visit
            w = nxt[0]
            return path[path.index(w):] + [w]
        path.append(fresh[0])
        seen.add(fresh[0])


def test_no_module_imports_itself_through_others():
    graph = import_graph()
    comps = strongly_connected(graph)
    assert not comps, "import cycles: " + "; ".join(" -> ".join(a_cycle(graph, c))
                                                   for c in comps)


def test_the_graph_sees_imports_inside_functions_and_relative_ones():
    # the reader itself, on a made-up package: a cycle closed by a function-local relative
    # import, a submodule imported from its package, an import of a name inside a module
    modules = {"pkg": None, "pkg.a": None, "pkg.b": None, "pkg.sub": None, "pkg.sub.c": None}
    code = {
        "pkg.a": "from .b import f\n",
        "pkg.b": "def f():\n    from . import a\n    import pkg.sub.c.thing\n",
        "pkg.sub.c": "from .. import b\nfrom ...pkg import a\n",
    }
    graph = {}
    for name in modules:
        tree = ast.parse(code.get(name, ""))
        graph[name] = set().union(*[_imported(n, name, name in ("pkg", "pkg.sub"), modules)
                                    for n in ast.walk(tree)
                                    if isinstance(n, (ast.Import, ast.ImportFrom))])
    assert graph["pkg.a"] == {"pkg.b"}
    assert graph["pkg.b"] == {"pkg.a", "pkg.sub.c"}
    assert graph["pkg.sub.c"] == {"pkg.b", "pkg.a"}
    comps = strongly_connected(graph)
    assert comps == [{"pkg.a", "pkg.b", "pkg.sub.c"}]
    cycle = a_cycle(graph, comps[0])
    assert cycle[0] == cycle[-1] and all(w in graph[v] for v, w in zip(cycle, cycle[1:]))


#: The size above which a hand-written module should be split (generated code aside).
MAX_LINES = 500


def test_no_hand_written_module_is_over_500_lines():
    too_long = {name: n for name, path in project_modules().items()
                if not path.stem.endswith("_generated")
                and (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not too_long, f"modules over {MAX_LINES} lines (split them): {too_long}"
