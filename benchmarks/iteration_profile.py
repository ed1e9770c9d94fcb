"""Where one FlashSAC collection step of the residual training loops spends its time, piece by piece.

A FlashSAC iteration is `num_steps` collection steps (`wbm.rl.flashsac.collect_step`):
one env step of all envs with the auto-reset, the replay insert, `updates_per_collection`
learner updates, the next exploration action. This script jits each piece on its
own, batched over `--num-envs`, and times it on inputs of the real task (the
residual tasks of `--demo` with their release recipes, `flashsac_config` for the
Sharpa, `g1_flashsac_config` for the G1):

| piece | what runs |
|---|---|
| control | `env.begin_step`: action -> ctrl (the G1: the frozen tracker's policy forward and its observation) |
| physics | `env.simulate`: substeps x (VOC, wrist controller, `mjx.step`) |
| contacts + view | `env.view`: contact readout per hand link and part, body velocities |
| rewards | `env.evaluate`: every reward term, terminations, metrics |
| observation | `env.observe` |
| reset | `env.reset` (a fresh reset per env; with `reset_pool` one per iteration, so its share is / num_steps) |
| env step | `autoreset_step` as the loop runs it (all of the above but the pool's reset, in one program) |
| act | `exploration_action` (the actor forward and the held noise) |
| replay insert | `buffer_insert` |
| updates | `updates_per_collection` x `update_step` (critic, and the actor every 2nd) on a full buffer |
| collect step | `collect_step` whole, updates on (one program: what the loop runs) |

XLA fuses within a program, not across: the pieces' sum is not the collect step's
time, but their ratio says where the time goes. Each row is the median of `--repeats`
timed calls after a compile call and `--warmup` calls. Runs on any JAX device
(bigger `--num-envs` and `--batch-size` on a GPU); it imports only wbm and what the
training needs (no placo, viser or torch).

    python benchmarks/iteration_profile.py --tasks g1 sharpa --num-envs 2 --batch-size 256   # CPU
    python benchmarks/iteration_profile.py --num-envs 2048 --batch-size 2048 --record        # GPU
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TASKS = ("g1", "sharpa")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--demo", default="box_lift")
    ap.add_argument("--tracker", default=str(ROOT / "data" / "checkpoints" / "tracker"))
    ap.add_argument("--num-envs", type=int, default=2)
    ap.add_argument("--batch-size", type=int, default=256, help="transitions per update (release: 2,048)")
    ap.add_argument("--updates", type=int, default=None, help="updates per collection (default: the recipe's, Sharpa 8, G1 4)")
    ap.add_argument("--buffer-steps", type=int, default=64, help="replay steps per env held (filled with the task's transitions)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--cache-dir", default=os.environ.get("JAX_COMPILATION_CACHE_DIR"), help="JAX persistent compilation cache")
    ap.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md")
    ap.add_argument("--notes", default="")
    return ap.parse_args(argv)


def build(task: str, args):
    """(env, FlashSACConfig) of a task, the learner sized for this profile."""
    from wbm.residual.learners import residual_flashsac_config
    from wbm.rl.flashsac_config import flashsac_config, g1_flashsac_config

    demo = str(ROOT / "data" / "demos" / f"{args.demo}.npz")
    if task == "g1":
        from wbm.residual.g1_config import g1_residual_config
        from wbm.residual.g1_task import G1ResidualEnv

        env = G1ResidualEnv(g1_residual_config(demo, str(ROOT / "data" / "plans" / f"{args.demo}.plan.npz"), tracker=args.tracker))
        recipe = g1_flashsac_config()
    else:
        from wbm.residual.config import sharpa_residual_config
        from wbm.residual.sharpa_task import SharpaResidualEnv

        env = SharpaResidualEnv(sharpa_residual_config(demo))
        recipe = flashsac_config()
    fields = {f.name: getattr(recipe, f.name) for f in dataclasses.fields(recipe) if f.name != "num_envs"}
    fields.update(
        buffer_capacity=args.buffer_steps * args.num_envs, batch_size=args.batch_size, learning_starts=0, num_steps=1,
        replay_obs_dtype="float32" if recipe.replay_obs_dtype == "auto" else recipe.replay_obs_dtype,
    )
    if args.updates is not None:
        fields["updates_per_collection"] = args.updates
    return env, residual_flashsac_config(args.num_envs, **fields)


def time_piece(fn, inputs, repeats: int, warmup: int, chain: bool = False):
    """(first call s, median ms of `repeats` timed calls after `warmup` more, the last output). With `chain` the
    first input is donated and each call's output becomes the next call's first input."""
    import time

    import jax

    inputs = list(inputs)
    out = None

    def call() -> float:
        nonlocal out
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*inputs))
        if chain:
            inputs[0] = out
        return time.perf_counter() - t0

    first = call()
    for _ in range(warmup):
        call()
    times = sorted(call() for _ in range(repeats))
    return first, 1e3 * times[len(times) // 2], out


def full_buffer(buf, obs, key):
    """`buf` filled to capacity: every slot holds the envs' observations `obs` (groups of `(N, D)`) plus unit
    noise, small random actions and rewards, no episode ends (the updates' cost does not depend on the values)."""
    import jax
    import jax.numpy as jnp

    C = buf.action.shape[0]
    ks = iter(jax.random.split(key, 8))
    fill_obs = lambda store, x: (x[None] + jax.random.normal(next(ks), store.shape)).astype(store.dtype)  # noqa: E731
    return dataclasses.replace(
        buf,
        obs={g: fill_obs(buf.obs[g], obs[g]) for g in buf.obs},
        next_obs={g: fill_obs(buf.next_obs[g], obs[g]) for g in buf.next_obs},
        action=0.1 * jax.random.normal(next(ks), buf.action.shape),
        base_reward=jax.random.normal(next(ks), buf.base_reward.shape),
        terms=jax.random.uniform(next(ks), buf.terms.shape),
        size=jnp.asarray(C, jnp.int32),
    )


def profile(task: str, args) -> list[list]:
    import jax
    import jax.numpy as jnp

    from wbm.rl import flashsac as fs
    from wbm.rl.env import autoreset_step, obs_groups

    env, config = build(task, args)
    N = config.num_envs
    key = jax.random.PRNGKey(0)
    ts = jax.jit(lambda k: fs.init_train_state(config, env, k))(key)
    state, action = ts.envs.state, ts.action
    ts = dataclasses.replace(ts, buffer=full_buffer(ts.buffer, obs_groups(state.obs), jax.random.PRNGKey(1)))
    cur = state.curriculum
    vm = jax.vmap

    begin = jax.jit(vm(env.begin_step))
    ctrl, info = begin(state, action)
    simulate = jax.jit(vm(lambda d, c, i, k: env.simulate(env.model_for(i), d, c, i, k)))
    data = simulate(state.data, ctrl, info, cur)
    view_fn = jax.jit(vm(env.view))
    view = view_fn(data)
    evaluate = jax.jit(vm(env.evaluate))
    ev = evaluate(view, info, action, cur)
    observe = jax.jit(vm(env.observe))
    reset = jax.jit(vm(env.reset))
    keys = jax.random.split(key, N)
    pool = reset(keys, cur)
    env_step = jax.jit(vm(lambda s, a, f: autoreset_step(env, s, a, None, fresh=f)))
    act = jax.jit(lambda t, o: fs.exploration_action(config, t.params, t.normalizer, o, t.noise, t.hold, t.key))
    stepped, final_obs = env_step(state, action, pool)
    terms = fs.reward_term_names(env)
    base, raw = fs.split_reward(stepped.reward, stepped.metrics, ts.curriculum, terms)
    # The replay and the train state are donated and chained call to call, as the training loop does: a
    # non-donated buffer would be copied whole at every call (GBs on a GPU) and time that copy instead.
    insert = jax.jit(fs.buffer_insert, donate_argnums=0)
    weights = fs.term_weights(ts.curriculum, terms)
    scale = fs.reward_scale(config, ts.reward_scaler)
    groups = fs.action_groups(env)

    def updates(t, k):
        return jax.lax.scan(lambda t, kk: fs.update_step(config, t, kk, weights, scale, action.shape[-1], groups), t,
                            jax.random.split(k, config.updates_per_collection))[0]

    collect = jax.jit(lambda t, p: fs.collect_step(config, env, t, p)[0], donate_argnums=0)
    pieces = [
        ("control", begin, (state, action)),
        ("physics", simulate, (state.data, ctrl, info, cur)),
        ("contacts + view", view_fn, (data,)),
        ("rewards", evaluate, (view, info, action, cur)),
        ("observation", observe, (view, ev.info, cur)),
        ("reset", reset, (keys, cur)),
        ("env step", env_step, (state, action, pool)),
        ("act", act, (ts, obs_groups(stepped.obs))),
    ]
    rows = []

    def timed(name, fn, inputs, chain=False):
        first, ms, out = time_piece(fn, inputs, args.repeats, args.warmup, chain)
        rows.append([task, N, name, first, ms])
        print(f"[iteration profile] {task} B={N} {name}: {ms:.2f} ms (first call {first:.1f} s)", flush=True)
        return out

    for name, fn, inputs in pieces:
        timed(name, fn, inputs)
    buf = timed("replay insert", insert, (ts.buffer, obs_groups(state.obs), obs_groups(final_obs), action, base, raw,
                                          stepped.terminated, stepped.terminated | stepped.truncated), chain=True)
    ts = dataclasses.replace(ts, buffer=buf)
    ts = timed(f"updates ({config.updates_per_collection} x batch {config.batch_size})",
               jax.jit(updates, donate_argnums=0), (ts, key), chain=True)
    timed("collect step", collect, (ts, pool), chain=True)
    collect_ms = rows[-1][-1]
    pieces_ms = sum(r[-1] for r in rows if r[2] not in ("env step", "collect step", "reset"))
    for r in rows:
        r.append(100.0 * r[-1] / collect_ms)
        r.append(N / (1e-3 * r[4]) if r[2] in ("env step", "collect step") else float("nan"))
    print(f"[iteration profile] {task}: pieces (without reset, env step, collect step) {pieces_ms:.1f} ms vs collect step "
          f"{collect_ms:.1f} ms", flush=True)
    physics = dataclasses.asdict(env.physics)
    rows.append([task, N, f"(substeps {physics['substeps']}, Newton {int(env.mj_model.opt.iterations)}/"
                          f"{int(env.mj_model.opt.ls_iterations)}, pieces summed)", float("nan"), pieces_ms,
                 100.0 * pieces_ms / collect_ms, float("nan")])
    return rows


def main(argv=None) -> int:
    args = parse_args(argv)
    import jax

    if args.cache_dir:
        jax.config.update("jax_compilation_cache_dir", args.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    from benchmarks.report import append_table

    print(f"[iteration profile] jax {jax.__version__} on {jax.devices()}", flush=True)
    rows = []
    for task in args.tasks:
        rows += profile(task, args)
    cols = ["task", "envs", "piece", "first call s", "ms/call", "% of collect step", "env steps/s"]
    notes = (
        "One FlashSAC collection step of the residual training loop split into separately jitted pieces (vmapped "
        "over the envs; benchmarks/iteration_profile.py docstring). ms/call = median of timed calls; % = of the "
        "whole collect step (one program, updates on). XLA fuses inside a program only, so the pieces' sum differs "
        "from the collect step. " + args.notes
    )
    append_table("Residual training: one FlashSAC collection step, piece by piece", cols, rows, notes=notes,
                 record=args.record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
