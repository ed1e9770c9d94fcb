"""Progress reporting for `train_loop`: a rich progress bar, a CSV log and PNG training curves.

The library reports, the CLI decides how: `train_loop` calls
`progress_fn(env_steps, metrics)`; `TrainingLogger` is the `progress_fn`
the CLI wires in:

    with TrainingLogger(run_dir, total_env_steps) as log:
        train_loop(..., progress_fn=log)

* `<run_dir>/progress.csv`: one row per iteration, columns `step` then the
  metric names (sorted). Rows are appended and flushed; a run resumed from a
  checkpoint first drops the rows at or after its first new step, so a crash
  between a checkpoint and the next one leaves no duplicates.
* `<run_dir>/curves.png`: one panel per metric against env steps, redrawn
  at most every `plot_interval_s` seconds and on `close()`, written
  atomically. (A redraw of ~25 panels costs ~1-3 s of host time; the training
  loop keeps one iteration in flight meanwhile, so redraw rarely.)
"""

from __future__ import annotations

import csv
import math
import os
import pathlib
import time
from collections.abc import Mapping, Sequence

import numpy as np

from wbm.fileio import atomic_path

# Metrics shown next to the progress bar when present.
SUMMARY_KEYS = ("episode/return", "episode/length", "loss/value", "policy/kl", "optim/lr", "time/env_steps_per_s")


def _fmt(value: float) -> str:
    if value != value:  # NaN
        return "nan"
    magnitude = abs(value)
    if magnitude >= 1e4 or (0 < magnitude < 1e-3):
        return f"{value:.3g}"
    return f"{value:.4g}"


class TrainingLogger:
    """A `progress_fn(step, metrics)` that drives a progress bar, a CSV file and a PNG plot."""

    def __init__(
        self,
        run_dir: str | os.PathLike,
        total_env_steps: int,
        *,
        csv_name: str = "progress.csv",
        plot_name: str = "curves.png",
        plot_interval_s: float | None = 120.0,
        plot_keys: Sequence[str] | None = None,
        summary_keys: Sequence[str] = SUMMARY_KEYS,
        progress_bar: bool = True,
    ):
        """
        Args:
          run_dir: directory for the CSV and the PNG (created).
          total_env_steps: the progress bar's total.
          plot_interval_s: redraw the PNG at most this often (None: only on close).
          plot_keys: metrics to plot (default: all, in sorted order).
          summary_keys: metrics printed next to the bar.
          progress_bar: show the rich bar (off for non-interactive logs).
        """
        self.run_dir = pathlib.Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.run_dir / csv_name
        self.plot_path = self.run_dir / plot_name
        self.total_env_steps = int(total_env_steps)
        self.plot_interval_s = plot_interval_s
        self._last_plot = time.monotonic()
        self.plot_keys = None if plot_keys is None else tuple(plot_keys)
        self.plot_ok = True  # False once a redraw failed or matplotlib is missing: no more attempts
        self.summary_keys = tuple(summary_keys)
        self.rows: list[dict[str, float]] = []
        self.columns: list[str] | None = None
        self._csv_file = None
        self._writer = None
        self._progress = None
        self._task = None
        if progress_bar:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(
                TextColumn("[bold]train"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[summary]}"),
            )
            self._progress.start()
            self._task = self._progress.add_task("train", total=self.total_env_steps, summary="")

    # CSV -----------------------------------------------------------------

    def _load_previous(self, first_step: int) -> None:
        """Keeps the rows of an earlier (resumed) run that come before `first_step`."""
        if self.csv_path.is_file():
            self.rows += [r for r in read_csv_rows(self.csv_path) if r.get("step", math.inf) < first_step]

    def _rewrite_csv(self) -> None:
        """Writes all rows with the current columns atomically, then reopens the file for appending."""
        if self._csv_file is not None:
            self._csv_file.close()
        tmp = self.csv_path.with_name(f".{self.csv_path.name}.tmp-{os.getpid()}")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns)
            writer.writeheader()
            for row in self.rows:
                writer.writerow({k: row.get(k, "") for k in self.columns})
        os.replace(tmp, self.csv_path)
        self._csv_file = open(self.csv_path, "a", newline="")
        self._writer = csv.DictWriter(self._csv_file, fieldnames=self.columns)

    def __call__(self, step: int, metrics: dict[str, float]) -> None:
        row = {"step": float(step), **{k: float(v) for k, v in metrics.items()}}
        if self.columns is None:
            self._load_previous(step)
            seen = {k for r in self.rows for k in r}
            self.columns = ["step", *sorted((seen | set(row)) - {"step"})]
            self.rows.append(row)
            self._rewrite_csv()
        else:
            self.rows.append(row)
            if set(row) - set(self.columns):  # a metric appeared: widen the header
                self.columns = ["step", *sorted((set(self.columns) | set(row)) - {"step"})]
                self._rewrite_csv()
            else:
                self._writer.writerow({k: row.get(k, "") for k in self.columns})
                self._csv_file.flush()
        if self._progress is not None:
            summary = "  ".join(f"{k.split('/')[-1]} {_fmt(row[k])}" for k in self.summary_keys if k in row)
            self._progress.update(self._task, completed=min(step, self.total_env_steps), summary=summary)
        if self.plot_interval_s is not None and time.monotonic() - self._last_plot >= self.plot_interval_s:
            self.plot()

    # PNG -----------------------------------------------------------------

    def plot(self) -> None:
        """Draws every plotted metric against env steps into the PNG (atomically).

        Never fails the run: a missing matplotlib (the GPU machine) or a failed redraw
        stops the redraws, and `plot_rows` can draw the PNG from the CSV later.
        """
        if not self.rows or not self.plot_ok:
            return
        keys = self.plot_keys or [c for c in (self.columns or []) if c != "step"]
        try:
            self.plot_ok = plot_rows(self.rows, keys, self.plot_path)
        except Exception as err:  # a plotting failure must never cost a training run
            print(f"warning: could not draw {self.plot_path}: {err}", flush=True)
            self.plot_ok = False
        self._last_plot = time.monotonic()

    def close(self) -> None:
        """Final plot; closes the CSV and stops the bar."""
        self.plot()
        if self._csv_file is not None:
            self._csv_file.close()
            self._csv_file = None
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def __enter__(self) -> TrainingLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_progress_fn(run_dir: str | os.PathLike, total_env_steps: int, **kwargs) -> TrainingLogger:
    """The CLI's `progress_fn`: a `TrainingLogger` (call `.close()` or use it as a context manager)."""
    return TrainingLogger(run_dir, total_env_steps, **kwargs)


