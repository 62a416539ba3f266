"""The packages' import graph, read from the source (ast): no module imports itself round a
circle, nor a stage of the world or the controller another round a circle (each stage's
``__init__`` imports all its modules); the layering of CONVENTIONS holds (protocol imports no process; the world and the
controller never import each other nor the harness); inside the world and the controller only
``node/`` and ``__main__`` import zenoh; and their modules import from modules, never from a
package of their own (``from world_server.physics import X`` would make cycles)."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "world_server", "vision_controller", "harness")
PROCESSES = ("world_server", "vision_controller")  # cut into stage subpackages, with node/ their Zenoh shell


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def _modules() -> dict[str, Path]:
    return {_module_name(p): p for package in PACKAGES for p in sorted((REPO / package).rglob("*.py"))}


@functools.cache
def _statements(name: str, path: Path) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """Each import in ``name``'s source (lazy imports in functions too) as (module, names taken
    from it): ``import a.b`` is ``("a.b", ())``, ``from ..c import d, e`` is ``("pkg.c", ("d", "e"))``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            found.append((source, tuple(alias.name for alias in node.names)))
    return tuple(found)


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports anywhere in its source (lazy imports in functions too)."""
    found = set()
    for source, names in _statements(name, path):
        found.add(source)
        # ``from pkg import mod`` imports the module pkg.mod, not only pkg.
        found |= {f"{source}.{n}" for n in names if f"{source}.{n}" in known}
    return {m for m in found if m in known and m != name}


@functools.cache  # the source does not change during a run; read it once
def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, set(modules)) for name, path in modules.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path ``[a, b, ..., a]``, or None (iterative depth-first search)."""
    state: dict[str, str] = {}  # "active" on the current path, "done" once fully explored
    for root in sorted(graph):
        if root in state:
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = "active"
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = "done"
                stack.pop()
            elif state.get(nxt) == "active":
                return path[path.index(nxt) :] + [nxt]
            elif nxt not in state:
                state[nxt] = "active"
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def test_the_walk_finds_the_imports_it_should():
    graph = _graph()
    assert {"harness.loopback", "harness.rundata", "harness.settings"} <= graph["harness"]
    assert "harness.mcap.recorder" in graph["harness.loopback"]  # a lazy import, inside a function
    assert "protocol.keys" in graph["harness.mcap.format"]
    assert "harness.rundata" in graph["harness.mcap.reader"]  # ``from ..rundata import``


def test_cycle_detection_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle():
    cycle = _cycle(_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("protocol", ("world_server", "vision_controller", "harness")),
        ("world_server", ("vision_controller", "harness")),
        ("vision_controller", ("world_server", "harness")),
    ],
)
def test_the_layers_import_only_downward(package, forbidden):
    wrong = {
        (name, target)
        for name, targets in _graph().items()
        if name.split(".")[0] == package
        for target in targets
        if target.split(".")[0] in forbidden
    }
    assert not wrong, wrong


def _stage(name: str) -> str:
    """The package a module's import brings in whole: its top package's subpackage or module."""
    return ".".join(name.split(".")[:2])


def _stage_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Which stage imports which: importing one module of a stage runs its ``__init__``, which
    imports every module of the stage, so a stage depends on all its modules' imports."""
    stages: dict[str, set[str]] = {}
    for name, targets in graph.items():
        stages.setdefault(_stage(name), set()).update(_stage(t) for t in targets if _stage(t) != _stage(name))
        for target in targets:
            stages.setdefault(_stage(target), set())
    return stages


def test_the_stage_graph_finds_a_cycle_the_module_graph_does_not_have():
    graph = {
        "world_server.physics.drag": {"world_server.task.judge"},
        "world_server.physics.scene": set(),
        "world_server.task.judge": set(),
        "world_server.task.episode": {"world_server.physics.scene"},
    }
    assert _cycle(graph) is None
    assert _cycle(_stage_graph(graph)) == ["world_server.physics", "world_server.task", "world_server.physics"]


def test_no_stage_imports_itself_round_a_circle():
    stages = _stage_graph({n: t for n, t in _graph().items() if n.split(".")[0] in PROCESSES})
    assert {"world_server.physics", "vision_controller.estimation"} <= set(stages)
    cycle = _cycle(stages)
    assert cycle is None, "stage import cycle: " + " -> ".join(cycle)


def _in_the_shell(name: str) -> bool:
    return len(name.split(".")) > 1 and name.split(".")[1] in ("node", "__main__")


def _zenoh_importers() -> set[str]:
    """The project modules that import zenoh themselves."""
    return {
        name
        for name, path in _modules().items()
        if any(source.split(".")[0] == "zenoh" for source, _ in _statements(name, path))
    }


def _reaching_zenoh(graph: dict[str, set[str]], importers: set[str]) -> dict[str, list[str]]:
    """Each module of the world or the controller outside its shell that imports zenoh, itself or
    through project modules, with one chain of imports ``[module, ..., importer, "zenoh"]``."""
    chains = {}
    for root in sorted(n for n in graph if n.split(".")[0] in PROCESSES and not _in_the_shell(n)):
        parents: dict[str, str | None] = {root: None}
        queue = [root]
        while queue:
            name = queue.pop(0)
            if name in importers:
                chain = [name]
                while parents[chain[0]] is not None:
                    chain.insert(0, parents[chain[0]])
                chains[root] = [*chain, "zenoh"]
                break
            for target in sorted(graph.get(name, ())):
                if target not in parents:
                    parents[target] = name
                    queue.append(target)
    return chains


