"""The layering of `wbm/`: the commands are the top floor, and the rooms' imports form no circle.

A room is a top-level package under `wbm/` (`demo`, `motion`, `rl`, ...). Every import counts,
inside functions too (`ast.walk`), since a deferred import is still an arrow between rooms.
"""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2] / "wbm"
COMMANDS = "commands"


def _imported_modules(path: pathlib.Path) -> set[str]:
    """Every absolute module name `path` imports (`from a.b import c` gives `a.b` and `a.b.c`)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def _room_of(path: pathlib.Path, root: pathlib.Path = ROOT) -> str | None:
    """`motion` for `wbm/motion/ik.py`; None for a top-level module (`wbm/cli.py`, `wbm/errors.py`)."""
    parts = path.relative_to(root).parts
    return parts[0] if len(parts) > 1 else None


def room_graph(root: pathlib.Path = ROOT) -> dict[str, dict[str, list[str]]]:
    """`{room: {other room: [file that imports it, ...]}}` over every library room (the commands left out)."""
    rooms = {p.name for p in root.iterdir() if (p / "__init__.py").is_file()}
    graph: dict[str, dict[str, list[str]]] = {room: {} for room in rooms - {COMMANDS}}
    for path in sorted(root.rglob("*.py")):
        room = _room_of(path, root)
        if room is None or room == COMMANDS:
            continue
        for name in _imported_modules(path):
            parts = name.split(".")
            if parts[0] == "wbm" and len(parts) > 1 and parts[1] in rooms and parts[1] != room:
                graph[room].setdefault(parts[1], []).append(str(path.relative_to(root)))
    return graph


def module_graph(room: str, root: pathlib.Path = ROOT) -> dict[str, dict[str, list[str]]]:
    """`{module: {module it imports: [its file]}}` over the modules of one room (`wbm.<room>.*`)."""
    files = {".".join(("wbm", *p.relative_to(root).with_suffix("").parts)): p for p in (root / room).rglob("*.py")}
    modules = {name.removesuffix(".__init__"): p for name, p in files.items()}
    graph: dict[str, dict[str, list[str]]] = {}
    for name, path in modules.items():
        graph[name] = {}
        for imported in _imported_modules(path):
            while imported and imported not in modules:  # `from wbm.demo.quality import x` -> wbm.demo.quality
                imported = imported.rpartition(".")[0]
            if imported and imported != name and modules[imported].name != "__init__.py":
                graph[name].setdefault(imported, []).append(str(path.relative_to(root)))
    return graph


def find_cycle(graph: dict[str, dict[str, list[str]]]) -> list[str] | None:
    """One circle of rooms `[a, b, ..., a]`, or None (depth-first search with colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(room: str) -> list[str] | None:
        state[room] = 1
        path.append(room)
        for other in sorted(graph.get(room, {})):
            if state.get(other) == 1:
                return path[path.index(other):] + [other]
            if other not in state and (found := visit(other)):
                return found
        path.pop()
        state[room] = 2
        return None

    for room in sorted(graph):
        if room not in state and (found := visit(room)):
            return found
    return None


def test_no_library_module_imports_the_commands():
    offenders = []
    for path in sorted(ROOT.rglob("*.py")):
        if _room_of(path) == COMMANDS or path == ROOT / "cli.py":
            continue
        bad = sorted(m for m in _imported_modules(path) if m == f"wbm.{COMMANDS}" or m.startswith(f"wbm.{COMMANDS}."))
        if bad:
            offenders.append(f"{path.relative_to(ROOT.parent)} imports {bad}")
    assert not offenders, offenders


def test_every_command_lives_in_the_commands_package():
    """No room keeps a `commands.py` of its own (the old layout, where a low room drove rooms above it)."""
    stray = [str(p.relative_to(ROOT.parent)) for p in ROOT.rglob("commands.py")]
    assert not stray, stray


def test_no_import_cycle_between_rooms():
    graph = room_graph()
    cycle = find_cycle(graph)
    if cycle:
        arrows = [f"{a} -> {b} ({', '.join(sorted(set(graph[a][b]))[:3])})" for a, b in zip(cycle, cycle[1:])]
        raise AssertionError("import cycle between rooms: " + "; ".join(arrows))


def test_the_cycle_finder_sees_a_circle(tmp_path):
    """The walk finds a circle of deferred imports, and none once one arrow goes."""
    for room, imports in {"a": "from wbm.b.x import f", "b": "def g():\n    import wbm.c.y", "c": "from wbm.a import z"}.items():
        (tmp_path / room).mkdir()
        (tmp_path / room / "__init__.py").write_text("")
        (tmp_path / room / "m.py").write_text(imports + "\n")
    assert find_cycle(room_graph(tmp_path)) == ["a", "b", "c", "a"]
    (tmp_path / "c" / "m.py").write_text("import numpy\n")
    assert find_cycle(room_graph(tmp_path)) is None


def test_no_room_imports_the_inpaint_room():
    """The torch room is a leaf under the commands: planning a demo for a residual run is the command's
    call, so the residual, tracker and motion rooms never pull torch in."""
    graph = room_graph()
    assert not [room for room, arrows in graph.items() if "inpaint" in arrows], {r: a.get("inpaint") for r, a in graph.items()}


def test_no_import_cycle_inside_the_demo_room():
    """Retargeting and the quality checks share the robot hands' models and capsules (`robot_hands`) instead
    of importing each other (quality -> retarget -> quality)."""
    assert find_cycle(module_graph("demo")) is None, find_cycle(module_graph("demo"))
