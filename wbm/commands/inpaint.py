"""`wbm train inpaint` and `wbm eval plan` (only stdlib/tyro at import; torch inside `run`)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from wbm.inpaint.config import train_config
from wbm.terminal import console as make_console, progress as make_progress, rich_available


@dataclasses.dataclass(frozen=True)
class TrainInpaint:
    """Train the masked-token inpainting planner (stage 1 tokenizer, stage 2 root + pose modules); resumable."""

    motions: pathlib.Path = pathlib.Path("data/motions")
    """Motion library (a folder of motion.npz / G1 CSV clips); its held-out split is never trained on."""
    out: pathlib.Path = pathlib.Path("runs/inpaint")
    """Run folder: checkpoint (config.json + model.safetensors), train_state.*, log.csv, losses.png."""
    preset: Literal["cpu", "gpu"] = "cpu"
    """Model size and schedule preset (`wbm.inpaint.config.train_config`)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device (cuda trains with bfloat16 autocast)."""
    tokenizer_steps: int | None = None
    """Stage 1 steps (default: the preset's)."""
    pose_steps: int | None = None
    """Stage 2 steps (default: the preset's)."""
    batch_size: int | None = None
    """Windows per step (default: the preset's)."""
    max_minutes: float | None = None
    """Wall-clock budget for both stages; each stage stops at its share and the run checkpoints (default: the preset's)."""
    seed: int = 0
    """Seed of initialization and sampling."""
    threads: int = 1
    """CPU threads for torch (on a shared CPU, more threads than free cores make torch many times slower)."""
    resume: bool = True
    """Continue from the run folder's last training state when there is one."""
    ship: pathlib.Path | None = None
    """Also write the final model as float16 to this folder (e.g. data/checkpoints/inpaint)."""

    def run(self) -> None:
        import time

        import torch

        from wbm.inpaint.model import save_inpaint_model
        from wbm.inpaint.train import CsvLog, plot_losses, train_inpaint

        columns: tuple = ()
        if rich_available():  # the GPU image has no rich: the run then logs to log.csv and prints the summary only
            from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

            columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                       TextColumn("{task.fields[info]}"), TimeElapsedColumn())

        torch.set_num_threads(self.threads)
        overrides = {
            k: v
            for k, v in {
                "tokenizer_steps": self.tokenizer_steps,
                "pose_steps": self.pose_steps,
                "batch_size": self.batch_size,
                "max_minutes": self.max_minutes,
            }.items()
            if v is not None
        }
        cfg = train_config(self.preset, seed=self.seed, **overrides)
        console = make_console()
        if not self.resume and (self.out / "log.csv").is_file():
            (self.out / "log.csv").unlink()  # a fresh run starts a fresh log
        log = CsvLog(self.out / "log.csv")
        last_plot = [0.0]
        t0 = time.monotonic()
        with make_progress(console, *columns) as progress:
            tasks = {
                "tokenizer": progress.add_task("stage 1 tokenizer", total=cfg.tokenizer_steps, info=""),
                "pose": progress.add_task("stage 2 root+pose", total=cfg.pose_steps, info=""),
            }

            def on_progress(stage: str, step: int, total: int, metrics: dict[str, float]) -> None:
                keys = ("recon", "ee_pos_m", "code_usage") if stage == "tokenizer" else ("pose_ce", "pose_acc", "root_l1", "duration_acc")
                progress.update(tasks[stage], completed=step, info="  ".join(f"{k} {metrics[k]:.4g}" for k in keys))
                log.append(stage, step, metrics)
                if time.monotonic() - last_plot[0] > 30.0:
                    plot_losses(log.path, self.out / "losses.png")
                    last_plot[0] = time.monotonic()

            model = train_inpaint(self.motions, self.out, cfg, device=self.device, progress_fn=on_progress, resume=self.resume)
        if log.rows:
            plot_losses(log.path, self.out / "losses.png")
        n = model.num_parameters()
        console.print(
            f"[green]trained in {time.monotonic() - t0:.0f} s: {self.out} ({n['total'] / 1e6:.2f} M parameters: "
            f"tokenizer {n['tokenizer'] / 1e6:.2f} M, root {n['root'] / 1e6:.2f} M, pose {n['pose'] / 1e6:.2f} M)[/green]"
        )
        if self.ship is not None:
            import json

            info = json.loads((self.out / "config.json").read_text()).get("info", {})
            save_inpaint_model(self.ship, model.cpu(), info=info, dtype=torch.float16)
            console.print(f"[green]shipped float16 model to {self.ship}[/green]")


# The columns `wbm eval plan` shows on a terminal without --wide (keys of `wbm.inpaint.evaluate.ResultTable`): the
# accuracy table's 12 columns and the probes' 14 are 150-200 characters of markdown, which a 120-column terminal
# wrapped mid-cell; these fit 120 with every cell whole (tests/cli/test_cli_output.py).
TERMINAL_COLUMNS = (
    "planner", "wrist_pos_err_mean_m", "wrist_pos_err_max_m", "wrist_rot_err_mean_rad", "mpjpe_root_rel_m",
    "joint_err_arms_rad", "foot_slide_mean_cm_per_frame", "ground_penetration_max_m", "com_outside_frac",
    "joint_vel_violations", "joint_jerk_mean_abs_rad_s3", "speed",
)
TERMINAL_PROBE_COLUMNS = (  # probes have no reference motion: no MPJPE
    "probe", "planner", "wrist_pos_err_mean_m", "wrist_pos_err_max_m", "ik_reached_frames", "wrist_rot_err_mean_rad",
    "joint_jerk_mean_abs_rad_s3", "foot_slide_mean_cm_per_frame", "speed",
)
NAME_KEYS = ("planner", "probe")


