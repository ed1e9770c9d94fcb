"""The tracker trained in GPU installments: the committed training state and the per-installment results table.

GPU time comes in calls of at most 10 minutes (`tools/device/tracker_installment.sh`). Each call resumes from
the training state committed in the repository and hands back the run folder as one tar; here the tar becomes

    data/training/tracker/          the state the next installment resumes from: run.json, progress.csv.gz and
                                    the newest checkpoint (policy, optimizer, normalizer, sampling curriculum,
                                    PRNG key, counters; never the env batch)
    data/checkpoints/tracker/       the shippable policy (`export_tracker`), read by `TrackerPolicy.load`

and `docs/results.md` gains one row per installment (`append_installment_row`) between the markers
`INSTALLMENTS_BEGIN` / `INSTALLMENTS_END`: date, GPU, env steps and GPU-minutes so far, and the held-out
evaluation in MuJoCo C.
"""

from __future__ import annotations

import csv
import dataclasses
import filecmp
import gzip
import io
import os
import pathlib
import shutil
import tarfile
import tempfile

from wbm.errors import WbmError
from wbm.fileio import atomic_write_text
from wbm.rl.checkpoint import POLICY_FILE, RUN_CHECKPOINTS, STATE_FILE, latest_checkpoint, omit_policy_tensors_from_state
from wbm.rl.progress import read_csv_rows

STATE_DIR = pathlib.Path("data/training/tracker")
SHIP_DIR = pathlib.Path("data/checkpoints/tracker")
INSTALLMENTS_BEGIN = "<!-- tracker installments: rows appended by wbm.tracker.installments -->"
INSTALLMENTS_END = "<!-- end of tracker installments -->"
TABLE_HEADER = (
    "| installment | date | GPU | env steps so far | GPU-minutes so far | held-out clips | success | "
    "MPJPE local (mm) | MPJPE global (mm) | wrists global (mm) |\n|---|---|---|---|---|---|---|---|---|---|"
)
RUN_FILES = ("run.json", "progress.csv")
STATE_PROGRESS = "progress.csv.gz"
"""The state keeps the run's progress.csv gzipped, its numbers at `PROGRESS_DIGITS` significant digits: it travels
with every GPU call, whose whole tree must stay under 64 MiB, and written as the run writes it (17 digits) it grew
~0.35 kB per iteration gzipped (1.36 MB at iteration 3,922; 0.60 MB at 6 digits). At iteration 11,077 (2026-12-25,
the tree 63.1 MiB with the carried wheels) 6 digits were 1.84 MB and 4 are 1.23 MB: the curves need no more, times
keep 0.1 s below 1,000 s, and integers stay exact. `tracker_installment.sh` unzips it into the run it resumes."""
PROGRESS_DIGITS = 4
"""Significant digits of the state's progress numbers (integers, e.g. steps and counts, are kept exact)."""


class InstallmentError(WbmError, ValueError):
    """A device run's files are not what an installment hands back."""


@dataclasses.dataclass(frozen=True)
class Progress:
    """What a run's progress.csv says about the training so far."""

    iterations: int
    env_steps: int
    train_minutes: float
    """Sum over installments of each one's wall-clock training time (its compile included)."""
    installments: int


def read_progress(csv_path: str | os.PathLike, steps_per_iteration: int) -> Progress:
    """Counters of a progress CSV written across resumes (`time/elapsed_s` restarts at each installment)."""
    rows = read_csv_rows(csv_path)
    if not rows:
        raise InstallmentError(f"{csv_path}: no progress rows")
    minutes, segments, last = 0.0, 1, 0.0
    for r in rows:
        t = float(r.get("time/elapsed_s", 0.0))
        if t < last:  # a resumed installment starts its clock again
            minutes += last / 60.0
            segments += 1
        last = t
    minutes += last / 60.0
    it = int(rows[-1]["iteration"])
    return Progress(iterations=it, env_steps=it * steps_per_iteration, train_minutes=minutes, installments=segments)


def unpack_run(tar_path: str | os.PathLike, run_dir: str | os.PathLike) -> pathlib.Path:
    """Replace `run_dir` with the run folder (`tracker/` inside the tar) that a device installment handed back."""
    tar_path, run_dir = pathlib.Path(tar_path), pathlib.Path(run_dir)
    with tempfile.TemporaryDirectory(dir=run_dir.parent if run_dir.parent.exists() else None) as tmp:
        with tarfile.open(tar_path) as tar:
            tar.extractall(tmp, filter="data")
        src = pathlib.Path(tmp) / "tracker"
        if not (src / RUN_CHECKPOINTS).is_dir() or any(not (src / f).is_file() for f in RUN_FILES):
            raise InstallmentError(f"{tar_path}: expected tracker/{{{', '.join(RUN_FILES)}, {RUN_CHECKPOINTS}/}} inside")
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(src), run_dir)
    return run_dir


def compact_progress_csv(text: str, digits: int = PROGRESS_DIGITS) -> str:
    """A progress CSV's text with each number at `digits` significant digits and integral numbers exact (so
    steps, iterations and counts read back unchanged); header, empty cells and row order kept."""
    rows = list(csv.reader(io.StringIO(text)))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(rows[0] if rows else [])

    def cell(v: str) -> str:
        if v == "":
            return v
        x = float(v)
        return str(int(x)) if x.is_integer() and abs(x) < 2**53 else f"{x:.{digits}g}"

    writer.writerows([cell(v) for v in row] for row in rows[1:])
    return out.getvalue()


