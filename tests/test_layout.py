"""The package's imports run one way (docs/design.md, "Package layout"), with no circle, at the top of modules.

Read from the source with ``ast`` (nothing is imported), so the check sees the
arrows as a reader of the code does.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "uamp"

LAYERS: dict[str, int] = {
    # the edges: settings, names and pure helpers every layer may use
    "uamp.config": 0, "uamp.primitives": 0, "uamp.provenance": 0, "uamp.atomic": 0, "uamp.checks": 0,
    "uamp.metrics": 0, "uamp.sumo_install": 0, "uamp.uncertainty": 0, "uamp.stats": 0, "uamp.figstyle": 0,
    # the house, bottom up
    "uamp.scenarios": 1, "uamp.sim": 2, "uamp.env": 3, "uamp.models": 4, "uamp.algos": 5, "uamp.experiments": 6,
    "uamp.render": 7, "uamp.report": 7, "uamp.claims": 7, "uamp.api": 7, "uamp.single_agent": 7, "uamp.cli": 8,
}
"""rank of each part: a module imports only parts of its rank or below"""

LAZY_IMPORTS_ALLOWED: dict[str, set[str]] = {
    # module -> what it may import inside a function: optional or heavy dependencies, each with a comment there
    "uamp": {"uamp.env", "uamp.scenarios", "uamp.api"},  # `import uamp` stays light until an env is made or
    # the API (uamp.api: train, evaluate) is used
    "uamp.atomic": {"torch"},
    # The command line imports the modules that do the work (torch, SUMO, the store's readers, the
    # statistics, matplotlib, Optuna) in the commands, so that `uamp --help`, `uamp CMD --help` and a
    # refused option start in well under a second (tests/cli/test_fast_start.py).
    "uamp.cli.bench": {"uamp.experiments.bench", "uamp.experiments.env_phases", "uamp.experiments.grid"},
    "uamp.cli.calibrate": {"uamp.experiments.calibration"},
    "uamp.cli.grid": {"uamp.algos.registry", "uamp.claims", "uamp.experiments.compute", "uamp.experiments.grid",
                      "uamp.experiments.studies", "uamp.render", "uamp.report"},
    "uamp.cli.intent": {"numpy", "uamp.algos.registry", "uamp.experiments.intent", "uamp.models.intent"},
    "uamp.cli.run": {"uamp.algos.registry", "uamp.algos.rule_based", "uamp.algos.ucvl", "uamp.experiments.crashes",
                     "uamp.experiments.evaluate", "uamp.experiments.trace", "uamp.experiments.train", "uamp.metrics",
                     "uamp.scenarios.build"},
    "uamp.cli.tune": {"uamp.experiments.tune"},
    "uamp.env.features": {"uamp.env.kernels"},  # numba, compiling or loading its kernels: with the first observation
    "uamp.experiments.intent": {"matplotlib", "matplotlib.figure"},
    "uamp.experiments.ray_backend": {"ray"},
    # the settings check a method name against the method table (torch) when they are built, not imported
    "uamp.experiments.settings": {"uamp.algos.registry", "uamp.algos.variants", "uamp.experiments.studies"},
    "uamp.experiments.train": {"torch.utils.tensorboard", "torch.utils.tensorboard.summary"},
    "uamp.experiments.workers": {"ctypes"},
    "uamp.render": {"matplotlib", "matplotlib.lines", "matplotlib.pyplot", "matplotlib.animation"},
    "uamp.report": {"matplotlib", "matplotlib.pyplot"},
    "uamp.stats": {"rliable", "matplotlib", "matplotlib.pyplot", "statsmodels.stats.multitest"},  # seconds to import
    "uamp.sim.session": {"libsumo", "sumolib.miscutils", "traci.connection"},
    "uamp.sumo_install": {"sumo"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = _modules()


def _imports(path: Path) -> tuple[set[str], list[tuple[int, str]]]:
    """(modules imported at module level, (line, module) of imports inside functions or classes)."""
    tree = ast.parse(path.read_text())
    top: set[str] = set()
    nested: list[tuple[int, str]] = []

    def names(node: ast.AST) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            return [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        return []

    def type_checking(node: ast.If) -> bool:
        return isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"

    for node in tree.body:
        if isinstance(node, ast.If) and type_checking(node):
            continue
        top.update(names(node))
        for inner in ast.walk(node):
            if inner is not node and isinstance(inner, (ast.Import, ast.ImportFrom)):
                nested += [(inner.lineno, n) for n in names(inner)[:1]]
    return top, nested


def _internal(imported: set[str]) -> set[str]:
    """The package modules among imported names (``from uamp.env import features`` names uamp.env.features)."""
    return {n for n in imported if n in MODULES}


def _part(module: str) -> str:
    for prefix in sorted(LAYERS, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return prefix
    return module


def test_every_module_has_a_layer():
    assert {m for m in MODULES if m != "uamp" and _part(m) not in LAYERS} == set()


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "uamp"))
def test_imports_point_down_the_house(module):
    top, _ = _imports(MODULES[module])
    rank = LAYERS[_part(module)]
    upward = sorted(m for m in _internal(top) if LAYERS.get(_part(m), 0) > rank)
    assert upward == [], f"{module} (rank {rank}) imports {upward}"


def _circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (module -> modules it imports), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_import_circle():
    graph = {m: _internal(_imports(p)[0]) - {m} for m, p in MODULES.items()}
    # A package's __init__ importing its own submodules (uamp.env -> uamp.env.highway_env, which
    # imports uamp.env.features) is Python's package mechanism, not a circle of the house.
    graph = {m: {d for d in deps if not (m != "uamp" and d.startswith(m + "."))} for m, deps in graph.items()}
    assert _circle(graph) is None, "import circle: " + " -> ".join(_circle(graph) or [])


def test_imports_inside_functions_are_only_optional_or_heavy_dependencies():
    hidden = [f"{m}:{line} {name}" for m, p in MODULES.items() for line, name in _imports(p)[1]
              if name not in LAZY_IMPORTS_ALLOWED.get(m, set())]
    assert hidden == []


def test_the_check_sees_a_circle_and_an_upward_arrow(tmp_path):
    """The checks above on a made-up package: they must not pass everything."""
    a = tmp_path / "a.py"
    a.write_text("from uamp.cli import app\nimport uamp.env\n\ndef f():\n    import uamp.algos.ppo\n")
    top, nested = _imports(a)
    assert _internal(top) == {"uamp.cli", "uamp.env"} and nested == [(5, "uamp.algos.ppo")]
    assert LAYERS[_part("uamp.cli")] > LAYERS[_part("uamp.env.features")]
    assert _circle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _circle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
