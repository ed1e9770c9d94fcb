"""`wbm train tracker` and `wbm eval tracker` (only stdlib/tyro and light configs at import)."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Literal

import tyro

from wbm.rl.config import PPOConfig
from wbm.rl.flashsac_config import FlashSACConfig
from wbm.tracker.config import (
    TrackerConfig,
    TrackerEnvConfig,
    TrainOptions,
    tracker_flashsac_config,
    tracker_ppo_config,
)

DEFAULT_MOTIONS = pathlib.Path("data/motions")


@dataclasses.dataclass(frozen=True)
class TrainTracker:
    """Train the G1 whole-body tracker with PPO (default) or FlashSAC in MJX (resumable; rerun the same command).

    Prints env steps/s from the first iterations; writes <out>/progress.csv, <out>/curves.png
    (when matplotlib is installed) and checkpoints under <out>/checkpoints.
    """

    motions: tuple[pathlib.Path, ...] = (DEFAULT_MOTIONS,)
    """Motion library folders (and motion files), mixed into one library: e.g. `data/motions runs/my_clips`
    for the shipped library and clips from `wbm data import-motion`. Their held-out split
    (`--env.held-out-fraction`, by clip name) is never trained on."""
    out: pathlib.Path = pathlib.Path("runs/tracker")
    """Run folder."""
    max_minutes: float | None = None
    """Wall-clock budget of this call (compile included); stops with a checkpoint in time."""
    resume: bool = True
    """Continue from the newest checkpoint in <out> (the task config and library must match)."""
    ship: pathlib.Path | None = None
    """After training, export the newest policy here (e.g. data/checkpoints/tracker)."""
    plot_only: bool = False
    """Do not train: redraw <out>/curves.png from <out>/progress.csv (and export with --ship)."""
    progress_bar: bool = True
    """Show the rich progress bar on a terminal (never when the output is piped; the periodic log lines print either way)."""
    jax_cache: pathlib.Path | None = pathlib.Path(".cache/jax")
    """Persistent XLA compilation cache: a rerun on the same machine skips the compile; None: off."""
    env: TrackerEnvConfig = dataclasses.field(default_factory=TrackerEnvConfig)
    """The tracking task."""
    algo: Literal["ppo", "flashsac"] = "ppo"
    """Learner: PPO (BeyondMimic, the tracker's default) or FlashSAC (the release's G1 recipe)."""
    ppo: PPOConfig = dataclasses.field(default_factory=tracker_ppo_config)
    """PPO (`--ppo.num-envs` sets the batch; the run length is `--train.iterations`, not `--ppo.num-iterations`)."""
    flashsac: FlashSACConfig = dataclasses.field(default_factory=tracker_flashsac_config)
    """FlashSAC (`--flashsac.num-envs` sets the batch), used with `--algo flashsac`."""
    train: TrainOptions = dataclasses.field(default_factory=TrainOptions)
    """Iterations (the one length setting of a tracker run), seed and checkpoints."""

    def run(self) -> None:
        from wbm.tracker.train import (
            CHECKPOINTS,
            enable_compile_cache,
            export_tracker,
            hoist_closed_over_constants,
            replot,
            train_tracker,
        )

        if self.plot_only:
            drawn = replot(self.out)
            print(f"{self.out / 'curves.png'}: {'redrawn' if drawn else 'not drawn (matplotlib missing or empty CSV)'}")
        else:
            if self.ppo.num_iterations != tracker_ppo_config().num_iterations:
                from wbm.errors import UsageError

                raise UsageError(
                    f"--ppo.num-iterations {self.ppo.num_iterations}: a tracker run's length is --train.iterations "
                    f"({self.train.iterations}); leave --ppo.num-iterations out"
                )
            cfg = TrackerConfig(env=self.env, ppo=self.ppo, train=self.train, algo=self.algo, flashsac=self.flashsac)
            enable_compile_cache(self.jax_cache)
            hoist_closed_over_constants()
            bar = self.progress_bar and sys.stdout.isatty()
            created, fresh = not self.out.exists(), not (self.out / CHECKPOINTS).exists()
            run_interruptibly(
                lambda: train_tracker(self.motions, self.out, cfg, max_minutes=self.max_minutes, resume=self.resume, progress_bar=bar),
                lambda: _after_interrupt(self.out, created, fresh),
            )
        if self.ship is not None:
            path = export_tracker(self.out, self.ship)
            print(f"exported the newest policy to {path}")


def run_interruptibly(work, on_interrupt) -> None:
    """Run `work()` in a thread while the main thread waits for Ctrl-C (or SIGTERM).

    Ctrl-C during an XLA compile used to wait for the compile (minutes) and then crash the interpreter on
    its way out (exit 139, issue 30): the compile runs in C++ threads that nothing can cancel. Here the main
    thread only waits, so the signal lands at once; `on_interrupt()` says what was kept and the process
    ends with status 130 without unwinding those threads (checkpoints are written atomically, so an
    interrupted write leaves the previous one).
    """
    import concurrent.futures
    import os
    import signal
    import threading

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="train")
    future = pool.submit(work)
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler) if threading.current_thread() is threading.main_thread() else None
    try:
        while True:
            try:
                future.result(timeout=0.2)
                break
            except concurrent.futures.TimeoutError:
                continue
    except KeyboardInterrupt:
        message = on_interrupt()
        sys.stdout.flush()
        print(f"wbm train tracker: interrupted{'; ' + message if message else ''}", file=sys.stderr, flush=True)
        os._exit(130)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    pool.shutdown(wait=False)


def _after_interrupt(out: pathlib.Path, created: bool, fresh: bool) -> str:
    """Clean up after Ctrl-C: a run folder this call created and that holds no checkpoint goes (it would
    only hold run.json); otherwise the newest checkpoint stays for a resume."""
    import shutil

    from wbm.tracker.train import CHECKPOINTS, RUN_FILE

    if not (out / CHECKPOINTS).exists():
        if created:
            shutil.rmtree(out, ignore_errors=True)
        elif fresh:
            (out / RUN_FILE).unlink(missing_ok=True)
        return "nothing was written"
    return f"the newest checkpoint under {out / CHECKPOINTS} is kept (rerun the command to resume)"


@dataclasses.dataclass(frozen=True)
class EvalTracker:
    """Evaluate a tracker on motion clips (default: the library's held-out clips) in MJX and/or MuJoCo C:
    results.md, results.json, rollouts."""

    checkpoint: tyro.conf.Positional[pathlib.Path]
    """A checkpoint folder, a run's checkpoints/ folder (its newest), or data/checkpoints/tracker."""
    motions: tuple[pathlib.Path, ...] = ()
    """Motion files (motion.npz, LAFAN1 / BONES-SEED G1 CSV) and folders of them, evaluated whole (see --held-out);
    default: the held-out split of data/motions."""
    held_out: bool = False
    """Evaluate only the held-out split of --motions (the clips training never saw; always so without --motions)."""
    sim: Literal["mjx", "mujoco_c", "both"] = "mujoco_c"
    """Simulator(s). MJX batches `--batch` clips (keep <= 4 on the CPU, where MJX hangs at 16+ G1 envs)."""
    out: pathlib.Path = pathlib.Path("runs/tracker_eval")
    """Output folder (results.md, results.json, rollouts/<sim>/<clip>.npz for `wbm view`)."""
    clips: int | None = None
    """Evaluate only the first N clips."""
    batch: int = 4
    """MJX envs per batch (one compile); on a GPU use the number of held-out clips."""
    seed: int = 0
    """Seed of the resets (evaluation has no noise; kept for reproducibility)."""
    rollouts: bool = True
    """Write a rollout file per clip."""
    probes: tuple[Literal["walk_curve", "turn_spot"], ...] = ()
    """Also evaluate on these travelling probes (`wbm.motion.probes`: `walk_curve` = 10 s at 1 m/s along an S, with
    a start and a stop; `turn_spot` = 180 deg on the spot), each planned first as `wbm plan` plans a hand trajectory
    (the hybrid planner, footsteps; the plans are written to <out>/probes/). Without --motions, only the probes."""
    start_s: tuple[float, ...] = (0.0,)
    """Enter every clip at each of these times (s), the robot placed on that reference frame with its velocities
    (as training's mid-clip resets): e.g. `--start-s 0 2 4`; windows named `<clip>@2s`, starts leaving < 1 s dropped."""
    jax_cache: pathlib.Path | None = pathlib.Path(".cache/jax")
    """Persistent XLA compilation cache; None: off."""

    def run(self) -> None:
        from wbm.fileio import check_output_folder
        from wbm.tracker.evaluate import evaluate_tracker, markdown_table
        from wbm.tracker.train import enable_compile_cache, hoist_closed_over_constants

        if self.probes and self.held_out:
            from wbm.errors import UsageError

            raise UsageError("--held-out would split the probes' plans off too: evaluate the probes without it")
        check_output_folder(self.out)  # before the evaluation, not after it
        enable_compile_cache(self.jax_cache)
        hoist_closed_over_constants()

        sims = ("mjx", "mujoco_c") if self.sim == "both" else (self.sim,)
        motions, held_out = (self.motions, self.held_out) if self.motions or self.probes else (DEFAULT_MOTIONS, True)
        if self.probes:
            motions = (*motions, *plan_travel_probes(self.probes, self.out / "probes"))
        by_sim = evaluate_tracker(
            self.checkpoint, motions, self.out, sims, self.clips, self.batch, self.seed, self.rollouts,
            held_out=held_out, start_s=self.start_s,
        )
        print(markdown_table(by_sim, str(self.checkpoint), held_out).split("\n\n| clip")[0])
        print(f"wrote {self.out / 'results.md'}")


def plan_travel_probes(names, folder: pathlib.Path) -> list[pathlib.Path]:
    """Each travelling probe written as a hand trajectory (`<folder>/<name>.npz`, wrists in the G1 frame, the robot
    at the origin facing +x) and planned by `wbm plan`'s defaults into `<folder>/<name>.plan.npz`; -> the plans."""
    import numpy as np

    from wbm.commands.plan import Plan
    from wbm.motion.hand_traj import PLAN_FPS, HandTrajectory, save_hand_traj_npz
    from wbm.motion.probes import travel_probe_targets

    folder.mkdir(parents=True, exist_ok=True)
    plans = []
    for name in names:
        pos, quat = travel_probe_targets(name, PLAN_FPS)
        traj = save_hand_traj_npz(folder / f"{name}.npz", HandTrajectory(
            np.arange(len(pos)) / PLAN_FPS, pos, quat, None, "g1", f"wbm.motion.probes {name}"))
        plan = folder / f"{name}.plan.npz"
        Plan(demo=traj, robot_frame=(0.0, 0.0, 0.0), out=plan).run()
        plans.append(plan)
    return plans
