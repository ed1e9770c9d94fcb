"""What `wbm` prints when its output is piped or logged: whole lines, no bars, no library noise."""

import os
import pathlib
import subprocess
import sys

from rich.console import Console
from rich.table import Table

from wbm.terminal import print_table, progress, table_markdown

ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV = {k: v for k, v in os.environ.items() if k not in ("TF_CPP_MIN_LOG_LEVEL", "WBM_DEBUG")}
ENV.update(PYTHONPATH=str(ROOT), COLUMNS="80")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)


def test_wbm_robots_piped_prints_a_whole_markdown_table():
    proc = _run("-m", "wbm", "robots")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "| name | joints | free joints | actuators | bodies | collision geoms | mass (kg) | description |" in lines
    row = next(line for line in lines if line.startswith("| g1_dex3 |"))
    assert row.startswith("| g1_dex3 | 43 | 1 | 43 |") and row.endswith("| G1 29-DoF + 2 Dex3 hands |")
    assert "…" not in proc.stdout and "┃" not in proc.stdout


def test_table_markdown_and_progress_off_a_terminal(tmp_path):
    table = Table(title="t")
    table.add_column("name")
    table.add_column("value", justify="right")
    table.add_row("[bold]a|b[/bold]", "x" * 200)
    assert table_markdown(table).splitlines() == ["t", "", "| name | value |", "| --- | ---: |", f"| a\\|b | {'x' * 200} |"]
    with open(tmp_path / "log.txt", "w") as f:
        console = Console(file=f, soft_wrap=True)
        assert not console.is_terminal
        print_table(table, console)
        with progress(console) as bar:  # draws nothing off a terminal: no leftovers in logs
            task = bar.add_task("work", total=3)
            bar.update(task, completed=3)
    assert (tmp_path / "log.txt").read_text() == table_markdown(table) + "\n"


def test_library_noise_is_silenced_unless_debug():
    script = "import warnings; from wbm.cli import quiet_libraries; quiet_libraries(); import mujoco.mjx, os; " \
             "warnings.warn('The value of the smallest subnormal for <class numpy.float32> type is zero.', UserWarning); " \
             "print(os.environ['TF_CPP_MIN_LOG_LEVEL'])"
    quiet = _run("-c", script)
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout == "3\n" and "subnormal" not in quiet.stderr
    loud = _run("-c", "import mujoco.mjx")  # what the CLI hides: MJX prints this on every import without warp
    assert "Failed to import warp" in loud.stdout


def test_a_closed_pipe_ends_quietly():
    """`wbm robots | head -0`: the reader is gone before wbm prints; no BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "wbm", "robots"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # before the interpreter has even started: every write fails with EPIPE
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 141 and err == "", err


def test_without_rich_commands_print_plain_lines(monkeypatch, capsys):
    """The GPU image has no rich (tools/device): `console()` and `progress()` fall back to plain lines and a
    progress that draws nothing, so `wbm train inpaint` runs there."""
    import wbm.terminal as terminal

    monkeypatch.setattr(terminal, "rich_available", lambda: False)
    out = terminal.console()
    assert isinstance(out, terminal.PlainConsole) and not out.is_terminal
    with terminal.progress(out) as bar:
        task = bar.add_task("stage 1", total=3, info="")
        bar.update(task, completed=2, info="x")
    out.print("[green]trained in 3 s:[/green] runs/x [0.5 M]")
    out.print("stepping: [kept]", markup=False)  # as rich: no markup parsing asked, the text as it is
    assert capsys.readouterr().out == "trained in 3 s: runs/x [0.5 M]\nstepping: [kept]\n"


def _eval_plan_results():
    """`wbm eval plan` results of three planners and one probe, every metric set (4-digit values, as measured)."""
    import numpy as np

    from wbm.inpaint.evaluate import METRIC_COLUMNS, PlannerResult

    rng = np.random.default_rng(0)

    def result(name, seconds):
        return PlannerResult(name, {key: float(rng.uniform(0.001, 0.2)) for key, *_ in METRIC_COLUMNS}, 300, seconds)

    results = [result("reference", 0.0), result("ik", 1.5), result("inpaint (keyframes every 10)", 0.4)]
    return results, {"side_reach": [result("ik", 0.5), result("inpaint", 0.2)]}


def test_eval_plan_tables_fit_a_120_column_terminal():
    """`wbm eval plan` printed its 12-14 column markdown tables on a terminal, which wrapped them mid-cell at
    120 columns: there they are rich tables of the main columns (every one with --wide) that keep each cell whole;
    piped and in the results file, markdown with every column."""
    import io

    from wbm.commands.inpaint import TERMINAL_COLUMNS, TERMINAL_PROBE_COLUMNS, print_result_tables
    from wbm.inpaint.evaluate import result_tables

    results, probes = _eval_plan_results()
    tables = result_tables(results, "cpu", probes)
    assert max(len(line) for t in tables for line in t.markdown().splitlines()) > 150  # what wrapped

    def printed(wide, terminal=True):
        out = io.StringIO()
        console = Console(file=out, width=120, force_terminal=terminal, color_system=None, soft_wrap=True)  # as wbm's
        print_result_tables(tables, console, wide=wide)
        return out.getvalue()

    text = printed(wide=False)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 120
    for t in tables:
        shown = t.select(TERMINAL_PROBE_COLUMNS if t.keys[0] == "probe" else TERMINAL_COLUMNS)
        for row in shown.rows:
            # The row's first line holds its first name word and every number whole, each in its own cell.
            first = row[0].split()[0]
            line = next(line for line in lines if line.startswith(f"│ {first} ") and all(c in line for c in row[2:]))
            cells = [c.strip() for c in line.strip("│").split("│")]
            names = sum(key in ("planner", "probe") for key in shown.keys)
            assert cells[names:] == list(row[names:]), (cells, row)
    assert "legs" not in text and "waist" not in text and "--wide" in text
    wide = printed(wide=True)
    assert "legs" in wide and "waist" in wide and "--wide" not in wide  # every column
    piped = printed(wide=False, terminal=False)
    assert piped.strip() == "\n\n".join(t.markdown() for t in tables)  # whole markdown rows, every column
