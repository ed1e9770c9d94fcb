"""The running env batch and what both learners (PPO, FlashSAC) record of its steps.

`EnvBatch` is the `(N, ...)` env state with each env's running episode return and
length; `advance_episodes` adds one step to them and zeroes the envs whose episode
ended; `rollout_metrics` turns `(T, N)` steps (`EpisodeSteps`, or PPO's `Transition`,
which carries the same fields) into the logged episode and `env/<name>` means.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax.sharding import Mesh

from wbm.rl.env import Env, State
from wbm.rl.sharding import shard_batch

Metrics = dict[str, jax.Array]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EnvBatch:
    """The batch of running envs.

    Attributes:
      state: env `State` with `(N, ...)` leaves.
      episode_return: `(N,)` undiscounted return of the running episode so far.
      episode_length: `(N,)` int32 steps of the running episode so far.
    """

    state: State
    episode_return: jax.Array
    episode_length: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EpisodeSteps:
    """What `rollout_metrics` reads of a rollout, `(T, N)` leaves.

    Attributes:
      reward, terminated, truncated: `(T, N)` of each step.
      episode_return, episode_length: `(T, N)` of the running episode including this step
        (the finished episode's totals where the step ended it).
      metrics: env metrics `dict[str, (T, N)]`.
    """

    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    metrics: dict[str, jax.Array]


def as_raw_key(key: jax.Array) -> jax.Array:
    """A raw `(2,)` uint32 key from a typed (`jax.random.key`) or raw (`PRNGKey`) key."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def init_env_batch(config: Any, env: Env, key: jax.Array, mesh: Mesh | None = None) -> EnvBatch:
    """`config.num_envs` fresh resets (env defaults for the curriculum) with zero episode counters
    (`config`: a `PPOConfig` or `FlashSACConfig`)."""
    state = jax.vmap(env.reset)(jax.random.split(as_raw_key(key), config.num_envs))
    return EnvBatch(
        state=shard_batch(state, mesh),
        episode_return=shard_batch(jnp.zeros((config.num_envs,), jnp.float32), mesh),
        episode_length=shard_batch(jnp.zeros((config.num_envs,), jnp.int32), mesh),
    )


def advance_episodes(envs: EnvBatch, state: State) -> tuple[EnvBatch, jax.Array, jax.Array]:
    """The batch after a step of all envs that reached `state` (auto-reset done where an episode ended).

    Returns the batch to continue from (counters zeroed where the episode ended) and the `(N,)`
    episode return and length including this step (the finished episodes' totals where they ended).
    """
    episode_return = envs.episode_return + state.reward
    episode_length = envs.episode_length + 1
    done = state.terminated | state.truncated
    batch = EnvBatch(
        state=state,
        episode_return=jnp.where(done, 0.0, episode_return),
        episode_length=jnp.where(done, 0, episode_length),
    )
    return batch, episode_return, episode_length


def rollout_metrics(steps: EpisodeSteps, last_return: jax.Array, last_length: jax.Array) -> Metrics:
    """Rollout statistics: finished-episode means, per-step reward, env metrics as `env/<name>`.

    `steps`: `(T, N)` fields as `EpisodeSteps` (PPO's `Transition` has them too); `last_return`,
    `last_length`: `()` what to report when no episode finished in the rollout.
    """
    done = (steps.terminated | steps.truncated).astype(jnp.float32)
    count = jnp.sum(done)
    finished = count > 0
    mean_return = jnp.sum(steps.episode_return * done) / jnp.maximum(count, 1.0)
    mean_length = jnp.sum(steps.episode_length * done) / jnp.maximum(count, 1.0)
    metrics = {
        "episode/return": jnp.where(finished, mean_return, last_return),
        "episode/length": jnp.where(finished, mean_length, last_length),
        "episode/count": count,
        "episode/terminated_frac": jnp.sum(steps.terminated.astype(jnp.float32)) / jnp.maximum(count, 1.0),
        "reward/step": jnp.mean(steps.reward),
    }
    for name, value in steps.metrics.items():
        metrics[f"env/{name}"] = jnp.mean(value.astype(jnp.float32))
    return metrics
