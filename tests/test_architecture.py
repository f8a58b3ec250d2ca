"""The layering DESIGN.md promises, read off the source: the import graph of the project's packages has no circle
and no arrow back up (singer_core <- tasks <- flows <- benchmarks), singer_core imports no orchestration or
config library, no private name crosses a package boundary, and the docs' stage table is the declarations'."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("singer_core", "tasks", "flows", "benchmarks")  # each may import only those before it (and itself)
FORBIDDEN_IN_CORE = ("prefect", "prefect_dask", "hydra", "omegaconf", "mlflow", "dask", "distributed")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in LAYERS:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = f.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _imports(name: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) for every import anywhere in the file (lazy ones included,
    and a package's `lazy_exports(__name__, {submodule: names})` table: an import of each submodule)."""
    out = []
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "lazy_exports" and len(node.args) == 2 \
                and isinstance(node.args[1], ast.Dict):
            out += [(f"{name}.{k.value}", [], node.lineno) for k in node.args[1].keys if isinstance(k, ast.Constant)]
        elif isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, [a.name for a in node.names], node.lineno))
    return out


def _graph() -> tuple[dict[str, set[str]], list[str]]:
    mods = _modules()

    def resolve(dotted: str) -> str | None:
        while dotted and dotted not in mods:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    private: list[str] = []
    for m, path in mods.items():
        for mod, names, line in _imports(m, path):
            targets = [resolve(f"{mod}.{n}") if f"{mod}.{n}" in mods else resolve(mod) for n in names] or [resolve(mod)]
            for t in filter(None, targets):
                if t != m:
                    edges[m].add(t)
            top = mod.split(".")[0]
            if top in LAYERS and top != m.split(".")[0]:
                private += [f"{path.relative_to(ROOT)}:{line} takes {mod}.{n}" for n in names
                            if n.startswith("_") and not n.startswith("__")]
    return edges, private


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_import_graph_has_no_circle():
    edges, _ = _graph()
    assert len(edges) > 100
    assert _cycles(edges) == []


def _upward(edges: dict[str, set[str]]) -> list[str]:
    rank = {p: i for i, p in enumerate(LAYERS)}
    return [f"{a} -> {b}" for a, bs in edges.items() for b in sorted(bs) if rank[b.split(".")[0]] > rank[a.split(".")[0]]]


def test_no_import_points_back_up_a_layer():
    edges, _ = _graph()
    assert _upward(edges) == []


def test_no_private_name_crosses_a_package():
    _, private = _graph()
    assert private == []


def test_core_imports_no_orchestration_or_config_library():
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod}" for m, p in _modules().items() if m.startswith("singer_core")
           for mod, _, line in _imports(m, p) if mod.split(".")[0] in FORBIDDEN_IN_CORE]
    assert bad == []


def test_lazy_package_tables_are_imports():
    """A package whose names load on first use (singer_core.lazy) still has arrows to its submodules."""
    edges, _ = _graph()
    assert {"singer_core.control.mpc", "singer_core.control.params"} <= edges["singer_core.control"]


def _loaded_by(statement: str) -> set[str]:
    """Top-level packages a fresh interpreter has loaded after `statement` (PYTHONPATH: this checkout)."""
    code = f"import sys; {statement}; print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=True)
    return set(done.stdout.split())


HEAVY = {"torch", "casadi", "numba", "transformers", "onnxruntime", "cv2", "prefect", "mlflow"}


def test_composing_the_config_imports_no_heavy_library():
    """`singer status` composes the config in every command: the Params modules keep torch, CasADi & co. out."""
    assert HEAVY & _loaded_by("from flows.config import load_config") == set()


def test_planning_imports_no_heavy_library():
    """`singer status` and a no-op `singer run` plan the whole DAG: the stage modules import torch, CasADi & co. in
    their bodies, so the plan (every key) comes without them."""
    assert HEAVY & _loaded_by("from flows.plan import make_plan; from flows.status import stage_status") == set()


def test_the_checker_sees_a_circle_and_an_upward_arrow():
    """The graph walk itself: a made-up graph with a circle and a flows -> benchmarks arrow is caught."""
    edges = {"flows.a": {"flows.b", "benchmarks.x"}, "flows.b": {"flows.a"}, "benchmarks.x": set()}
    assert _cycles(edges) == [["flows.a", "flows.b"]]
    assert _upward(edges) == ["flows.a -> benchmarks.x"]


def test_readme_stage_table_is_the_declarations():
    from tasks.catalog import declaration_table

    readme = (ROOT / "README.md").read_text()
    assert declaration_table() in readme, "README's stage table is stale: paste tasks.catalog.declaration_table()"


@pytest.mark.parametrize("family", ["scene", "planning", "rollouts", "perception", "dataset", "training", "evaluation"])
def test_every_family_module_declares_stages_listed_in_the_catalog(family):
    import importlib

    from tasks.catalog import STAGES
    from tasks.stage import Stage

    mod = importlib.import_module(f"tasks.{family}")
    declared = [v for v in vars(mod).values() if isinstance(v, Stage)]
    assert declared and all(s in STAGES and s.family == family for s in declared)
