"""No import circles between swingjax's files and no upward imports between its stages (DESIGN,
module map; issue 26). A circle means two files each need the other, so one concern is split over
both or a shared piece sits too high; an upward import means a stage reaches into a later one.

The graph is read from the source with ast, lazy imports inside functions included (they are
circles too, only deferred). `from swingjax.pkg import name` counts as importing the package's
__init__ as well as `swingjax.pkg.name` if that is a module, because Python runs the __init__
first: a file inside a package that imports its own package's face this way closes a circle
whenever the face imports that file.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "swingjax"


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str) -> set[str]:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:   # relative: from the file's package, one level up per extra dot
                anchor = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def import_graph() -> dict[str, set[str]]:
    files = {_module(p): p for p in ROOT.rglob("*.py")}
    return {m: {d for d in _imports(p, m) if d in files and d != m} for m, p in files.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def _circle(graph: dict[str, set[str]], comp: list[str]) -> str:
    """One path round the component, `a -> b -> a`, so the message names the imports to undo."""
    inside = set(comp)
    path, seen = [comp[0]], {comp[0]: 0}
    while True:
        nxt = sorted(graph[path[-1]] & inside)[0]
        if nxt in seen:
            return " -> ".join(path[seen[nxt]:] + [nxt])
        seen[nxt] = len(path)
        path.append(nxt)


def test_the_checker_finds_a_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert _circle(graph, ["a", "b", "c"]) == "a -> b -> c -> a"


def test_the_graph_sees_lazy_and_package_imports():
    graph = import_graph()
    assert "swingjax.flightdata.simulate" in graph["swingjax.flightdata.validate"]   # imported inside run()
    assert "swingjax.settings.compose" in graph["swingjax.settings"]


def test_no_import_circles():
    graph = import_graph()
    found = [_circle(graph, comp) for comp in cycles(graph)]
    assert not found, "import circle(s) between swingjax's files: " + "; ".join(found)


# The stages in the order data flows through them (README, Module map); the top-level console.py
# and files.py belong to no stage and import none.
STAGES = ("sim", "analysis", "settings", "engine", "study", "flightdata", "vehicle")


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Imports from a stage of a later stage, lazy ones included, as "a -> b"."""
    def stage(module):
        parts = module.split(".")
        return STAGES.index(parts[1]) if len(parts) > 1 and parts[1] in STAGES else None
    return sorted(f"{m} -> {d}" for m, deps in graph.items() for d in deps
                  if stage(m) is not None and stage(d) is not None and stage(d) > stage(m))


def test_the_stage_checker_finds_an_upward_import():
    graph = {"swingjax.sim.plant": {"swingjax.study.report"}, "swingjax.study.report": {"swingjax.sim.plant"}}
    assert upward_imports(graph) == ["swingjax.sim.plant -> swingjax.study.report"]


def test_a_stage_imports_only_the_stages_above_it():
    found = upward_imports(import_graph())
    assert not found, "upward import(s) between stages: " + "; ".join(found)
    top = [m for m in ("swingjax.console", "swingjax.files") if import_graph()[m] - {"swingjax.console"}]
    assert not top, f"{top}: a file of no stage imports a stage"
