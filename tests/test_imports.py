"""No import cycle among the modules of transport_env, baselines and agents, read from their imports."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("transport_env", "baselines", "agents")


def module_files() -> dict[str, Path]:
    """Every module of the packages by dotted name; a package is named by its folder."""
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's imports among ``modules``, from every import statement, those inside functions too.

    ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.
    Importing ``a.b.c`` also runs ``a`` and ``a.b``, but those edges are left out: a package's
    ``__init__`` importing a submodule that imports a sibling is not a cycle of the code's making.
    """
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        here = name.split(".") if is_package else name.split(".")[:-1]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[: len(here) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module
                for alias in node.names:
                    submodule = f"{source}.{alias.name}"
                    targets.add(submodule if submodule in modules else source)
        graph[name] = {target for target in targets if target in modules and target != name}
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's cycles, one a strongly connected component of more than one module
    (or a module importing itself), each given as a path ``[a, b, ..., a]``."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph.get(node, ()):
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return [_cycle_path(graph, component) for component in components]


def _cycle_path(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """One cycle through the component's first module, by breadth-first search inside it."""
    start, members = component[0], set(component)
    parents: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for nxt in sorted(graph[node] & members):
                if nxt == start:
                    path = [start]
                    while node != start:
                        path.append(node)
                        node = parents[node]
                    return [start, *reversed(path[1:]), start]
                if nxt not in parents:
                    parents[nxt] = node
                    following.append(nxt)
        frontier = following
    raise AssertionError(f"no cycle through {start} in {component}")


def test_detector_finds_a_hand_built_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    assert find_cycles(graph) == [["a", "b", "c", "a"], ["e", "e"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_from_import_resolves_to_the_submodule():
    graph = import_graph(module_files())
    assert "transport_env.task" in graph["transport_env.env"]
    assert "transport_env" not in graph["transport_env.vector"]


def test_no_import_cycle():
    cycles = find_cycles(import_graph(module_files()))
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(cycle) for cycle in cycles)


def test_each_engine_is_one_folder():
    """``agents`` by engine: the modules beside ``agents/sb3/`` and ``agents/rllib/`` import
    neither, and neither engine imports the other, so an engine's extra is all it needs."""
    graph = import_graph(module_files())
    engines = ("agents.sb3", "agents.rllib")

    def engine(module: str) -> str | None:
        return next((e for e in engines if module == e or module.startswith(e + ".")), None)

    assert graph["agents.sb3.train"] & {"agents.sb3.vec_env", "agents.train_config"}  # the graph sees agents
    crossings = sorted(
        f"{module} -> {target}"
        for module, targets in graph.items() if module.startswith("agents.")
        for target in targets if engine(target) not in (None, engine(module))
    )
    assert not crossings, "imports across engines or from a shared module into one:\n" + "\n".join(crossings)
