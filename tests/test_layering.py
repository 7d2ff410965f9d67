"""The folders import one another in one direction only: no arrow runs back up.

The layers, from the bottom: ``common`` (version, exit statuses, output policy: imports
nothing of tiremu), ``dbc`` (the CAN matrix), ``estimator`` (the physics), ``daemon`` (the
service), ``sim`` (the simulator), ``replay`` (logs and the commands on them), and ``tiremu``
(the dispatcher and its own commands, which may use everything). A folder may import only
folders below it. The graph comes from the source's AST, every import counted (also inside
functions and under ``TYPE_CHECKING``): ``tiremu.<folder>...`` is an arrow to that folder,
any other ``tiremu...`` (``tiremu.cli``, ``import tiremu``) one to the ``tiremu`` folder.
"""

from __future__ import annotations

import ast
import itertools
from collections import defaultdict
from collections.abc import Iterator, Mapping, Set
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("common", "dbc", "estimator", "daemon", "sim", "replay", "tiremu")
FOLDERS = LAYERS[:-1]  # the subpackages; "tiremu" is the package's own folder

Graph = Mapping[str, Mapping[str, list[str]]]  # folder -> folder -> ["file:line", ...]


def _modules(folder: str) -> Iterator[Path]:
    if folder == "tiremu":  # its own modules, not the linked folders nor tiremu/common
        yield from sorted((ROOT / "tiremu").glob("*.py"))
    elif folder == "common":
        yield from sorted((ROOT / "tiremu" / "common").rglob("*.py"))
    else:
        yield from sorted((ROOT / folder).rglob("*.py"))


def _target(module: str) -> str | None:
    """The folder an imported module lives in, ``None`` outside tiremu."""
    parts = module.split(".")
    if parts[0] != "tiremu":
        return None
    return parts[1] if len(parts) > 1 and parts[1] in FOLDERS else "tiremu"


def _imports(tree: ast.AST) -> Iterator[tuple[int, str]]:
    """(line, module) of every absolute import, ``from tiremu import x`` as ``tiremu.x``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"line {node.lineno}: a relative import"
            if node.module == "tiremu":
                yield from ((node.lineno, f"tiremu.{a.name}") for a in node.names)
            elif node.module:
                yield node.lineno, node.module


def folder_graph() -> Graph:
    graph: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for folder in LAYERS:
        for path in _modules(folder):
            for line, module in _imports(ast.parse(path.read_text(), str(path))):
                target = _target(module)
                if target is not None and target != folder:
                    graph[folder][target].append(f"{path.relative_to(ROOT)}:{line} {module}")
    return graph


def find_cycle(edges: Mapping[str, Set[str]]) -> list[str] | None:
    """A cycle of ``edges`` as [a, b, ..., a], or ``None`` (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(edges):
        if start not in state and (found := visit(start)) is not None:
            return found
    return None


def test_the_cycle_finder():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_every_folder_is_in_a_layer():
    subpackages = {p.name for p in (ROOT / "tiremu").iterdir() if (p / "__init__.py").is_file()}
    assert subpackages == set(FOLDERS)


def test_the_graph_sees_the_imports_it_must():
    """Guards the graph builder: arrows that certainly exist are found."""
    graph = folder_graph()
    for low, high in (("daemon", "estimator"), ("replay", "daemon"), ("tiremu", "replay")):
        assert graph[low][high], (low, high)
    assert any("tiremu/cli.py" in where for where in graph["tiremu"]["common"])


def test_no_cycle_between_folders():
    graph = folder_graph()
    cycle = find_cycle({a: set(targets) for a, targets in graph.items()})
    assert cycle is None, "a cycle: " + "; ".join(
        f"{a} -> {b} ({graph[a][b][0]})" for a, b in itertools.pairwise(cycle)
    )


def test_every_arrow_points_down_the_layers():
    graph = folder_graph()
    upward = [
        where
        for folder, targets in graph.items()
        for target, places in targets.items()
        if LAYERS.index(target) > LAYERS.index(folder)
        for where in places
    ]
    assert not upward, upward
