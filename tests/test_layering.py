"""The layering of docs/ARCHITECTURE.md, read from the imports of every module of predator_ros (ast, no import).

Each package (a folder of predator_ros/, or a top-level module) sits in a layer and imports, at module level,
only from lower layers; packages of one layer do not import each other. An import inside a function (lazy)
may reach higher only where LAZY_UPWARD names it. No two modules import each other, directly or round a
cycle, counting lazy imports too. (ROS itself: tests/test_foundation_imports.py.)
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "predator_ros"

# Lowest first: the layers of docs/ARCHITECTURE.md ("Layers").
LAYERS = [
    {"predator_ros", "config", "share", "weights", "tool"},
    {"geometry"},
    {"data", "model"},
    {"registration"},
    {"mapping", "training"},
    {"messages", "evaluation", "node_settings"},
    {"bags", "parameter_table"},
    {"replay", "ros"},
    {"batch", "adapt"},
    {"benchmarks"},
    {"cli", "docs"},
]
# (importing module, imported package): lazy imports of a higher or same layer, each for a reason.
LAZY_UPWARD = {
    # the real-time replay plays a bag into a node: its rclpy half is ros/replay_player.py, loaded only then
    ("predator_ros.replay.realtime", "ros"),
}
LAYER = {package: i for i, layer in enumerate(LAYERS) for package in layer}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(path) for path in PACKAGE_DIR.rglob("*.py")}


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(imported predator_ros module, lazy) of every import in the file; `from a import b` names a.b when b is a
    module, else a."""
    found = []

    def visit(node, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                found.extend((alias.name, inner) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                for alias in child.names:
                    name = f"{child.module}.{alias.name}"
                    found.append((name if name in MODULES else child.module, inner))
            visit(child, inner)

    visit(ast.parse(path.read_text()), False)
    return [(name, lazy) for name, lazy in found if name == "predator_ros" or name.startswith("predator_ros.")]


@functools.cache
def _parsed() -> tuple[tuple[str, tuple[tuple[str, bool], ...]], ...]:
    return tuple((_module_name(path), tuple(_imports(path))) for path in sorted(PACKAGE_DIR.rglob("*.py")))


def _graph() -> dict[str, list[tuple[str, bool]]]:
    """Module -> its (imported module, lazy) imports; a fresh copy each call, parsed once."""
    return {module: list(imports) for module, imports in _parsed()}


def layering_violations(graph: dict[str, list[tuple[str, bool]]]) -> list[str]:
    problems = []
    for module, imports in graph.items():
        source = _package(module)
        if source not in LAYER:
            problems.append(f"{module}: package {source} is in no layer of LAYERS")
            continue
        for imported, lazy in imports:
            target = _package(imported)
            if target == source:
                continue
            if target not in LAYER:
                problems.append(f"{module} imports {imported}: package {target} is in no layer of LAYERS")
            elif LAYER[target] >= LAYER[source] and not (lazy and (module, target) in LAZY_UPWARD):
                how = "lazily " if lazy else ""
                problems.append(
                    f"{module} {how}imports {imported}: layer {LAYER[target]} ({target}) is not below "
                    f"layer {LAYER[source]} ({source})"
                )
    return problems


def import_cycles(graph: dict[str, list[tuple[str, bool]]]) -> list[list[str]]:
    """The cycles of the module graph (lazy imports included), one per strongly connected set of modules; a
    package's __init__ counts as imported by every module under it that is imported."""
    edges: dict[str, set[str]] = {module: set() for module in graph}
    for module, imports in graph.items():
        for imported, _ in imports:
            parents = imported.split(".")
            for i in range(2, len(parents) + 1):  # importing a.b.c runs a.b first
                parent = ".".join(parents[:i])
                if parent in graph and parent != module and not module.startswith(parent + "."):
                    edges[module].add(parent)
    index, low, stack, on_stack, cycles, counter = {}, {}, [], set(), [], [0]

    def connect(module: str) -> None:  # Tarjan's strongly connected components
        index[module] = low[module] = counter[0]
        counter[0] += 1
        stack.append(module)
        on_stack.add(module)
        for other in edges[module]:
            if other not in index:
                connect(other)
                low[module] = min(low[module], low[other])
            elif other in on_stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            component = []
            while True:
                other = stack.pop()
                on_stack.discard(other)
                component.append(other)
                if other == module:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in graph:
        if module not in index:
            connect(module)
    return cycles


def test_every_package_imports_only_the_layers_below_it():
    assert layering_violations(_graph()) == []


def test_no_modules_import_each_other():
    assert import_cycles(_graph()) == []


def test_the_checks_catch_a_new_violation():
    """registration importing mapping, ros importing replay, and a lazy round trip: each is reported."""
    graph = _graph()
    graph["predator_ros.registration.worker"] = [
        *graph["predator_ros.registration.worker"],
        ("predator_ros.mapping.verifiers", True),
    ]
    graph["predator_ros.ros.replay_player"] = [
        *graph["predator_ros.ros.replay_player"],
        ("predator_ros.replay.in_process", False),
    ]
    problems = layering_violations(graph)
    assert any(p.startswith("predator_ros.registration.worker lazily imports predator_ros.mapping") for p in problems)
    assert any(p.startswith("predator_ros.ros.replay_player imports predator_ros.replay") for p in problems)
    graph["predator_ros.mapping.storage"] = [
        *graph["predator_ros.mapping.storage"],
        ("predator_ros.mapping.pipeline", True),
    ]
    assert any(
        {"predator_ros.mapping.pipeline", "predator_ros.mapping.storage"} <= set(c) for c in import_cycles(graph)
    )
