"""Shared reporting for benchmark scripts: print a table, append it to docs/benchmarks.md.

The scripts print only unless given `--record` (docs/benchmarks.md is tracked: a trial
run must not change it).

    from benchmarks.report import append_table
    append_table("contact_terms", ["envs", "ms/call"], [[4096, 1.23]], notes="...")

Each entry gets a heading with the title and date, then the script, its
command line and the hardware (CPU model and cores, accelerators as JAX or
torch sees them), the markdown table and the notes. Only the standard library
is required; `rich` pretty-prints the table when it is installed.
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import sys
import tempfile
from pathlib import Path

DEFAULT_PATH = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
_HEADER = "# Benchmarks\n\nMeasured by the scripts in `benchmarks/`; each entry is appended by `benchmarks/report.py`.\n"


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (falls back to `platform.processor()`)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def accelerators() -> str:
    """Devices of the frameworks already imported by the caller (never imports one)."""
    parts = []
    jax = sys.modules.get("jax")
    if jax is not None:
        devs = jax.devices()
        kinds = sorted({getattr(d, "device_kind", d.platform) for d in devs})
        parts.append(f"jax {jax.__version__}: {len(devs)} x {', '.join(kinds)} ({devs[0].platform})")
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        parts.append(f"torch {torch.__version__}: {torch.cuda.device_count()} x {torch.cuda.get_device_name(0)}")
    return "; ".join(parts) or "none reported"


def hardware_summary() -> str:
    """One line: CPU model, core count, accelerators."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{cpu_model()}, {cores} cores available; accelerators: {accelerators()}"


def markdown_table(columns: list[str], rows: list[list]) -> str:
    def cell(v) -> str:
        if isinstance(v, float):
            return f"{v:.4g}" if abs(v) < 1000 else f"{v:,.0f}"
        return str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for r in rows:
        if len(r) != len(columns):
            raise ValueError(f"append_table: row {r} has {len(r)} cells, expected {len(columns)} ({columns})")
        lines.append("| " + " | ".join(cell(v) for v in r) + " |")
    return "\n".join(lines)


def _print(title: str, columns: list[str], rows: list[list], table_md: str) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:
        print(f"\n{title}\n{table_md}\n")
        return
    t = Table(title=title)
    for c in columns:
        t.add_column(c)
    for r in rows:
        t.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r))
    Console(width=200).print(t)


def append_table(title: str, columns: list[str], rows: list[list], notes: str = "", path: str | Path | None = None, record: bool = False) -> str:
    """Print a table and append it, with provenance, to `docs/benchmarks.md`.

    Args:
      title: what was measured (the heading).
      columns, rows: the table; floats get 4 significant digits (no exponent
        form: >= 1000 prints as a rounded integer).
      notes: free text placed under the table (caveats, what each column means).
      path: the markdown file (default: the repository's docs/benchmarks.md).
      record: also append to `path` (default False: print only).

    Returns:
      The markdown entry.
    """
    table_md = markdown_table(columns, rows)
    _print(title, columns, rows, table_md)
    stamp = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    script = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "?"
    command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    entry = (
        f"\n## {title} — {stamp}\n\n"
        f"- script: `{script}`\n- command: `{command}`\n- hardware: {hardware_summary()}\n"
        f"- python {platform.python_version()}\n\n{table_md}\n"
    )
    if notes:
        entry += f"\n{notes.strip()}\n"
    if record:
        target = Path(path) if path is not None else DEFAULT_PATH
        target.parent.mkdir(parents=True, exist_ok=True)
        old = target.read_text() if target.exists() else _HEADER
        # Atomic: a crash mid-write never leaves a truncated file.
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(old.rstrip("\n") + "\n" + entry)
        os.replace(tmp, target)
    return entry
