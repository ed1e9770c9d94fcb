"""How `wbm` commands print: rich tables and progress bars on a terminal, whole plain lines off it.

Off a terminal (output piped or logged) rich would wrap or cut lines at 80
columns and leave a progress bar's last state in the log; there the commands
print markdown tables and no bars instead.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from typing import Any


def rich_available() -> bool:
    """rich is a dependency here, but the GPU machines' image lacks it (tools/device): commands that
    run there print through `PlainConsole` / `NullProgress` instead."""
    return importlib.util.find_spec("rich") is not None


def console(stderr: bool = False, highlight: bool = True):
    """A rich `Console` that never wraps a printed line off a terminal (a `PlainConsole` without rich).

    `highlight=False`: numbers and paths keep the colour of their line (log lines of a training run).
    """
    if not rich_available():
        return PlainConsole(stderr=stderr)
    from rich.console import Console

    return Console(stderr=stderr, soft_wrap=True, highlight=highlight)


def progress(console, *columns: Any, **kwargs: Any):
    """A rich `Progress` on `console`, disabled (draws nothing) off a terminal (a `NullProgress` without rich)."""
    if isinstance(console, PlainConsole):
        return NullProgress()
    from rich.progress import Progress

    return Progress(*columns, console=console, disable=not console.is_terminal, **kwargs)


def count(n: int, noun: str) -> str:
    """`1 layer`, `2 layers`, `0 layers` (nouns with a plain plural)."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


_MARKUP = re.compile(r"\[/?[a-z0-9 #_.,=-]*\]")


class PlainConsole:
    """What the commands use of a rich Console, for a Python without rich: whole lines, markup removed."""

    is_terminal = False

    def __init__(self, stderr: bool = False):
        self.file = sys.stderr if stderr else sys.stdout

    def print(self, *objects: Any, markup: bool = True, **_: Any) -> None:
        self.file.write(" ".join(_MARKUP.sub("", str(o)) if markup else str(o) for o in objects) + "\n")
        self.file.flush()


class NullProgress:
    """A progress bar that draws nothing (what a disabled rich Progress does off a terminal)."""

    def __enter__(self) -> "NullProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def start(self) -> None:
        return None

    def stop(self) -> None:
        return None

    def add_task(self, *_: Any, **__: Any) -> int:
        return 0

    def update(self, *_: Any, **__: Any) -> None:
        return None


class IterationBar:
    """A bar over `total` iterations with an info field, drawn on a terminal only (no leftovers in logs).

    `update(completed, total, info)` moves it; `close()` ends it. On a `PlainConsole` (no rich) it
    draws nothing.
    """

    def __init__(self, total: int, description: str, on=None):
        on = console() if on is None else on
        columns: tuple = ()
        if not isinstance(on, PlainConsole):
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

            columns = (TextColumn(f"[bold]{description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                       TextColumn("{task.fields[info]}"))
        self._progress = progress(on, *columns)
        self._progress.start()
        self._task = self._progress.add_task(description, total=total, info="")

    def update(self, completed: int, total: int | None = None, info: str = "") -> None:
        self._progress.update(self._task, completed=completed, total=total, info=info)

    def close(self) -> None:
        self._progress.stop()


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