def read_csv_rows(path: str | os.PathLike) -> list[dict[str, float]]:
    """The numeric rows of a progress CSV (empty cells left out); a non-numeric cell names its row."""
    rows = []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        for raw in reader:
            try:
                rows.append({k: float(v) for k, v in raw.items() if v not in ("", None)})
            except ValueError as err:
                raise ValueError(f"{path}: row {reader.line_num} is not numeric ({err})") from err
    return rows


def plot_rows(rows: Sequence[dict[str, float]], keys: Sequence[str], path: str | os.PathLike) -> bool:
    """One panel per key of `rows` (dicts with a "step") against env steps, into a PNG (atomically).

    Keys no row has are skipped; NaN points are dropped; `eval/*` keys (a few
    points) get markers. Returns False, writing nothing, when matplotlib is not
    installed (the GPU machine has none: redraw on the CPU from the CSV).
    """
    return plot_runs({"": rows}, keys, path)


def plot_runs(runs: Mapping[str, Sequence[dict[str, float]]], keys: Sequence[str], path: str | os.PathLike) -> bool:
    """`plot_rows` for several runs (label -> rows), one line per run in each panel and a legend when labelled."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from PIL import Image
    except ImportError:
        return False

    keys = [k for k in keys if any(k in r for rows in runs.values() for r in rows)]
    if not keys:
        return True
    ncols = min(4, len(keys))
    nrows = math.ceil(len(keys) / ncols)
    width, height = 4.0 * ncols, 2.5 * nrows  # inches
    fig = Figure(figsize=(width, height), dpi=90)
    canvas = FigureCanvasAgg(fig)
    # Fixed margins (inches) and at most ~4 ticks an axis instead of the constrained layout: a residual run's
    # 26 panels, drawn as each run ends, 8.5 -> 1.9 CPU s (its layout solver ~5 s, the tick labels most of the
    # rest; docs/benchmarks.md, "Issue 31, seventh pass").
    fig.subplots_adjust(
        left=0.65 / width, right=1 - 0.15 / width, bottom=0.5 / height, top=1 - 0.3 / height, wspace=0.3, hspace=0.6
    )
    for i, key in enumerate(keys):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        marker = "o" if key.startswith("eval/") else None
        for label, rows in runs.items():
            pts = [(r["step"], r[key]) for r in rows if "step" in r and key in r and r[key] == r[key]]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1.2, marker=marker, ms=3, label=label or None)
        ax.set_title(key, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.locator_params(nbins=4)
        ax.grid(alpha=0.3)
        if i == 0 and any(runs):
            ax.legend(fontsize=7)
    fig.supxlabel("env steps", fontsize=9)
    canvas.draw()
    # Stored with a 256-colour palette: line plots lose nothing visible, and the file is a third (a G1 residual's
    # 43 panels 566 -> 212 KB). Shipped curves travel with every GPU call, whose tree is capped at 64 MiB.
    image = Image.fromarray(np.asarray(canvas.buffer_rgba())).convert("RGB").quantize(colors=256)
    with atomic_path(path, suffix=".png") as tmp:
        image.save(tmp, format="PNG", optimize=True)
    return True
