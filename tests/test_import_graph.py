"""The package's import graph: no cycles, no upward import between layers, no second
import path for a module.

The graph is read from the source with ``ast`` (every ``import`` and ``from … import``
inside ``jaxvio/``, function-local ones included), so the test needs no import side
effects and names the modules of any cycle it finds.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "jaxvio"


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def import_graph() -> dict[str, set[str]]:
    """``module → modules of jaxvio it imports`` (``from pkg import sub`` counts as ``pkg.sub``)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    src = ".".join(base + ([node.module] if node.module else []))
                else:
                    src = node.module or ""
                targets = [f"{src}.{a.name}" if f"{src}.{a.name}" in mods else src for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in mods and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle ``[a, b, …, a]`` of ``graph``, or ``None`` (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if state.get(start):
            continue
        path, stack = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def test_the_package_has_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " → ".join(cycle)


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("shim", ["vision"])
def test_no_top_level_shim_re_exports_a_subpackage_module(shim):
    """``jaxvio.vision`` re-exported ``jaxvio.factors.vision``: one name, two import paths."""
    assert not (ROOT / f"{shim}.py").exists()


#: The layers of the package, lowest first (docs/DESIGN.md, "Layers"): a module may
#: import its own layer and the layers below it, never one above.  A module is placed by
#: the longest prefix listed here.
LAYERS = {
    "core": ("validate", "lie"),
    "solver": ("solver",),
    "models": ("factors", "imu"),
    "vio": ("vio",),
    "data": ("datasets", "sim", "evaluation"),
    "runs": ("runs",),
    "apps": ("bench", "cli", "__main__"),
}


def layer_of(module: str) -> int:
    """The index in :data:`LAYERS` of a module of jaxvio (``jaxvio.solver.lm`` → 1)."""
    name = module.removeprefix("jaxvio.")
    best = None
    for i, prefixes in enumerate(LAYERS.values()):
        for p in prefixes:
            if (name == p or name.startswith(p + ".")) and (best is None or len(p) > len(best[1])):
                best = (i, p)
    if best is None:
        raise KeyError(f"{module} is in no layer of LAYERS: add it there and to docs/DESIGN.md")
    return best[0]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``"a (layer) → b (layer)"`` for every import of a higher layer; the package root
    ``jaxvio`` (its public re-exports) stands above every layer."""
    names = list(LAYERS)
    return [f"{m} ({names[layer_of(m)]}) → {t} ({names[layer_of(t)]})"
            for m in sorted(graph) if m != "jaxvio" for t in sorted(graph[m])
            if t != "jaxvio" and layer_of(t) > layer_of(m)]


def test_every_module_is_in_a_layer():
    for m in import_graph():
        if m != "jaxvio":
            layer_of(m)


def test_no_module_imports_a_higher_layer():
    bad = upward_imports(import_graph())
    assert not bad, "upward imports:\n  " + "\n  ".join(bad)


def test_the_layer_check_finds_an_upward_import():
    assert upward_imports({"jaxvio.lie.so3": {"jaxvio.vio.estimator.solve"}, "jaxvio.vio.estimator.solve": set()}) == [
        "jaxvio.lie.so3 (core) → jaxvio.vio.estimator.solve (vio)"]
    assert upward_imports({"jaxvio.cli": {"jaxvio.lie.so3"}, "jaxvio.lie.so3": set()}) == []


#: The most lines a module of the package may have (docs/DESIGN.md, "Layers"): a longer
#: one holds more than one concept and is split by concept.
MAX_MODULE_LINES = 400


def oversized(modules: dict[str, Path], limit: int = MAX_MODULE_LINES) -> list[str]:
    """``"module (lines)"`` for every module longer than ``limit`` lines."""
    sizes = {m: len(p.read_text(encoding="utf-8").splitlines()) for m, p in modules.items()}
    return [f"{m} ({n})" for m, n in sorted(sizes.items()) if n > limit]


def test_no_module_is_over_400_lines():
    big = oversized(_modules())
    assert not big, "modules over 400 lines (split them by concept):\n  " + "\n  ".join(big)


def test_the_size_check_finds_a_long_module(tmp_path):
    (tmp_path / "long.py").write_text("x = 1\n" * 401)
    (tmp_path / "short.py").write_text("x = 1\n" * 400)
    assert oversized({"long": tmp_path / "long.py", "short": tmp_path / "short.py"}) == ["long (401)"]


#: The estimator package's pieces (issue 14): no module over 300 lines, and the Python
#: class a thin wrapper of the compiled step, at most 150 lines.
MAX_ESTIMATOR_MODULE_LINES, MAX_ESTIMATOR_CLASS_LINES = 300, 150


def _class_lines(path: Path, name: str) -> int:
    node = next(n for n in ast.parse(path.read_text(encoding="utf-8")).body
                if isinstance(n, ast.ClassDef) and n.name == name)
    return node.end_lineno - node.lineno + 1


def test_the_estimator_package_is_small_pieces():
    est = {m: p for m, p in _modules().items() if m.startswith("jaxvio.vio.estimator")}
    assert len(est) > 10
    big = oversized(est, MAX_ESTIMATOR_MODULE_LINES)
    assert not big, "estimator modules over 300 lines:\n  " + "\n  ".join(big)
    n = _class_lines(est["jaxvio.vio.estimator.estimator"], "SlidingWindowEstimator")
    assert n <= MAX_ESTIMATOR_CLASS_LINES, f"SlidingWindowEstimator has {n} lines"


def test_the_class_size_check_counts_the_class_body(tmp_path):
    src = "import os\n\n\nclass A:\n    x = 1\n\n    def f(self):\n        return 2\n\n\ny = 3\n"
    (tmp_path / "a.py").write_text(src)
    assert _class_lines(tmp_path / "a.py", "A") == 5
