"""The package's shape: no module imports another's private name; the module graph,
imports inside functions included, has no cycle; the lowest layer imports nothing
above it and the models no analysis; checking a config imports no JAX."""

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "jaxwalk"


def _modules() -> dict[str, Path]:
    out = {}
    for f in PKG.rglob("*.py"):
        parts = f.relative_to(PKG.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _imports(name: str, path: Path, top_only: bool):
    """``(module imported, names)`` of ``path``'s imports (``top_only``: those run at
    import time, i.e. not inside a function)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    nodes = tree.body if top_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield mod, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def _private(n: str) -> bool:
    return n.startswith("_") and not n.startswith("__")


def test_no_module_imports_a_private_name_of_another():
    """Neither ``from .x import _y`` nor ``from . import x`` then ``x._y``."""
    mods, bad = _modules(), []
    for name, path in mods.items():
        aliases = set()
        for mod, names in _imports(name, path, top_only=False):
            if mod.startswith("jaxwalk") and mod != name:
                bad += [f"{name} imports {mod}.{n}" for n in names if _private(n)]
                aliases |= {n for n in names if f"{mod}.{n}" in mods}
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases \
                    and _private(node.attr):
                bad.append(f"{name} uses {node.value.id}.{node.attr}")
    assert not bad, bad


def _graph() -> dict[str, set[str]]:
    """``{module: the jaxwalk modules it imports}``, counting every import, at its top
    or inside a function (``from . import x`` counts as an import of ``x``)."""
    mods, graph = _modules(), {}
    for name, path in mods.items():
        graph[name] = {t for mod, names in _imports(name, path, top_only=False)
                       for t in [mod] + [f"{mod}.{n}" for n in names] if t in mods and t != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """A cycle through each back edge of a depth-first search (none iff the graph has no cycle)."""
    state, found = {}, []

    def visit(n, trail):
        state[n] = "open"
        for m in sorted(graph[n]):
            if state.get(m) == "open":
                found.append(trail[trail.index(m):] + [m])
            elif m not in state:
                visit(m, trail + [m])
        state[n] = "done"

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return found


def test_the_module_graph_has_no_cycle_counting_imports_inside_functions():
    assert not _cycles(_graph()), _cycles(_graph())


def test_the_cycle_check_finds_a_cycle_closed_inside_a_function():
    """The check itself: the circle store -> config -> models -> analysis -> store
    that function-level imports once closed is found."""
    graph = {"store": {"config"}, "config": {"models"}, "models": {"analysis"}, "analysis": {"store"}, "cli": {"store"}}
    assert _cycles(graph) == [["analysis", "store", "config", "models", "analysis"]]


# The lowest layer: an error, atomic writes, hashing, JSON. It imports nothing of
# jaxwalk's but itself, so every other layer may use it.
LOWEST = {"jaxwalk.errors", "jaxwalk.store"}


def test_the_lowest_layer_imports_nothing_above_it():
    graph = _graph()
    assert {m: graph[m] - LOWEST for m in LOWEST} == {m: set() for m in LOWEST}
    assert graph["jaxwalk.errors"] == set()


def test_the_model_registry_and_the_models_import_no_analysis():
    """What a model is (its schema, its quantities' names) sits below what is done
    with it: the registry and the zoo import nothing of jaxwalk.analysis, directly
    or through other modules."""
    graph = _graph()

    def below(n, seen):
        for m in graph[n] - seen:
            seen.add(m)
            below(m, seen)
        return seen

    for name in [m for m in graph if m == "jaxwalk.models" or m.startswith("jaxwalk.models.")]:
        reached = below(name, set())
        assert not {m for m in reached if m.startswith("jaxwalk.analysis")}, (name, sorted(reached))


def test_checking_every_shipped_config_imports_no_jax():
    script = ("import glob, sys\nfrom jaxwalk.config import load\nfrom jaxwalk import problem\nfrom jaxwalk.studies import basin, search\n"
              "for f in sorted(glob.glob('configs/*.toml')):\n"
              "    cfg = load(f)\n"
              "    'basin' in cfg.raw and basin.spec(cfg)\n"
              "    'search' in cfg.raw and search.spec(cfg, 'configs')\n"
              "    'optimize' in cfg.raw and problem.problem(cfg)\n"
              "print('jax' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=PKG.parent, timeout=120)
    assert r.stdout.strip() == "False", r.stderr
