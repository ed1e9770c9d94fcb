"""The accuracy bound of issue 28: a demo's replay in MJX within 1 cm of MuJoCo C at the reference settings.

For each residual task (`g1`: the G1 + Dex3 on the frozen tracker, a zero residual
= the tracker following the plan; `sharpa`: the retargeted reference, zero
residual) and each VOC scale, one short replay from frame 0 (the training
curriculum with `frame0_prob` 1, so the same start in both simulators):

* `MJX task vs C reference`: MJX with the task's defaults (today's collision pairs,
  its solver budget) against MuJoCo C with the pairs the shipped policies trained
  with and the reference solver budget (`--reference-budget`, the release's Newton
  100 / 50). This is the bound: the object gap should stay under 1 cm.
* `C task vs C trained`: MuJoCo C, the task's solver budget, today's pairs against
  the trained ones: what the pruning alone moves (0 if no pruned pair touches).

Each row: the largest and mean object-part gap (cm), the first step above 1 cm,
the largest wrist (floating base) gap. Both replays feed the same actions
(`wbm.residual.replay_check`); MJX on the CPU is slow (tens of seconds to compile
a G1 step), so keep `--steps` short there.

    python benchmarks/replay_accuracy.py --tasks sharpa g1 --steps 60 --voc 1 0
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TRAINED = {  # the collision switches the shipped policies trained with (benchmarks/contact_pairs.py)
    "g1": {"object_floor_collision": True},
    "sharpa": {"inter_finger_collision": True, "inter_finger_tip_collision": True, "object_floor_collision": True},
}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["sharpa", "g1"], choices=["sharpa", "g1"])
    ap.add_argument("--demo", default="box_lift")
    ap.add_argument("--tracker", default=str(ROOT / "data" / "checkpoints" / "tracker"))
    ap.add_argument("--steps", type=int, default=60, help="control steps per replay")
    ap.add_argument("--voc", type=float, nargs="+", default=[1.0, 0.0], help="VOC scales (after the task's warm-up)")
    ap.add_argument("--reference-budget", default="100/50", help="MuJoCo C reference: ITERATIONS/LS_ITERATIONS")
    ap.add_argument("--cache-dir", default=None, help="JAX persistent compilation cache")
    ap.add_argument("--record", action="store_true", help="append the table to docs/benchmarks.md")
    ap.add_argument("--notes", default="")
    return ap.parse_args(argv)


def task_config(task: str, args, **overrides):
    demo = str(ROOT / "data" / "demos" / f"{args.demo}.npz")
    if task == "g1":
        from wbm.residual.g1_config import g1_residual_config

        return g1_residual_config(demo, str(ROOT / "data" / "plans" / f"{args.demo}.plan.npz"), tracker=args.tracker, **overrides)
    from wbm.residual.config import sharpa_residual_config

    return sharpa_residual_config(demo, **overrides)


def main(argv=None) -> int:
    args = parse_args(argv)
    import jax

    if args.cache_dir:
        jax.config.update("jax_compilation_cache_dir", args.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    from benchmarks.report import append_table
    from wbm.residual.replay_check import divergence, record_mjx, replay_mujoco
    from wbm.residual.tasks import build_task

    ref_iters, ref_ls = (int(x) for x in args.reference_budget.split("/"))
    rows = []
    for task in args.tasks:
        env = build_task(task_config(task, args))
        trained = build_task(task_config(task, args, **TRAINED[task]))
        reference = build_task(task_config(task, args, iterations=ref_iters, ls_iterations=ref_ls, **TRAINED[task]))
        actions = np.zeros((args.steps, env.action_size), np.float32)
        for voc in args.voc:
            cur = dict(env.default_curriculum())
            cur["frame0_prob"] = np.float32(1.0)
            cur["voc_scale"] = np.float32(voc)
            key = jax.random.PRNGKey(0)
            t0 = time.monotonic()
            mjx_track = record_mjx(env, key, cur, args.steps, actions=actions)
            mjx_s = time.monotonic() - t0
            c_ref = replay_mujoco(reference, key, cur, actions)
            c_task = replay_mujoco(env, key, cur, actions)
            c_trained = replay_mujoco(trained, key, cur, actions)
            for name, a, b in (
                (f"MJX task ({env.cfg.iterations}/{env.cfg.ls_iterations}) vs C reference ({ref_iters}/{ref_ls}, trained pairs)",
                 mjx_track, c_ref),
                (f"C task vs C trained pairs ({env.cfg.iterations}/{env.cfg.ls_iterations})", c_task, c_trained),
            ):
                d = divergence(a, b)
                rows.append([task, args.demo, f"{voc:g}", d["frames"] - 1, name, d["max_cm"], d["mean_cm"],
                             "-" if d["first_1cm"] is None else d["first_1cm"], d["wrist_max_cm"],
                             f"{d['invalid_a']}/{d['invalid_b']}"])
                print(f"[replay accuracy] {task} VOC {voc:g} {name}: max {d['max_cm']:.3f} cm, mean {d['mean_cm']:.3f} cm, "
                      f"first > 1 cm {d['first_1cm']}, wrists {d['wrist_max_cm']:.3f} cm (MJX {mjx_s:.0f} s)", flush=True)
    cols = ["task", "demo", "VOC", "steps", "replays compared", "max object gap cm", "mean object gap cm",
            "first step > 1 cm", "max wrist gap cm", "invalid A/B"]
    notes = (
        "Zero-residual replays from frame 0 (training curriculum, frame0_prob 1; the G1 = the frozen tracker on the plan, "
        "the Sharpa = the retargeted reference), the same actions in both simulators; gap = the largest object part's "
        "position difference per step, wrist = the floating bases (G1 pelvis / Sharpa wrists). Issue 28's bound: MJX within "
        "1 cm of MuJoCo C at the reference settings. " + args.notes
    )
    append_table("Replay accuracy: MJX with the task's pairs and budget vs MuJoCo C at the reference settings", cols, rows,
                 notes=notes, record=args.record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
