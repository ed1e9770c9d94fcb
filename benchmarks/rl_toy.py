"""PPO loop throughput on the toy point mass: env steps per second, compile excluded.

    python benchmarks/rl_toy.py                                   # 128, 1024, 4096 envs; 64-64 and 512-256-128 MLPs
    python benchmarks/rl_toy.py --envs 128 1024 --mlp 64-64 --iterations 12
    python benchmarks/rl_toy.py --record                          # also append the table to docs/benchmarks.md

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
from wbm.rl.toy import PointMass, point_mass_ppo_config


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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, nargs="+", default=[128, 1024, 4096], help="env counts N")
    ap.add_argument("--mlp", nargs="+", default=["64-64", "512-256-128"], help="hidden widths of actor and critic")
    ap.add_argument("--iterations", type=int, default=20, help="iterations per setting (the first one compiles)")
    ap.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md (default: print only)")
    ap.add_argument("--notes", default="", help="extra text for the docs entry")
    args = ap.parse_args(argv)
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
