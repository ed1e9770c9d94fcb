"""Library code never imports a command module (`wbm/<room>/commands.py` holds only argument parsing)."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2] / "wbm"


def _imported_modules(path: pathlib.Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_no_library_module_imports_a_commands_module():
    offenders = []
    for path in sorted(ROOT.rglob("*.py")):
        if path.name == "commands.py" or path == ROOT / "cli.py":
            continue
        bad = [m for m in _imported_modules(path) if m.split(".")[-1] == "commands" and m.startswith("wbm")]
        if bad:
            offenders.append(f"{path.relative_to(ROOT.parent)} imports {bad}")
    assert not offenders, offenders


def test_commands_modules_import_only_commands_cli_or_library():
    """A commands module may import the library; no commands module imports another room's commands."""
    for path in sorted(ROOT.rglob("commands.py")):
        room = path.parent.name
        for m in _imported_modules(path):
            if m.startswith("wbm.") and m.split(".")[-1] == "commands":
                assert m == f"wbm.{room}.commands", f"{path} imports {m}"
