"""Sharpa residual task: object trajectories under two Newton solver budgets, in MuJoCo C.

The release runs Newton with 100 iterations and 50 line-search steps; MJX pays
for every iteration, so the task defaults to fewer. This replays every shipped
demo's retargeted reference (zero residual, from frame 0, the task's default
playback speed) in MuJoCo C once per solver budget and compares the object
part trajectories: the largest and the mean position gap (cm) and the largest
orientation gap (deg) between the budgets, each budget's largest position
error to the reference, and whether any step diverged. Two curricula: VOC 1
(what training starts with) and VOC 0 after the 20-step warm-up (evaluation's
physics: the hands alone hold the objects).

    python benchmarks/sharpa_solver.py --budgets 8/8 100/50
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--demos", nargs="+", default=None, help="demo files (default: every data/demos/*.npz with a Sharpa reference)")
    ap.add_argument("--budgets", nargs="+", default=["8/8", "100/50"], help="ITERATIONS/LS_ITERATIONS; the first is compared with each other")
    ap.add_argument("--steps", type=int, default=None, help="cap on control steps per replay (default: the whole reference)")
    ap.add_argument("--no-record", action="store_true", help="print only; do not append to docs/benchmarks.md")
    ap.add_argument("--notes", default="")
    return ap.parse_args(argv)


def replay(demo: str, iterations: int, ls_iterations: int, voc: float, steps: int | None):
    """Part positions `(T, K, 3)`, quaternions `(T, K, 4)`, reference positions, diverged flag, seconds."""
    import jax

    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.sharpa_task import ACTION_SIZE, SharpaResidualEnv
    from wbm.sim.mujoco_c import MujocoBackend

    env = SharpaResidualEnv(sharpa_residual_config(demo, iterations=iterations, ls_iterations=ls_iterations))
    be = MujocoBackend(env)
    cur = dict(env.default_curriculum())
    cur["frame0_prob"] = np.float32(1.0)
    cur["voc_scale"] = np.float32(voc)
    n = env.num_frames - 1 if steps is None else min(steps, env.num_frames - 1)
    pos, quat = [], []

    def grab(model, data, state):
        pos.append(np.array(data.xpos[env.part_body]))
        quat.append(np.array(data.xquat[env.part_body]))

    zero = np.zeros(ACTION_SIZE, np.float32)
    t0 = time.monotonic()
    out = be.rollout(lambda o: zero, jax.random.PRNGKey(0), n, curriculum=cur, stop_when_done=False, on_step=grab)
    dt = time.monotonic() - t0
    diverged = bool(out["metrics/nan_resets"].max() > 0)
    return np.array(pos), np.array(quat), np.asarray(env.reference.part_pos_w[1 : n + 1]), diverged, dt, n


def _angle_deg(q1, q2):
    d = np.clip(np.abs(np.sum(q1 * q2, -1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(d))


def main(argv=None) -> None:
    args = parse_args(argv)
    demos = args.demos or [
        str(p) for p in sorted((ROOT / "data" / "demos").glob("*.npz")) if not p.name.endswith("_ref.npz")
        and p.with_name(p.stem + ".sharpa_ref.npz").is_file()
    ]
    budgets = [tuple(int(x) for x in b.split("/")) for b in args.budgets]
    base = budgets[0]
    rows = []
    for demo in demos:
        for voc in (1.0, 0.0):
            runs = {b: replay(demo, b[0], b[1], voc, args.steps) for b in budgets}
            p0, q0, ref, div0, dt0, n = runs[base]
            for b in budgets[1:]:
                p1, q1, _, div1, dt1, _ = runs[b]
                gap = np.linalg.norm(p1 - p0, axis=-1)  # (T, K)
                rows.append([
                    pathlib.Path(demo).stem, f"{voc:g}", n, f"{base[0]}/{base[1]} vs {b[0]}/{b[1]}",
                    f"{100 * gap.max():.2f}", f"{100 * gap.mean():.2f}", f"{_angle_deg(q0, q1).max():.1f}",
                    f"{100 * np.linalg.norm(p0 - ref, axis=-1).max():.2f}", f"{100 * np.linalg.norm(p1 - ref, axis=-1).max():.2f}",
                    f"{div0}/{div1}", f"{dt0:.1f}/{dt1:.1f}",
                ])
                print(" | ".join(str(x) for x in rows[-1]), flush=True)
    cols = ["demo", "VOC", "steps", "budgets A vs B", "max gap cm", "mean gap cm", "max rot gap deg",
            "A max err to ref cm", "B max err to ref cm", "diverged A/B", "replay s A/B"]
    notes = (
        "MuJoCo C replays of each demo's retargeted reference, zero residual, from frame 0, the task's "
        "0.5x playback; gap = object part position difference between the two solver budgets per frame. "
        "VOC 1: the virtual object controller holds the objects (training's start); VOC 0: after the "
        "20-step warm-up the hands alone hold them (evaluation's physics). " + args.notes
    )
    if args.no_record:
        print(notes)
        return
    from benchmarks.report import append_table

    append_table("Sharpa residual task: solver budget vs object trajectory (MuJoCo C)", cols, rows, notes=notes)


if __name__ == "__main__":
    main()
