"""Sharpa residual task: MJX cost of the hand-hand and inter-finger collision pairs.

Builds the task's own model of a demo (`wbm.residual.sharpa_task.build_model`)
with and without `robots.sharpa.model.add_self_collision_pairs` and times
`jit(vmap(fori_loop(mjx.step)))` from the task's frame-0 state (the hands on
their reference around the objects, the task's solver settings): candidate
collision pairs (contype/conaffinity pairs + explicit pairs), MJX-JAX contact
slots, constraint rows, compile time and physics steps/s.

    python benchmarks/sharpa_collision.py --num-envs 4
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--demo", default=str(ROOT / "data" / "demos" / "box_lift.npz"))
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=25, help="physics steps per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--notes", default="")
    return ap.parse_args(argv)


def measure(demo: str, self_collision: bool, num_envs: int, steps: int, repeats: int) -> list:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx

    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.sharpa_task import SharpaResidualEnv
    from wbm.sim.contacts import mjx_contact_geoms
    from wbm.sim.scene import candidate_collision_pairs

    env = SharpaResidualEnv(sharpa_residual_config(demo, hand_self_collision=self_collision))
    m = env.mj_model
    pairs = len(candidate_collision_pairs(m))  # includes the explicit <pair>s
    slots = int(mjx_contact_geoms(m).shape[0])
    mm = mjx.put_model(m, impl="jax")
    init = env.initial_state(jax.random.PRNGKey(0), env.eval_curriculum())
    d0 = mjx.make_data(mm, impl="jax").replace(qpos=init.qpos, qvel=init.qvel, ctrl=init.ctrl)
    d0 = mjx.forward(mm, d0)
    nefc = int(d0._impl.efc_J.shape[0]) if hasattr(d0._impl, "efc_J") else -1
    batch = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (num_envs, *x.shape)), d0)
    fn = jax.jit(jax.vmap(lambda d: jax.lax.fori_loop(0, steps, lambda _, x: mjx.step(mm, x), d)))
    t0 = time.monotonic()
    out = jax.block_until_ready(fn(batch))
    compile_s = time.monotonic() - t0
    times = []
    for _ in range(repeats):
        t0 = time.monotonic()
        out = jax.block_until_ready(fn(batch))
        times.append(time.monotonic() - t0)
    finite = bool(np.all(np.isfinite(np.asarray(out.qpos))))
    dt = statistics.median(times)
    return [
        "on" if self_collision else "off", int(m.npair), pairs, slots, nefc, num_envs, m.opt.iterations, m.opt.ls_iterations,
        round(compile_s, 1), round(1000 * dt, 1), round(num_envs * steps / dt, 1), finite,
    ]


def main(argv=None) -> None:
    args = parse_args(argv)
    rows = []
    for sc in (False, True):
        rows.append(measure(args.demo, sc, args.num_envs, args.steps, args.repeats))
        print(rows[-1], flush=True)
    cols = ["self-collision", "explicit pairs", "cand. pairs", "contact slots", "nefc", "envs", "iters", "ls",
            "compile s", "ms/call", "physics steps/s", "finite"]
    notes = (
        f"{pathlib.Path(args.demo).stem}: the Sharpa residual task's model (hand-floor and hand-table pairs excluded), "
        f"`jit(vmap(fori_loop({args.steps} x mjx.step)))` from the frame-0 state, impl jax; cand. pairs = "
        "contype/conaffinity pairs + explicit <pair>s (MJX-JAX evaluates all of them every step). " + args.notes
    )
    if args.no_record:
        print(notes)
        return
    from benchmarks.report import append_table

    append_table("Sharpa hand self-collision: MJX cost", cols, rows, notes=notes)


if __name__ == "__main__":
    main()
