"""FlashSAC's policy std over its first updates with the Sharpa recipe's networks (actor 256, critic 512,
initial std 0.1) on the toy point mass: the std jump of issue 27, on a CPU.

    python benchmarks/flashsac_std.py                      # the small protocol (16 envs, batch 128), ~2 min
    python benchmarks/flashsac_std.py --preset gpu-ratio   # the GPU run's ratios at 256 envs, ~10 min
    python benchmarks/flashsac_std.py --preset gpu-ratio --recipe sharpa   # with the Sharpa recipe's head

Presets (8 updates per collection step in both):

* `small`: 16 envs x 4 steps per iteration, batch 128, learning from 320 transitions (the table of
  docs/results.md "The std jump" before the fix).
* `gpu-ratio`: the second GPU run's ratios at a size the CPU can do: batch = envs (2,048 = 2,048 there,
  256 here), 8 updates per collection step, 10 collection steps per iteration (80 updates per row, as the
  GPU's progress.csv), learning from 200 steps per env (409,600 / 2,048) and a buffer of 654 steps per env
  (1,339,392 / 2,048).

`--recipe`: `network` (the learner's defaults: log-std in [-10, 2], mean head at the actor's lr; what the
GPU ran) or `sharpa` (`flashsac_config()`'s head: the release's Sharpa bound log std <= ln 0.15 and the
mean head's gain and bias at 0.1 x lr). `--log-std-max` / `--mean-lr-scale` override either.

Each row: critic updates, std per action group (the toy's `x`, `y`), entropy, its target, alpha, and what
drives the log-std (`--diagnose`, on by default), measured on a fresh batch at the row's state:

* `dLent`, `dLq`: the actor loss's gradient in the log-std head's bias (mean over action dims), split into the
  entropy part `alpha mean log pi` and the value part `-mean min Q` (negative: descent raises the std);
* `adam`: Adam's normalized step `m / sqrt(v)` of that bias (bias-corrected; -1 = a full lr step up per
  actor update, whatever the gradient's size);
* `raw`: the raw (pre-tanh) log-std, mean over states and dims, split into the head bias's move from its
  initial value (`bias`) and the state-dependent part `gain x (h . dir)` (`shift`); `|cos|`: |mean over
  states of the cosine between the trunk output `h` (norm sqrt(256) = 16 after RMSNorm) and each log-std
  direction| (how far the directions turned to the states' common mode), `|gain|` the log-std gains (0 at the
  start). The bias moves at most lr per actor update; the shift moves ~lr x |h . dir| per update.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp

from wbm.rl import flashsac
from wbm.rl.env import POLICY, critic_group
from wbm.rl.flashsac_config import FlashSACConfig, flashsac_config
from wbm.rl.flashsac_networks import (
    apply_trunk, atoms, critic_logits, log_std_from_raw, log_std_offset, matmul, squashed_sample,
)
from wbm.rl.toy import PointMass

PRESETS = {
    # envs, steps per iteration, batch, learning starts (steps per env), buffer (steps per env)
    "small": dict(envs=16, num_steps=4, batch=128, start_steps=20, buffer_steps=400),
    "gpu-ratio": dict(envs=256, num_steps=10, batch=256, start_steps=200, buffer_steps=654),
}


@dataclasses.dataclass(frozen=True)
class LayoutPointMass(PointMass):
    """The toy with an action layout, so that the learner logs `policy/std/<group>` as on the Sharpa task."""

    def action_layout(self) -> dict[str, tuple[int, int]]:
        return {"x": (0, 1), "y": (1, 2)}


def make_config(preset: str, recipe: str, log_std_max: float | None, mean_lr_scale: float | None) -> FlashSACConfig:
    p = PRESETS[preset]
    base = flashsac_config() if recipe == "sharpa" else FlashSACConfig()
    network = dataclasses.replace(base.network, init_std=0.1)
    if log_std_max is not None:
        network = dataclasses.replace(network, log_std_max=log_std_max)
    config = dataclasses.replace(
        base,
        num_envs=p["envs"], num_steps=p["num_steps"], updates_per_collection=8, batch_size=p["batch"],
        buffer_capacity=p["envs"] * p["buffer_steps"], learning_starts=p["envs"] * p["start_steps"],
        precision="fp32", num_iterations=10_000, network=network,
    )
    if mean_lr_scale is not None:
        config = dataclasses.replace(config, residual_mean_lr_scale=mean_lr_scale)
    return config


def std_drivers(config: FlashSACConfig, ts: flashsac.FlashSACState, key: jax.Array) -> dict[str, jax.Array]:
    """The `--diagnose` columns of the module docstring, on one fresh batch (no state changes)."""
    net = config.network
    k_batch, k_noise = jax.random.split(key)
    weights = flashsac.term_weights(ts.curriculum, LayoutPointMass.reward_terms)
    batch = flashsac.sample_batch(config, ts.buffer, k_batch, weights, flashsac.reward_scale(config, ts.reward_scaler))
    actor, A = ts.params.actor, ts.action.shape[-1]
    x2 = jnp.concatenate([batch.obs[POLICY], batch.next_obs[POLICY]], axis=0)  # the actor loss's [s; s']
    h, _ = apply_trunk(actor.trunk, ts.normalizer.actor, x2, True, net.bn_rate, jnp.float32, net.batch_norm)
    head = actor.head
    alpha = jnp.exp(ts.log_alpha)
    noise = jax.random.normal(k_noise, (config.batch_size, A))
    crit = critic_group(batch.obs)

    def parts(log_std_bias):
        out = matmul(h, head["dir"], jnp.float32)
        if "gain" in head:
            out = out * head["gain"]
        b = head["b"].at[A:].set(log_std_bias)
        mean, raw = jnp.split(out + b, 2, axis=-1)
        mean, raw = mean[: config.batch_size], raw[: config.batch_size]
        action, log_prob = squashed_sample(mean, log_std_from_raw(raw, net), noise, config.action_scale)
        logits, _ = critic_logits(ts.params.critic, ts.normalizer.critic, batch.obs[crit], action, net, False)
        q = jnp.sum(jax.nn.softmax(logits, axis=-1) * atoms(net), axis=-1)
        return alpha * jnp.mean(log_prob), -jnp.mean(jnp.min(q, axis=0))

    b0 = head["b"][A:]
    d_ent = jax.grad(lambda b: parts(b)[0])(b0)
    d_q = jax.grad(lambda b: parts(b)[1])(b0)
    adam = ts.opt_state["actor"]
    count = jnp.maximum(adam.count.astype(jnp.float32), 1.0)
    m_hat = adam.mu.head["b"][A:] / (1.0 - config.adam_b1**count)
    v_hat = adam.nu.head["b"][A:] / (1.0 - config.adam_b2**count)
    along = matmul(h, head["dir"][:, A:], jnp.float32)[: config.batch_size]  # (B, A) h . dir of the log-std half
    gain = head["gain"][A:] if "gain" in head else jnp.ones((A,), jnp.float32)
    cos = jnp.abs(jnp.mean(along / jnp.linalg.norm(h[: config.batch_size], axis=-1, keepdims=True), axis=0))  # (A,)
    return {
        "dLent": jnp.mean(d_ent), "dLq": jnp.mean(d_q), "adam": jnp.mean(m_hat / (jnp.sqrt(v_hat) + config.adam_eps)),
        "bias": jnp.mean(b0 - log_std_offset(net)), "shift": jnp.mean(gain * along), "cos": jnp.mean(cos),
        "gain": jnp.mean(jnp.abs(gain)),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="small")
    parser.add_argument("--recipe", choices=("network", "sharpa"), default="network")
    parser.add_argument("--log-std-max", type=float, default=None)
    parser.add_argument("--mean-lr-scale", type=float, default=None)
    parser.add_argument("--updates", type=int, default=None, help="stop after this many critic updates (default: 232 small, 640 gpu-ratio)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-diagnose", action="store_true")
    args = parser.parse_args(argv)
    config = make_config(args.preset, args.recipe, args.log_std_max, args.mean_lr_scale)
    target_updates = args.updates or (232 if args.preset == "small" else 640)
    env = LayoutPointMass()
    net = config.network
    print(f"preset {args.preset}, recipe {args.recipe}: {config.num_envs} envs, batch {config.batch_size}, "
          f"{config.updates_per_collection} updates per collection, log std in [{net.log_std_min}, {net.log_std_max:.3f}] "
          f"(std <= {math.exp(net.log_std_max):.3f}), mean lr x {config.residual_mean_lr_scale}", flush=True)
    ts = jax.jit(lambda k: flashsac.init_train_state(config, env, k))(jax.random.PRNGKey(args.seed))
    iterate = jax.jit(lambda s: flashsac.train_iteration(config, env, s))
    drivers = jax.jit(lambda s, k: std_drivers(config, s, k))
    key = jax.random.PRNGKey(1000 + args.seed)
    while int(ts.updates) < target_updates:
        ts, m = iterate(ts)
        if not m["sac/learning"] > 0:
            continue
        row = (f"updates {int(ts.updates):4d}  std x {float(m['policy/std/x']):.3f} y {float(m['policy/std/y']):.3f}  "
               f"entropy {float(m['policy/entropy']):6.2f}  target {float(m['policy/target_entropy']):6.2f}  "
               f"alpha {float(m['sac/alpha']):.5f}")
        if not args.no_diagnose:
            key, k = jax.random.split(key)
            d = {n: float(v) for n, v in drivers(ts, k).items()}
            row += (f"  dLent {d['dLent']:+.2e}  dLq {d['dLq']:+.2e}  adam {d['adam']:+.2f}  raw: bias {d['bias']:+.3f} "
                    f"shift {d['shift']:+.3f}  |cos| {d['cos']:.3f}  |gain| {d['gain']:.4f}")
        print(row, flush=True)


if __name__ == "__main__":
    main()
