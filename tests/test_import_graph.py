"""The package's imports point one way: no cycle among its modules (imports inside functions
count too), and no layer imports one above it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import memphis_sumo

PACKAGE_DIR = Path(memphis_sumo.__file__).resolve().parent

# Each layer may import only from the layers listed for it (and itself). Modules directly
# under memphis_sumo/ (errors, config, paths, atomic, ...) are named by their file name.
ALLOWED = {
    "base": {"base"},
    "sim": {"base"},
    "sumo": {"base"},
    "track": {"base", "sim", "sumo"},
    "envs": {"base", "sim", "sumo", "track"},
    "scenario": {"base", "sim", "sumo", "track", "envs"},
    "agents": {"base", "sim", "track", "envs", "scenario"},
    "report": {"base"},
    "experiments": {
        "base",
        "sim",
        "sumo",
        "track",
        "envs",
        "scenario",
        "agents",
        "report",
        "tune",
    },  # fmt: skip
    "commands": {
        "base",
        "sim",
        "sumo",
        "track",
        "envs",
        "scenario",
        "agents",
        "report",
        "experiments",
        "tune",
        "commands",
    },  # fmt: skip
    "tune": {"base", "sim", "track", "envs", "scenario", "agents", "report"},
}
BASE_MODULES = {"errors", "config", "paths", "atomic", "outputs", "checks", "__init__"}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE_DIR.rglob("*.py")}


def imported_modules(path: Path, name: str, known: set[str]) -> set[str]:
    """Package modules `path` imports anywhere in its body (functions included)."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".")
                if not is_package:
                    anchor = anchor[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
        for target in targets:
            # `from a.b import c`: the module a.b.c if it is one, else a.b
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = package_modules()
    known = set(modules)
    return {name: imported_modules(path, name, known) for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first == last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def layer_of(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or (len(parts) == 2 and parts[1] in BASE_MODULES | {"cli"}):
        return "commands" if parts[-1] == "cli" else "base"
    return parts[1]


def test_the_package_has_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_each_layer_imports_only_the_layers_below_it():
    wrong = []
    for module, targets in import_graph().items():
        if module == "memphis_sumo":
            continue  # the package's __init__ only registers env entry points (strings)
        layer = layer_of(module)
        allowed = ALLOWED[layer] | {layer}
        for target in sorted(targets):
            if target != "memphis_sumo" and layer_of(target) not in allowed:
                wrong.append(f"{module} -> {target}")
    assert not wrong, "imports against the layering: " + ", ".join(wrong)


@pytest.mark.parametrize(
    "graph, cycle",
    [
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
        ({"a": {"b"}, "b": set(), "c": {"a"}}, None),
    ],
)
def test_find_cycle_finds_cycles(graph, cycle):
    assert find_cycle(graph) == cycle


def test_function_level_imports_count(tmp_path):
    source = tmp_path / "mod.py"
    source.write_text("def f():\n    from memphis_sumo.envs import track_env\n")
    found = imported_modules(source, "memphis_sumo.x", {"memphis_sumo.envs.track_env"})
    assert found == {"memphis_sumo.envs.track_env"}