def test_the_zenoh_check_finds_a_planted_import_outside_the_shell():
    graph = {
        "world_server.physics.drag": {"world_server.node.server"},
        "world_server.node.server": {"protocol.transport"},
        "world_server.__main__": {"protocol.transport"},
        "vision_controller.arm.model": {"protocol.keys"},
        "vision_controller.cameras.model": set(),
        "protocol.transport": set(),
        "protocol.keys": set(),
    }
    importers = {"protocol.transport", "vision_controller.cameras.model"}
    assert _reaching_zenoh(graph, importers) == {
        "vision_controller.cameras.model": ["vision_controller.cameras.model", "zenoh"],
        "world_server.physics.drag": [
            "world_server.physics.drag",
            "world_server.node.server",
            "protocol.transport",
            "zenoh",
        ],
    }


def test_only_the_processes_shells_import_zenoh():
    graph, importers = _graph(), _zenoh_importers()
    assert {"protocol.transport", "world_server.__main__", "vision_controller.__main__"} <= importers
    assert any(_in_the_shell(n) and n.startswith("world_server.node.") for n in importers)
    # Through protocol.transport or a node module counts too: the stages run without zenoh.
    wrong = _reaching_zenoh(graph, importers)
    assert not wrong, "\n".join(" -> ".join(chain) for chain in wrong.values())


def _from_a_package(
    name: str, statements: tuple[tuple[str, tuple[str, ...]], ...], modules: set[str], packages: set[str]
):
    """The imports by which ``name`` takes names from a package's ``__init__`` of its own top
    package (``from world_server.physics import X``); ``from pkg import module`` is a module."""
    top = name.split(".")[0]
    return [
        f"{name}: " + (f"from {source} import {n}" if n else f"import {source}")
        for source, names in statements
        if source in packages and source != name and source.split(".")[0] == top
        for n in names or (None,)
        if n is None or f"{source}.{n}" not in modules
    ]


def test_the_package_check_finds_a_planted_import_from_a_stage():
    modules = {"world_server.physics", "world_server.physics.drag", "world_server.task.judge", "protocol"}
    packages = {"world_server.physics", "protocol"}
    statements = [
        ("world_server.physics", ("rk4_step",)),
        ("world_server.physics", ("drag",)),
        ("world_server.physics.drag", ("rk4_step",)),
        ("protocol", ("Image",)),
        ("world_server.physics", ()),
    ]
    assert _from_a_package("world_server.task.judge", statements, modules, packages) == [
        "world_server.task.judge: from world_server.physics import rk4_step",
        "world_server.task.judge: import world_server.physics",
    ]


def test_modules_import_from_modules_not_from_a_package_of_their_own():
    paths = _modules()
    packages = {name for name, path in paths.items() if path.name == "__init__.py"}
    wrong = [
        line
        for name, path in paths.items()
        if name.split(".")[0] in PROCESSES
        for line in _from_a_package(name, _statements(name, path), set(paths), packages)
    ]
    assert not wrong, "\n".join(wrong)


def _loaded_at_import(root: str) -> set[str]:
    """The project modules importing ``root`` loads, and what they import at module level: every
    package above each module too, lazy imports in functions not."""
    modules, seen, todo = _modules(), set(), [root]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for i in range(1, len(parts) + 1):  # importing a.b.c runs a and a.b first
            module = ".".join(parts[:i])
            if module in modules and module not in seen:
                seen.add(module)
                tree = ast.parse(modules[module].read_text())
                nodes = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
                for node in nodes:
                    for source, names in _statements_of(module, modules[module], node):
                        todo.append(source)
                        todo += [f"{source}.{n}" for n in names if f"{source}.{n}" in modules]
    return seen


def _statements_of(name: str, path: Path, node: ast.stmt) -> list[tuple[str, tuple[str, ...]]]:
    """``_statements`` of one import statement."""
    if isinstance(node, ast.Import):
        return [(alias.name, ()) for alias in node.names]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    source = node.module
    if node.level:
        base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    return [(source, tuple(alias.name for alias in node.names))]


def test_the_import_time_walk_leaves_out_lazy_imports():
    loaded = _loaded_at_import("harness.loopback")
    assert {"harness", "harness.rundata", "protocol.keys"} <= loaded
    assert "harness.mcap.recorder" not in loaded  # imported inside a function


@pytest.mark.parametrize("main", ["world_server.__main__", "vision_controller.__main__"])
def test_a_process_starts_without_scipy(main):
    """scipy's optimisers, splines and rotations are imported where they are used: loading them at
    start-up cost every loopback pair ~0.5 s before its first throw (docs/speed.md)."""
    modules = _modules()
    at_start = []
    for name in sorted(_loaded_at_import(main)):
        tree = ast.parse(modules[name].read_text())
        nodes = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        if any(s.split(".")[0] == "scipy" for n in nodes for s, _ in _statements_of(name, modules[name], n)):
            at_start.append(name)
    assert at_start == []