def print_result_tables(tables, console, wide: bool = False) -> None:
    """`wbm eval plan`'s tables (`ResultTable`s): on a terminal rich tables of `TERMINAL_COLUMNS` /
    `TERMINAL_PROBE_COLUMNS` (every column with `wide`), fitted to the terminal's width: numbers are never
    broken, names and headers wrap at spaces (a word too long for its column folds); elsewhere whole markdown lines with every column, as
    the results file."""
    if not console.is_terminal:
        console.print("\n\n".join(t.markdown() for t in tables), markup=False, highlight=False)
        return
    from rich.table import Table

    for t in tables:
        shown = t if wide else t.select(TERMINAL_PROBE_COLUMNS if t.keys[0] == "probe" else TERMINAL_COLUMNS)
        if t.title:  # wrapped at words (wbm's consoles leave long lines to the terminal, which cuts them anywhere)
            console.print(t.title, markup=False, highlight=False, soft_wrap=False)
        table = Table(highlight=False)
        for i, (key, title) in enumerate(zip(shown.keys, shown.header)):
            # A number keeps its whole width and a name its longest word (rich would fold them to fit).
            cells = [row[i].split() if key in NAME_KEYS else [row[i]] for row in shown.rows]
            widest = max((len(word) for words in cells for word in words), default=1)
            table.add_column(title, justify="left" if key in NAME_KEYS else "right", overflow="fold", min_width=widest)
        for row in shown.rows:
            table.add_row(*row)
        console.print(table, markup=False)
    if not wide:
        console.print("[dim]main columns only: --wide shows every one (the results file has them all)[/dim]")


@dataclasses.dataclass(frozen=True)
class EvalPlan:
    """Compare planners (inpaint vs ik) on motion clips: the shipped library's held-out clips, or your own
    (`--motions`); writes markdown tables (accuracy, motion quality, planning speed)."""

    motions: tuple[pathlib.Path, ...] = ()
    """Motion files and folders (motion.npz, LAFAN1 / BONES-SEED G1 CSVs), every clip evaluated (default: the held-out clips of data/motions, the split training never sees)."""
    held_out: bool = False
    """With --motions: evaluate only their held-out split (`held_out_fraction`)."""
    planners: tuple[Literal["inpaint", "ik"], ...] = ("inpaint", "ik")
    """Planners to compare."""
    checkpoint: pathlib.Path = pathlib.Path("data/checkpoints/inpaint")
    """Inpainting checkpoint folder."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device of the inpainting planner."""
    out: pathlib.Path = pathlib.Path("runs/eval_plan/results.md")
    """Markdown tables (a .json with the raw numbers, per window too, is written beside it)."""
    max_clips: int | None = None
    """Evaluate only the first N clips."""
    window_s: float = 10.0
    """Seconds per evaluation window; each window is planned in its own robot frame (the shipped clips fit one)."""
    keyframe_every: int = 10
    """Also evaluate inpainting with only every k-th frame known (0 or 1: skip)."""
    held_out_fraction: float = 0.1
    """Must match training's (`wbm train inpaint` uses 0.1)."""
    probes: tuple[Literal["tpose", "overhead", "side_reach", "walk_curve", "turn_spot"], ...] = ("tpose", "overhead", "side_reach")
    """Out-of-workspace wrist target probes (`wbm.motion.probes`) scored beside the clips, a row per probe and
    planner (`--probes` with no name: none); `walk_curve` and `turn_spot` travel (the plans walk)."""
    threads: int = 1
    """CPU threads for torch (on a shared CPU, more threads than free cores make torch many times slower)."""
    wide: bool = False
    """On a terminal, print every column of the tables (default: the main ones, which fit 120 columns); piped
    output and the results file always have every column."""

    def run(self) -> None:
        import torch

        from wbm.inpaint.evaluate import (
            DEFAULT_MOTIONS,
            EVAL_FPS,
            describe,
            evaluate_planners,
            evaluate_probes,
            result_tables,
            write_results,
        )
        from wbm.fileio import check_output_file

        check_output_file(self.out, (".md",))  # before the evaluation (its .json goes beside it)
        torch.set_num_threads(self.threads)
        console = make_console()
        with make_progress(console) as progress:
            tasks: dict[str, int] = {}

            def on_progress(name: str, k: int, n: int) -> None:
                if name not in tasks:
                    tasks[name] = progress.add_task(name, total=n)
                progress.update(tasks[name], completed=k)

            results, windows = evaluate_planners(
                list(self.motions) or None, self.planners, self.checkpoint, self.device, self.held_out_fraction,
                self.max_clips, self.keyframe_every, on_progress, held_out=self.held_out,
                window_frames=max(1, round(self.window_s * EVAL_FPS)),
            )
            probe_results = None
            if self.probes:
                probe_results = evaluate_probes(self.probes, self.planners, self.checkpoint, self.device,
                                                lambda name, k, n: on_progress(f"probes: {name}", k, n))
        if self.motions:
            given = ", ".join(f"`{m}`" for m in self.motions)
            source = f"{'Held-out clips' if self.held_out else 'Clips'} of {given}"
        else:
            source = f"Held-out clips of `{DEFAULT_MOTIONS}`"
        header = describe(results, windows, str(self.checkpoint), source)
        write_results(self.out, results, windows, self.device, header, probe_results)
        print_result_tables(result_tables(results, self.device, probe_results), console, wide=self.wide)
        console.print(f"[green]wrote {self.out} and {self.out.with_suffix('.json')}[/green]")
