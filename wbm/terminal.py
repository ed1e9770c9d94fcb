"""How `wbm` commands print: rich tables and progress bars on a terminal, whole plain lines off it.

Off a terminal (output piped or logged) rich would wrap or cut lines at 80
columns and leave a progress bar's last state in the log; there the commands
print markdown tables and no bars instead.
"""

from __future__ import annotations

from typing import Any


def console(stderr: bool = False):
    """A rich `Console` that never wraps a printed line off a terminal."""
    from rich.console import Console

    return Console(stderr=stderr, soft_wrap=True)


def progress(console, *columns: Any, **kwargs: Any):
    """A rich `Progress` on `console`, disabled (draws nothing) off a terminal."""
    from rich.progress import Progress

    return Progress(*columns, console=console, disable=not console.is_terminal, **kwargs)


def table_markdown(table) -> str:
    """A rich `Table` as a markdown table (its title, if any, on the line before); cells as plain text."""
    from rich.text import Text

    def plain(cell: Any) -> str:
        text = cell.plain if isinstance(cell, Text) else Text.from_markup(str(cell)).plain
        return text.replace("|", "\\|").replace("\n", " ")

    header = [plain(c.header) for c in table.columns]
    rows = list(zip(*[[plain(cell) for cell in c.cells] for c in table.columns]))
    align = ["---:" if c.justify == "right" else "---" for c in table.columns]
    lines = [f"{plain(table.title)}", ""] if table.title else []
    lines += ["| " + " | ".join(header) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def print_table(table, console) -> None:
    """The rich table on a terminal; a markdown table of whole lines elsewhere."""
    if console.is_terminal:
        console.print(table)
    else:
        console.file.write(table_markdown(table) + "\n")
        console.file.flush()
