"""PPO loop throughput on the toy point mass: env steps per second, compile excluded; and FlashSAC vs PPO
sample efficiency (env steps to a deterministic return threshold) with FlashSAC's updates per second.

    python benchmarks/rl_toy.py                                   # 128, 1024, 4096 envs; 64-64 and 512-256-128 MLPs
    python benchmarks/rl_toy.py --envs 128 1024 --mlp 64-64 --iterations 12
    python benchmarks/rl_toy.py --record                          # also append the table to docs/benchmarks.md
    python benchmarks/rl_toy.py --sample-efficiency               # FlashSAC and PPO rows only
    python benchmarks/rl_toy.py --sample-efficiency --seeds 0 1 2 # one row per learner and seed
    python benchmarks/rl_toy.py --sample-efficiency --learners FlashSAC --batch-norm off   # the ablation only

The toy env costs next to nothing, so this measures the PPO machinery itself
(`train_loop` with one jitted iteration per call): the policy and value
forwards of the rollout (two critic passes per step, one for the bootstrap),
GAE, 5 epochs x 4 minibatches of gradient steps, the normalizer and metrics.
Rates are medians over the iterations after the first (which compiles).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax

from benchmarks.report import append_table
from wbm.rl.config import NetworkConfig
from wbm.rl.loop import train_loop
from wbm.rl.toy import PointMass, point_mass_flashsac_config, point_mass_ppo_config

RETURN_THRESHOLD = 65.0  # as tests/rl/test_rl_flashsac.py: deterministic return of one episode, 256 envs


def measure(num_envs: int, hidden: tuple[int, ...], iterations: int) -> tuple[float, float, float]:
    """(seconds to the first iteration's metrics incl. compile, median env steps/s, median ms per iteration)."""
    config = dataclasses.replace(
        point_mass_ppo_config(), num_envs=num_envs, network=NetworkConfig(actor_hidden=hidden, critic_hidden=hidden)
    )
    steps_per_iteration = config.num_envs * config.num_steps
    rates: list[float] = []
    first: list[float] = []
    start = time.perf_counter()

    def progress(step: int, metrics: dict[str, float]) -> None:
        if not first:
            first.append(time.perf_counter() - start)
        else:
            rates.append(metrics["time/env_steps_per_s"])

    train_loop(config, PointMass(), jax.random.PRNGKey(0), iterations, progress)
    rate = statistics.median(rates)
    return first[0], rate, 1000.0 * steps_per_iteration / rate


def steps_to_threshold(config, max_env_steps: int, eval_every_steps: int, seed: int = 0) -> dict:
    """Train `config` (PPO or FlashSAC) on the point mass until its deterministic return passes the threshold.

    Returns env steps to the threshold (None if never), the return reached, the median env steps/s
    and, for FlashSAC, the median gradient updates/s once learning has started (compile excluded).
    """
    import jax.numpy as jnp  # noqa: F401

    from wbm.rl.checkpoint import mean_action
    from wbm.rl.env import episode_returns
    from wbm.rl.learner import env_steps_per_iteration, init_train_state, train_iteration

    env = PointMass()
    per_iter = env_steps_per_iteration(config)
    every = max(1, eval_every_steps // per_iter)
    init = jax.jit(lambda k: init_train_state(config, env, k))
    step = jax.jit(lambda s: train_iteration(config, env, s))
    evaluate = jax.jit(lambda ts, k: episode_returns(env, lambda o: mean_action(config, ts.params, ts.normalizer, o), k, 256, env.episode_steps)[0].mean())
    ts = init(jax.random.PRNGKey(seed))
    rates, update_rates, ret, reached = [], [], float("nan"), None
    for i in range(1, max_env_steps // per_iter + 1):
        t = time.perf_counter()
        before = int(getattr(ts, "updates", 0))
        ts, metrics = step(ts)
        jax.block_until_ready(metrics)
        dt = time.perf_counter() - t
        if i > 1:
            rates.append(per_iter / dt)
            done = int(getattr(ts, "updates", 0)) - before
            if done > 0 and before > 0:
                update_rates.append(done / dt)
        if i % every == 0:
            ret = float(evaluate(ts, jax.random.PRNGKey(1)))
            if ret > RETURN_THRESHOLD:
                reached = i * per_iter
                break
    return {
        "steps": reached,
        "return": ret,
        "env_steps_per_s": statistics.median(rates) if rates else float("nan"),
        "updates_per_s": statistics.median(update_rates) if update_rates else None,
    }


def sample_efficiency(record: bool, notes: str, seeds: list[int], sac_cap: int, learners=("PPO", "FlashSAC"), batch_norm=None) -> None:
    ppo = point_mass_ppo_config()
    sac = point_mass_flashsac_config()
    if batch_norm is not None:  # the ablation switch (FlashSACNetworkConfig.batch_norm)
        sac = dataclasses.replace(sac, network=dataclasses.replace(sac.network, batch_norm=batch_norm))
    ppo_every, sac_every = ppo.num_envs * ppo.num_steps, 2 * sac.num_envs * sac.num_steps  # as the test
    runs = [r for r in (("PPO", ppo, 2 * ppo.num_iterations * ppo_every, ppo_every), ("FlashSAC", sac, sac_cap, sac_every)) if r[0] in learners]
    rows = []
    for seed in seeds:
        for name, config, cap, every in runs:
            r = steps_to_threshold(config, cap, every, seed)
            if name == "FlashSAC":
                name = f"FlashSAC (BatchNorm {'on' if config.network.batch_norm else 'off'})"
            rows.append([
                name, seed, config.num_envs, r["steps"] if r["steps"] is not None else f"> {cap}", round(r["return"], 1),
                round(r["env_steps_per_s"]), "–" if r["updates_per_s"] is None else round(r["updates_per_s"]),
            ])
            print(f"{name} seed {seed}: {rows[-1][3]} env steps to 65 (return {rows[-1][4]}), {rows[-1][5]} env steps/s", flush=True)
    append_table(
        "FlashSAC vs PPO on the toy point mass: env steps to a deterministic return of 65 (wbm.rl)",
        ["learner", "seed", "envs", "env steps to 65", "return reached", "env steps/s", "updates/s"],
        rows,
        notes=(
            f"`point_mass_ppo_config` (128 envs x 24 steps, evaluated every iteration, {ppo_every} env steps) and "
            f"`point_mass_flashsac_config` (evaluated every {sac_every} env steps); deterministic return of one "
            "100-step episode over 256 envs. Rates: medians per jitted iteration, compile excluded. " + notes
        ),
        record=record,
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, nargs="+", default=[128, 1024, 4096], help="env counts N")
    ap.add_argument("--mlp", nargs="+", default=["64-64", "512-256-128"], help="hidden widths of actor and critic")
    ap.add_argument("--iterations", type=int, default=20, help="iterations per setting (the first one compiles)")
    ap.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md (default: print only)")
    ap.add_argument("--notes", default="", help="extra text for the docs entry")
    ap.add_argument("--sample-efficiency", action="store_true", help="only the FlashSAC vs PPO env-steps-to-threshold rows")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds of the sample-efficiency rows")
    ap.add_argument("--sac-max-steps", type=int, default=30_000, help="FlashSAC env steps before a row says '> N'")
    ap.add_argument("--no-sample-efficiency", action="store_true", help="only the PPO throughput rows")
    ap.add_argument("--learners", nargs="+", choices=["PPO", "FlashSAC"], default=["PPO", "FlashSAC"],
                    help="learners of the sample-efficiency rows (PPO's are deterministic on the CPU: its earlier rows stand)")
    ap.add_argument("--batch-norm", choices=["on", "off"], default=None,
                    help="FlashSAC's BatchNorm (default: the toy preset's, on)")
    args = ap.parse_args(argv)
    if not args.no_sample_efficiency:
        bn = None if args.batch_norm is None else args.batch_norm == "on"
        sample_efficiency(args.record, args.notes, args.seeds, args.sac_max_steps, tuple(args.learners), bn)
    if args.sample_efficiency:
        return
    rows = []
    for mlp in args.mlp:
        hidden = tuple(int(w) for w in mlp.split("-"))
        for num_envs in args.envs:
            first, rate, ms = measure(num_envs, hidden, args.iterations)
            rows.append([num_envs, mlp, round(first, 1), rate, round(ms, 1)])
            print(f"envs {num_envs:5d}  mlp {mlp:>11s}  first iteration {first:6.1f} s  {rate:10,.0f} env steps/s  {ms:7.1f} ms/iteration", flush=True)
    notes = (
        "PointMass (2-D double integrator), 24 steps per env per iteration, 5 epochs x 4 minibatches, "
        "`train_loop` with one jitted iteration per call. First iteration = compile + run. "
        + args.notes
    )
    append_table(
        "PPO loop on the toy point mass (wbm.rl)",
        ["envs", "MLP", "first iteration s", "env steps/s", "ms / iteration"],
        rows,
        notes=notes,
        record=args.record,
    )


if __name__ == "__main__":
    main()