def save_training_state(
    run_dir: str | os.PathLike, state_dir: str | os.PathLike = STATE_DIR, shipped_policy: str | os.PathLike | None = None
) -> pathlib.Path:
    """Copy what the next installment resumes from into `state_dir` (replaced whole, via a temp folder).

    The run's progress.csv is kept gzipped and compacted (`STATE_PROGRESS`, `compact_progress_csv`). Refuses a
    checkpoint that holds the env batch (hundreds of MB; the installments save without it). The state file leaves
    out the params and normalizer its policy file holds (`omit_policy_tensors_from_state`: 8.3 -> 5.6 MB at
    iteration 3,922), which a resume reads from there.
    `shipped_policy`: the shipped tracker's `policy.safetensors`; when it is byte for byte the checkpoint's, the
    state's policy file is a relative link to it (2.8 MB less in the tree, which a GPU call carries whole under
    64 MiB; `tracker_installment.sh` copies the state dereferenced).
    """
    run_dir, state_dir = pathlib.Path(run_dir), pathlib.Path(state_dir)
    ckpt = latest_checkpoint(run_dir / RUN_CHECKPOINTS)
    if ckpt is None:
        raise InstallmentError(f"{run_dir / RUN_CHECKPOINTS}: no checkpoint to keep")
    from safetensors import safe_open

    with safe_open(str(ckpt / STATE_FILE), "numpy") as f:
        if any(k.startswith("envs/") for k in f.keys()):
            raise InstallmentError(f"{ckpt}: holds the env batch; train with --train.no-save-env-state")
    state_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(dir=state_dir.parent, prefix=f".{state_dir.name}_"))
    shutil.copyfile(run_dir / "run.json", tmp / "run.json")
    compact = compact_progress_csv((run_dir / "progress.csv").read_text())
    with gzip.GzipFile(tmp / STATE_PROGRESS, "wb", 9, mtime=0) as dst:
        dst.write(compact.encode())  # mtime 0: the same progress gives the same bytes (no spurious git change)
    kept = shutil.copytree(ckpt, tmp / RUN_CHECKPOINTS / ckpt.name)
    if (kept / POLICY_FILE).is_file():
        omit_policy_tensors_from_state(kept)
    if shipped_policy is not None and filecmp.cmp(ckpt / POLICY_FILE, shipped_policy, shallow=False):
        (kept / POLICY_FILE).unlink()
        (kept / POLICY_FILE).symlink_to(os.path.relpath(pathlib.Path(shipped_policy).resolve(), (state_dir / RUN_CHECKPOINTS / ckpt.name).resolve()))
    old = state_dir.with_name(f".{state_dir.name}_old")
    if state_dir.exists():
        state_dir.rename(old)
    tmp.rename(state_dir)
    shutil.rmtree(old, ignore_errors=True)
    return state_dir


def installment_row(number: int, date: str, gpu: str, progress: Progress, summary: dict | None) -> str:
    """One markdown row; `summary` is `wbm.tracker.evaluate.summarize` of the MuJoCo C evaluation (None: not run)."""
    if summary:
        ev = (f"{summary['clips']} | {summary['success_rate']:.3f} | {summary['mpjpe_local_mm']:.1f} | "
              f"{summary['mpjpe_global_mm']:.1f} | {summary['wrist_err_global_mm']:.1f}")
    else:
        ev = "– | – | – | – | –"
    return f"| {number} | {date} | {gpu} | {progress.env_steps:,} | {progress.train_minutes:.1f} | {ev} |"


def append_installment_row(results_md: str | os.PathLike, row: str) -> int:
    """Add `row` to the installments table of `results_md` (created under the markers when missing).

    Returns the row's installment number as the table counts it (rows before it + 1).
    """
    path = pathlib.Path(results_md)
    text = path.read_text() if path.is_file() else ""
    if INSTALLMENTS_BEGIN not in text:
        text = text.rstrip("\n") + f"\n\n{INSTALLMENTS_BEGIN}\n{TABLE_HEADER}\n{INSTALLMENTS_END}\n"
    head, rest = text.split(INSTALLMENTS_BEGIN, 1)
    if INSTALLMENTS_END not in rest:
        raise InstallmentError(f"{path}: '{INSTALLMENTS_BEGIN}' without '{INSTALLMENTS_END}'")
    table, tail = rest.split(INSTALLMENTS_END, 1)
    lines = [line for line in table.strip("\n").splitlines() if line.strip()]
    lines.append(row)
    atomic_write_text(path, f"{head}{INSTALLMENTS_BEGIN}\n" + "\n".join(lines) + f"\n{INSTALLMENTS_END}{tail}")
    return len(lines) - 2


def installments_so_far(results_md: str | os.PathLike) -> int:
    """Rows in the installments table (0 when there is none)."""
    path = pathlib.Path(results_md)
    text = path.read_text() if path.is_file() else ""
    if INSTALLMENTS_BEGIN not in text:
        return 0
    table = text.split(INSTALLMENTS_BEGIN, 1)[1].split(INSTALLMENTS_END, 1)[0]
    return max(0, len([line for line in table.splitlines() if line.startswith("|")]) - 2)
