"""FlashSAC's policy std over its first updates with the Sharpa recipe's networks (actor 256, critic 512,
initial std 0.1) on the toy point mass: the start of the std jump of issue 27, on a CPU in ~2 min.

    python benchmarks/flashsac_std.py            # prints updates, std, entropy, alpha per iteration

16 envs x 4 steps per iteration, 8 updates per collection, batch 128, learning from 320 transitions.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax

from wbm.rl import flashsac
from wbm.rl.flashsac_config import FlashSACConfig, FlashSACNetworkConfig
from wbm.rl.toy import PointMass


def main(iterations: int = 12) -> None:
    config = FlashSACConfig(
        num_envs=16, num_steps=4, updates_per_collection=8, batch_size=128, buffer_capacity=16 * 400,
        learning_starts=16 * 20, precision="fp32", num_iterations=10_000, network=FlashSACNetworkConfig(init_std=0.1),
    )
    env = PointMass()
    ts = jax.jit(lambda k: flashsac.init_train_state(config, env, k))(jax.random.PRNGKey(0))
    iterate = jax.jit(lambda s: flashsac.train_iteration(config, env, s))
    for _ in range(iterations):
        ts, m = iterate(ts)
        if m["sac/learning"] > 0:
            print(f"updates {int(ts.updates):4d}  std {float(m['policy/std']):.3f}  "
                  f"entropy {float(m['policy/entropy']):.2f}  alpha {float(m['sac/alpha']):.5f}", flush=True)


if __name__ == "__main__":
    main()
