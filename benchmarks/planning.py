"""Planner throughput on this machine: frames per second of whole-body G1 planning.

    python benchmarks/planning.py                      # every planner, 1 process and 2 processes
    python benchmarks/planning.py --clips 28 --workers 2

The workload is the synthetic wrist-target programs of `wbm.motion.synth`
(one clip per program, cycling), at 30 fps. "one clip" solves the clips one
after another in this process (after one warm-up clip) and reports frames/s;
"many clips" spreads `--clips` clips over `--workers` spawned processes (each
warmed up first) and reports total frames over wall time. Accuracy columns come
from each planner's own per-frame wrist errors.

A planner is one entry of `PLANNERS`: a name mapped to a factory that returns
`plan(program) -> (num_frames, max_pos_err_m, max_rot_err_rad)`. The inpainting
planner (`inpaint`, on `--device cpu|cuda`) is measured one clip at a time and,
in a second table, as the latency of one 2-second chunk at batch 1 and the
throughput of batches of chunks (`--batch-sizes`) in one call.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Callable

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.report import append_table

PlanFn = Callable[[object], tuple[int, float, float]]


def ik_planner() -> PlanFn:
    from wbm.motion.ik import WholeBodyIK, ik_config

    ik = WholeBodyIK(ik_config(on_unreachable="report"))

    def plan(prog) -> tuple[int, float, float]:
        res = ik.plan(prog.target_pos, prog.target_quat, prog.fps, hand_joint_pos=prog.hand_joint_pos)
        return prog.target_pos.shape[0], float(res.report.pos_err.max()), float(res.report.rot_err.max())

    return plan


def inpaint_planner(device: str = "cpu") -> PlanFn:
    """The inpainting planner (shipped checkpoint) at batch 1: every wrist known, default settings."""
    from wbm.inpaint.planner import InpaintPlanner

    planner = InpaintPlanner.load(device=device)

    def plan(prog) -> tuple[int, float, float]:
        motion = planner.plan_batch(prog.target_pos[None], prog.target_quat[None], None, prog.hand_joint_pos[None])[0]
        pos_err, rot_err = planner.wrist_errors(motion, prog.target_pos, prog.target_quat)
        return prog.target_pos.shape[0], float(pos_err.max()), float(rot_err.max())

    return plan


PLANNERS: dict[str, Callable[[], PlanFn]] = {"ik": ik_planner, "inpaint": inpaint_planner}
BATCHED_ONLY = ("inpaint",)  # planners measured batched in one process instead of over worker processes


def bench_inpaint_batched(device: str, batch_sizes: list[int], seed: int, repeats: int = 5) -> list[list]:
    """Latency of one 2-second chunk (64 frames, one chunk of the model) and throughput of
    batches of such chunks in one `plan_batch` call; median wall time of `repeats` calls."""
    from wbm.inpaint.planner import InpaintPlanner, planner_config

    rows = []
    for refine in ("wholebody", "none"):
        planner = InpaintPlanner.load(device=device, config=planner_config(refine=refine))
        prog = program(1, seed)  # a lift: both wrists moving
        T = 4 * planner.config.chunk_tokens
        idx = np.minimum(np.arange(T), prog.target_pos.shape[0] - 1)
        pos, quat = prog.target_pos[idx], prog.target_quat[idx]
        for n in batch_sizes:
            wp, wq = np.broadcast_to(pos, (n, *pos.shape)).copy(), np.broadcast_to(quat, (n, *quat.shape)).copy()
            planner.plan_batch(wp, wq)  # warm-up (allocations, cuDNN/cuBLAS plans)
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                planner.plan_batch(wp, wq)  # ends with a device-to-host copy: synchronized
                times.append(time.perf_counter() - start)
            wall = float(np.median(times))
            label = "inpaint (hybrid: whole-body refinement)" if refine == "wholebody" else "inpaint (raw, no refinement)"
            rows.append([label, device, n, T, 1e3 * wall, n * T / wall])
    return rows


def program(index: int, seed: int):
    """Clip `index` of the workload (programs cycle)."""
    from wbm.motion.synth import PROGRAMS, make_program

    return make_program(PROGRAMS[index % len(PROGRAMS)], np.random.default_rng([seed, index]))


def programs(num_clips: int, seed: int):
    return [program(i, seed) for i in range(num_clips)]


_WORKER_PLAN: PlanFn | None = None


def _worker_init(planner: str) -> None:
    global _WORKER_PLAN
    _WORKER_PLAN = PLANNERS[planner]()


def _worker_run(prog) -> tuple[int, float, float]:
    return _WORKER_PLAN(prog)


def _worker_warm(_: int) -> int:
    time.sleep(0.2)  # keep one warm-up per worker
    return _WORKER_PLAN(program(0, 999))[0]


def bench_one_process(planner: str, num_clips: int, seed: int, factory: Callable[[], PlanFn] | None = None) -> dict:
    plan = (factory or PLANNERS[planner])()
    plan(program(0, 999))  # warm-up
    progs = programs(num_clips, seed)
    start = time.perf_counter()
    results = [plan(p) for p in progs]
    wall = time.perf_counter() - start
    return _row(results, wall, 1)


def bench_processes(planner: str, num_clips: int, seed: int, workers: int) -> dict:
    progs = programs(num_clips, seed)  # drawn here: only solving is timed
    ctx = multiprocessing.get_context("spawn")  # placo and JAX are not fork-safe
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=(planner,)) as pool:
        list(pool.map(_worker_warm, range(workers)))
        start = time.perf_counter()
        results = list(pool.map(_worker_run, progs))
        wall = time.perf_counter() - start
    return _row(results, wall, workers)


def _row(results, wall: float, workers: int) -> dict:
    frames = sum(r[0] for r in results)
    return {
        "clips": len(results),
        "frames": frames,
        "wall_s": wall,
        "frames_per_s": frames / wall,
        "ms_per_frame": 1e3 * wall / frames * workers,  # per-process cost
        "pos_err_max_mm": 1e3 * max(r[1] for r in results),
        "rot_err_max_deg": math.degrees(max(r[2] for r in results)),
        "workers": workers,
    }


def library_note() -> str:
    index = Path(__file__).resolve().parents[1] / "data" / "motions" / "index.json"
    if not index.is_file():
        return ""
    idx = json.loads(index.read_text())
    size = sum(p.stat().st_size for p in index.parent.glob("*.npz"))
    return (
        f"Shipped library `data/motions` (`wbm data motions --num-clips {idx['num_clips']} --seed {idx['config']['seed']} "
        f"--workers {idx['workers']}`): {idx['num_clips']} clips, {idx['num_frames']} frames at {idx['fps']:g} fps, "
        f"{size / 1e6:.1f} MB, generated in {idx['generation_seconds']:.0f} s."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=list(PLANNERS))
    ap.add_argument("--clips", type=int, default=14, help="clips per measurement (programs cycle)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--notes", default="", help="extra text under the table (e.g. the machine's load)")
    ap.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md (default: print only)")
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="torch device of the inpainting planner")
    ap.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 128], help="inpainting: chunks per plan_batch call")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads of the inpainting planner")
    args = ap.parse_args()
    if "inpaint" in args.planners:
        import torch

        torch.set_num_threads(args.threads)  # on a shared CPU more threads than free cores slow torch down many times

    rows = []
    for planner in args.planners:
        if planner in BATCHED_ONLY:
            plan_fn = lambda: PLANNERS[planner](args.device)  # noqa: E731
            modes = [(f"one clip at a time, 1 process, {args.device}", bench_one_process(planner, args.clips, args.seed, plan_fn))]
        else:
            modes = [
                ("one clip at a time, 1 process", bench_one_process(planner, args.clips, args.seed)),
                (f"many clips, {args.workers} processes", bench_processes(planner, args.clips, args.seed, args.workers)),
            ]
        for label, r in modes:
            rows.append([planner, label, r["clips"], r["frames"], r["wall_s"], r["frames_per_s"], r["ms_per_frame"], r["pos_err_max_mm"], r["rot_err_max_deg"]])
    notes = (
        "Workload: `wbm.motion.synth` programs (reach, lift, carry, squat_reach, torso_turn, wave, handover; "
        "2-8 s at 30 fps), default `ik_config()` (4 QP iterations per frame, self-collisions on). "
        "frames/s = frames / wall time of the whole batch; ms/frame = per-process cost. "
        "The CPU is shared with other jobs: numbers are lower bounds. " + library_note() + " " + args.notes
    )
    append_table(
        "Planning: whole-body G1 planners, frames per second",
        ["planner", "mode", "clips", "frames", "wall s", "frames/s", "ms/frame/process", "max wrist err mm", "max wrist err deg"],
        rows,
        notes=notes,
        record=args.record,
    )
    if "inpaint" in args.planners:
        append_table(
            "Planning: inpainting planner, chunk latency and batched throughput",
            ["planner", "device", "batch (chunks)", "frames per chunk", "ms per call", "frames/s"],
            bench_inpaint_batched(args.device, args.batch_sizes, args.seed),
            notes=(
                "One call = `InpaintPlanner.plan_batch` on `batch` sequences of one 64-frame chunk (2.1 s at 30 fps): "
                "root module, pose module (1 decoding step, argmax), tokenizer decoder, post-processing "
                "(feet, and the whole-body placo refinement unless 'raw'; the refinement runs per sequence on the CPU); "
                "batch 1 ms per call is the latency of a 2-second chunk. "
                f"Median of 5 calls after a warm-up; torch CPU threads: {args.threads}. Anchor: MotionBricks reports 15,000 frames/s and ~2 ms latency on an "
                "RTX 5090. " + args.notes
            ),
            record=args.record,
        )


if __name__ == "__main__":
    main()
