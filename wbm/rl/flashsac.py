"""FlashSAC in pure JAX: the release's off-policy learner (facts, "FlashSAC").

One collection step (`collect_step`), strictly sequential as the release:

  1. step all envs with the action chosen at the end of the previous step
     (auto-resetting, `wbm.rl.env.autoreset_step`);
  2. insert the transitions into the replay buffer (raw per-term rewards,
     see "Rewards" below) and update the discounted-return statistics;
  3. once the buffer holds `learning_starts` transitions: `updates_per_collection`
     updates; on every `actor_every`-th the actor and the temperature first,
     then (always) the critic with the updated actor and temperature (upstream
     `_update_networks`);
  4. pick the next action with the new actor (eval-mode BatchNorm) and the
     held exploration noise.

An iteration (`train_iteration`) is `num_steps` collection steps in a
`lax.scan`, then the curriculum function, as PPO's iteration: the two
learners share `wbm.rl.learner`'s interface.

Critic (upstream `update_critic`). Two categorical critics (atoms on
[v_min, v_max]) trained by cross-entropy to the projected target
distribution of the n-step return `R + gamma^n (1 - terminated) (z - alpha
log pi(a'|s'))`, `a' ~ pi(s')` (actor BatchNorm in eval mode), `z` the atoms
of the target critic with the lower expected Q. Both the online and the
target critic run **training-mode** BatchNorm over the concatenated batch
`[(s, a); (s', a')]` (2B rows), so the current and next pairs share the
batch statistics; the loss reads the first half, the target the second.
`R` sums the window's rewards up to its first episode end; the bootstrap
is `gamma^n` whatever the window's length, as upstream's buffer.

Actor (upstream `update_actor`). `a = scale tanh(u)`, `u ~ N(mean, std)`;
the actor's BatchNorm runs in training mode over `[s; s']`; loss `alpha log
pi(a|s) - min_i Q_i(s, a)` on the first half (the critics in eval mode).
The temperature loss is `alpha (H - H*)` with `H = -mean log pi` and
`H* = 0.5 dim(A) ln(2 pi e sigma^2) + dim(A) ln(scale)` (so the gradient in
log alpha is `alpha (H - H*)`). The residual head's mean gains and biases
step at `residual_mean_lr_scale` x lr (the release's residual mean
multiplier; Sharpa recipe 0.1).

Why the std needs its recipe's bound (docs/results.md "The std jump"): Adam
steps every parameter by ~lr whatever its gradient's size, so while the
critic is nearly flat in the action the entropy term alone (alpha 0.01)
moves the log-std head by ~lr per actor update toward the squashed
Gaussian's entropy maximum (std ~0.85), and alpha, moving by ~lr per update
in log alpha, needs thousands of updates to fall far enough to matter. The
release bounds the Sharpa std at 0.15 (`flashsac_config`).

Learning rate: cosine from `lr` to `lr_min` over the run's planned length,
in optimizer steps as upstream's schedulers (each optimizer has its own
clock: the critic's counts every update, the actor's and the temperature's
every `actor_every`-th); the horizon is `planned_env_steps / num_envs x
updates_per_collection` critic updates, `planned_env_steps` a state field
that the training loop sets once it knows its plan. A resume onto another
plan (a budgeted call measures its own) continues the cosine where it
stopped instead of re-reading the done updates against the new horizon
(which sent the lr back up, 2026-12-23's G1 run): `LrAnchor` holds the
critic's schedule fraction and its updates at the resume, and the rest of
the schedule runs over the new plan (`replanned_lr`), as the residual
curriculum's progress does (`wbm.residual.curriculum.schedule_progress`).

Exploration (upstream `_sample_flashsac_actions`, the release's
`exploration.py`). One Gaussian noise draw `(N, A)` for all envs at once is
held for `L` steps, one `L` for all envs, from a zeta distribution of
exponent 2 truncated at `noise_max_hold`.

Rewards. An env may declare `reward_terms: tuple[str, ...]`: each step's
`State.metrics["term/<k>"]` is term k's unweighted value and the curriculum
holds its weight `"w/<k>"`, with `reward = base + sum_k w_k term_k` (`base`:
whatever is not a term, 0 for the residual tasks). The buffer stores `base`
and the raw terms; a sampled reward is recomputed with the *current*
curriculum weights, so a weight curriculum never invalidates the buffer.
Rewards are divided by `max(std of the discounted return, max |discounted
return| / 5)`, statistics of the collected rewards over the whole run.

Precision. Under fp16 (`precision`), matmuls run in fp16 on fp32 weights and
every loss is scaled by a dynamic loss scale (doubled after
`loss_scale_period` good steps, halved on a non-finite gradient, whose step
is skipped).

Shapes: N envs, A action dims, D / Dc policy / critic obs sizes, C = capacity
// N steps per env in the buffer, B batch, M atoms, K reward terms, n = n_step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import optax
from jax.sharding import Mesh

from wbm.rl.batch import EnvBatch, EpisodeSteps, Metrics, advance_episodes, as_raw_key, init_env_batch, rollout_metrics
from wbm.rl.curriculum import CurriculumFn, end_of_iteration
from wbm.rl.env import POLICY, Env, autoreset_step, check_env, critic_group, obs_groups
from wbm.rl.flashsac_config import FlashSACConfig, validate_flashsac_config
from wbm.rl.flashsac_networks import (
    SACParams,
    SACStats,
    TrunkStats,
    actor_distribution,
    atoms,
    critic_logits,
    init_sac,
    project_distribution,
    project_weights,
    squashed_sample,
)
from wbm.rl.normalizer import RunningStats, init_running_stats, update_running_stats
from wbm.rl.sharding import shard_batch

TERM_PREFIX = "term/"
WEIGHT_PREFIX = "w/"
RETURN_VAR_FLOOR = 1e-8


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ReplayBuffer:
    """A ring of the last C collection steps of every env (on the device).

    Attributes:
      obs, next_obs: obs groups `{"policy": (C, N, D), "critic": (C, N, Dc)}` (float32, or float16 under
        `replay_obs_dtype`); `next_obs` is the
        observation the step reached before any auto-reset (to bootstrap a truncation).
      action: `(C, N, A)` the env action (`scale tanh(u)`).
      base_reward: `(C, N)` the reward minus its weighted terms.
      terms: `(C, N, K)` the unweighted reward terms (K may be 0).
      terminated, done: `(C, N)` bool (done = terminated | truncated).
      ptr: `()` int32 the slot the next step goes to; size: `()` int32 steps held (<= C).
    """

    obs: dict[str, jax.Array]
    next_obs: dict[str, jax.Array]
    action: jax.Array
    base_reward: jax.Array
    terms: jax.Array
    terminated: jax.Array
    done: jax.Array
    ptr: jax.Array
    size: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LossScale:
    """Dynamic loss scale: `scale` `()` float32, `good_steps` `()` int32 finite steps since the last change."""

    scale: jax.Array
    good_steps: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RewardScaler:
    """Statistics of the discounted return of the collected rewards.

    Attributes:
      running_return: `(N,)` each env's discounted return so far (reset at episode ends).
      stats: running mean/var of `running_return` over all steps, `(1,)`.
      max_abs: `()` the largest |running_return| seen.
    """

    running_return: jax.Array
    stats: RunningStats
    max_abs: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LrAnchor:
    """Where the cosine lr schedule stood when a resume last changed the plan (module docstring).

    Attributes:
      fraction: `()` float32 the critic's schedule fraction there, in [0, 1] (0 for a fresh run).
      updates: `()` int32 critic updates done there (0 for a fresh run).
    """

    fraction: jax.Array
    updates: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FlashSACState:
    """Everything a run needs to continue (all but `buffer` goes into checkpoints by default).

    Attributes:
      params: actor and critics (`SACParams`).
      normalizer: their BatchNorm statistics (`SACStats`; the actor's input BatchNorm is the
        observation normalizer, hence the name shared with PPO's state).
      target_critic, target_stats: the target critics' parameters and statistics (polyak, tau).
      log_alpha: `()` log of the entropy temperature.
      opt_state: `{"actor", "critic", "alpha"}` Adam states.
      loss_scale: `{"actor", "critic"}` dynamic loss scales (the temperature shares the actor's).
      reward_scaler: discounted-return statistics.
      buffer: the replay buffer (None when loaded from a checkpoint without it).
      envs: the running env batch.
      action: `(N, A)` the next env action; noise `(N, A)` the held noise; hold `()` int32 steps it
        is still held (one hold for all envs).
      key: `(2,)` uint32; iteration: `()` int32 iterations done; updates: `()` int32 critic updates done.
      lr: `()` float32 the critic's learning rate at its last update; curriculum: the loop's curriculum
        (unbatched).
      planned_env_steps: `()` float32 env steps (per run) the cosine lr decays over: the training loop
        sets it to its plan (init: `num_iterations x num_envs x num_steps`).
      lr_anchor: where the schedule continues from after a resume onto another plan (`LrAnchor`).
      last_episode_return, last_episode_length: `()` as in `wbm.rl.ppo.TrainState`.
    """

    params: SACParams
    normalizer: SACStats
    target_critic: Any
    target_stats: TrunkStats
    log_alpha: jax.Array
    opt_state: dict[str, Any]
    loss_scale: dict[str, LossScale]
    reward_scaler: RewardScaler
    buffer: ReplayBuffer | None
    envs: EnvBatch
    action: jax.Array
    noise: jax.Array
    hold: jax.Array
    key: jax.Array
    iteration: jax.Array
    updates: jax.Array
    lr: jax.Array
    curriculum: Any
    last_episode_return: jax.Array
    last_episode_length: jax.Array
    planned_env_steps: jax.Array
    lr_anchor: LrAnchor

    FILLED_ON_LOAD: ClassVar[dict[str, float]] = {"lr_anchor/fraction": 0.0, "lr_anchor/updates": 0.0}
    """Tensors a checkpoint written before `lr_anchor` lacks (`wbm.rl.checkpoint.load_train_state`): a fresh
    run's anchor, under which the schedule is what it was then."""


# ---------------------------------------------------------------------------
# Small pieces
# ---------------------------------------------------------------------------


def compute_dtype(config: FlashSACConfig) -> Any:
    """fp16 when `precision` is fp16, or auto on a GPU; fp32 otherwise."""
    if config.precision == "fp16" or (config.precision == "auto" and jax.default_backend() == "gpu"):
        return jnp.float16
    return jnp.float32


def replay_obs_dtype(config: FlashSACConfig) -> Any:
    """float16 when `replay_obs_dtype` is float16, or auto on a GPU; float32 otherwise."""
    if config.replay_obs_dtype == "float16" or (config.replay_obs_dtype == "auto" and jax.default_backend() == "gpu"):
        return jnp.float16
    return jnp.float32


def target_entropy(config: FlashSACConfig, action_size: int) -> float:
    """`0.5 dim(A) ln(2 pi e sigma^2) + dim(A) ln(action_scale)` (facts, "FlashSAC": target entropy)."""
    sigma = config.target_sigma
    return 0.5 * action_size * math.log(2.0 * math.pi * math.e * sigma * sigma) + action_size * math.log(config.action_scale)


def hold_length_logits(max_hold: int, exponent: float) -> jax.Array:
    """`(max_hold,)` logits of P(L = l) proportional to l^-exponent, l = 1..max_hold."""
    return -exponent * jnp.log(jnp.arange(1, max_hold + 1, dtype=jnp.float32))


def sample_hold(key: jax.Array, config: FlashSACConfig, shape: tuple[int, ...]) -> jax.Array:
    """Hold lengths `shape` int32 in [1, noise_max_hold] from the truncated zeta distribution."""
    logits = hold_length_logits(config.noise_max_hold, config.noise_zeta)
    return (jax.random.categorical(key, logits, shape=shape) + 1).astype(jnp.int32)


def planned_updates(config: FlashSACConfig, planned_env_steps: jax.Array) -> jax.Array:
    """`()` float32 critic updates of the planned run: `planned_env_steps / num_envs x updates_per_collection`
    (upstream's decay steps: interaction steps x updates per interaction step)."""
    return jnp.maximum(planned_env_steps / config.num_envs * config.updates_per_collection, 1.0)


def lr_fractions(config: FlashSACConfig, ts: FlashSACState) -> tuple[jax.Array, jax.Array]:
    """`()` float32 schedule fractions of the critic and of the actor (and temperature) at `ts.updates`.

    The critic's: `f0 + (1 - f0)(u - u0) / (U - u0)`, U the plan's updates and (f0, u0) the anchor; a fresh run's
    anchor (0, 0) gives upstream's `u / U`. The actor's clock counts `a = ceil(u / actor_every)` steps against the
    same horizon at the same rate: `f0 / actor_every + (1 - f0)(a - a0) / (U - u0)` (fresh: `a / U`).
    """
    total = planned_updates(config, ts.planned_env_steps)
    f0 = jnp.asarray(ts.lr_anchor.fraction, jnp.float32)
    u0 = jnp.asarray(ts.lr_anchor.updates, jnp.int32)
    length = jnp.maximum(total - u0.astype(jnp.float32), 1.0)
    span = 1.0 - f0
    every = config.actor_every
    actor_steps = (ts.updates + every - 1) // every
    actor_anchor = (u0 + every - 1) // every
    critic = f0 + span * (ts.updates - u0).astype(jnp.float32) / length
    actor = f0 / every + span * (actor_steps - actor_anchor).astype(jnp.float32) / length
    return critic, actor


def cosine_lr(config: FlashSACConfig, fraction: jax.Array) -> jax.Array:
    """`lr_min + (lr - lr_min)(1 + cos(pi f)) / 2` at schedule fraction `f`, held at `lr_min` past 1 (upstream's
    warm-up of 1e-6 of the run is under one step for every run here, so there is none)."""
    frac = jnp.clip(jnp.asarray(fraction, jnp.float32), 0.0, 1.0)
    return (config.lr_min + (config.lr - config.lr_min) * 0.5 * (1.0 + jnp.cos(math.pi * frac))).astype(jnp.float32)


def replanned_lr(config: FlashSACConfig, ts: FlashSACState, plan: float, resume: bool) -> FlashSACState:
    """`ts` with `plan` env steps per run as the lr's horizon (entries elementwise: `()` or `(V,)` per variant).

    `resume` (the first plan of a resumed call, or a plan shrunk within a call): where the plan changes, the anchor
    moves to the critic's fraction reached at the updates done, so the lr is continuous and the rest of the cosine
    runs over the new plan; the same plan moves nothing (the resume is exact). Otherwise (a fresh run's first
    plan) the anchor stays and the schedule after it is rescaled to the new plan.
    """
    new_plan = jnp.full_like(ts.planned_env_steps, float(plan))
    anchor = ts.lr_anchor
    if resume:
        moved = new_plan != ts.planned_env_steps
        reached = jnp.clip(lr_fractions(config, ts)[0], 0.0, 1.0)
        anchor = LrAnchor(
            fraction=jnp.where(moved, reached, anchor.fraction).astype(anchor.fraction.dtype),
            updates=jnp.where(moved, ts.updates, anchor.updates).astype(anchor.updates.dtype),
        )
    return dataclasses.replace(ts, planned_env_steps=new_plan, lr_anchor=anchor)


def make_adam(config: FlashSACConfig) -> optax.GradientTransformation:
    """Adam's scaling; the step multiplies by -lr itself (no weight decay, no clipping)."""
    return optax.scale_by_adam(b1=config.adam_b1, b2=config.adam_b2, eps=config.adam_eps)


def reward_term_names(env: Env) -> tuple[str, ...]:
    return tuple(getattr(env, "reward_terms", ()))


def split_reward(
    reward: jax.Array, metrics: Mapping[str, jax.Array], curriculum: Mapping[str, Any], terms: tuple[str, ...]
) -> tuple[jax.Array, jax.Array]:
    """`(base (N,), raw terms (N, K))` with `reward = base + sum_k w_k term_k` at the curriculum's weights."""
    if not terms:
        return reward, jnp.zeros(reward.shape + (0,), jnp.float32)
    missing = [k for k in terms if TERM_PREFIX + k not in metrics or WEIGHT_PREFIX + k not in curriculum]
    if missing:
        raise KeyError(
            f"reward terms {missing}: the env declares them in reward_terms but its State lacks "
            f"metrics['{TERM_PREFIX}<k>'] or curriculum['{WEIGHT_PREFIX}<k>']"
        )
    raw = jnp.stack([metrics[TERM_PREFIX + k] for k in terms], axis=-1).astype(jnp.float32)
    weights = term_weights(curriculum, terms)
    return reward - raw @ weights, raw


def term_weights(curriculum: Mapping[str, Any], terms: tuple[str, ...]) -> jax.Array:
    """`(K,)` the curriculum's weights of `terms`."""
    if not terms:
        return jnp.zeros((0,), jnp.float32)
    return jnp.stack([jnp.asarray(curriculum[WEIGHT_PREFIX + k], jnp.float32) for k in terms])


def relabel(base: jax.Array, raw: jax.Array, weights: jax.Array) -> jax.Array:
    """Rewards `(...)` at `weights (K,)` from stored `base (...)` and `raw (..., K)`."""
    return base + jnp.sum(raw * weights, axis=-1)


def reward_scale(config: FlashSACConfig, scaler: RewardScaler) -> jax.Array:
    """`max(std of the discounted return, max |return| / reward_max_divisor)`, floored away from 0."""
    std = jnp.sqrt(jnp.maximum(scaler.stats.var[0], RETURN_VAR_FLOOR))
    return jnp.maximum(std, scaler.max_abs / config.reward_max_divisor)


def update_reward_scaler(config: FlashSACConfig, scaler: RewardScaler, reward: jax.Array, done: jax.Array) -> RewardScaler:
    ret = config.gamma * scaler.running_return + reward
    stats = update_running_stats(scaler.stats, ret[:, None])
    max_abs = jnp.maximum(scaler.max_abs, jnp.max(jnp.abs(ret)))
    return RewardScaler(running_return=jnp.where(done, 0.0, ret), stats=stats, max_abs=max_abs)


# ---------------------------------------------------------------------------
# Replay buffer
# ---------------------------------------------------------------------------


def init_buffer(config: FlashSACConfig, obs_sizes: Mapping[str, int], action_size: int, num_terms: int) -> ReplayBuffer:
    """An empty buffer of `buffer_capacity // num_envs` steps per env (observations in `replay_obs_dtype`)."""
    C, N = config.buffer_capacity // config.num_envs, config.num_envs
    obs = {g: jnp.zeros((C, N, d), replay_obs_dtype(config)) for g, d in obs_sizes.items()}
    return ReplayBuffer(
        obs=obs,
        next_obs=jax.tree_util.tree_map(jnp.zeros_like, obs),
        action=jnp.zeros((C, N, action_size), jnp.float32),
        base_reward=jnp.zeros((C, N), jnp.float32),
        terms=jnp.zeros((C, N, num_terms), jnp.float32),
        terminated=jnp.zeros((C, N), bool),
        done=jnp.zeros((C, N), bool),
        ptr=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def buffer_bytes(config: FlashSACConfig, obs_sizes: Mapping[str, int], action_size: int, num_terms: int) -> int:
    """Device bytes of the replay buffer `init_buffer` would allocate (its shapes, nothing allocated)."""
    shapes = jax.eval_shape(lambda: init_buffer(config, obs_sizes, action_size, num_terms))
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(shapes)))


def device_memory_bytes(device=None) -> int | None:
    """What the device can hold: the GPU allocator's limit, or the host's physical memory for the CPU."""
    import os

    device = device or jax.devices()[0]
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"])
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def buffer_insert(buf: ReplayBuffer, obs, next_obs, action, base_reward, terms, terminated, done) -> ReplayBuffer:
    """Writes one step of all envs (leaves `(N, ...)`) at `ptr`."""
    C = buf.action.shape[0]
    put = lambda store, x: store.at[buf.ptr].set(x.astype(store.dtype))  # noqa: E731
    return ReplayBuffer(
        obs=jax.tree_util.tree_map(put, buf.obs, obs),
        next_obs=jax.tree_util.tree_map(put, buf.next_obs, next_obs),
        action=put(buf.action, action),
        base_reward=put(buf.base_reward, base_reward),
        terms=put(buf.terms, terms),
        terminated=put(buf.terminated, terminated),
        done=put(buf.done, done),
        ptr=(buf.ptr + 1) % C,
        size=jnp.minimum(buf.size + 1, C),
    )


def buffer_transitions(buf: ReplayBuffer) -> jax.Array:
    """`()` int32 transitions held (steps x envs)."""
    return buf.size * buf.action.shape[1]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Batch:
    """Sampled n-step transitions: `obs`, `next_obs` groups `(B, D)`, `action (B, A)`,
    `reward (B,)` the discounted n-step sum of scaled rewards, `discount (B,)` gamma^n (1 - terminated)."""

    obs: dict[str, jax.Array]
    next_obs: dict[str, jax.Array]
    action: jax.Array
    reward: jax.Array
    discount: jax.Array


def sample_batch(
    config: FlashSACConfig, buf: ReplayBuffer, key: jax.Array, weights: jax.Array, scale: jax.Array
) -> Batch:
    """`batch_size` windows of n consecutive steps of one env, uniform over the complete windows.

    Rewards are recomputed at `weights (K,)` (the current curriculum's) and divided by `scale`;
    observations come back as float32 whatever their storage.
    The window stops at its first episode end (its `next_obs` and `terminated` bootstrap); the
    bootstrap is discounted by gamma^n whatever the window's length, as upstream's n-step buffer.
    Needs `buf.size >= n_step`.
    """
    C, N = buf.action.shape[:2]
    n, B = config.n_step, config.batch_size
    k_t, k_e = jax.random.split(key)
    num_starts = jnp.maximum(buf.size - n + 1, 1)
    offset = jax.random.randint(k_t, (B,), 0, num_starts)
    start = (buf.ptr - buf.size + offset) % C  # the oldest slot is ptr - size
    env = jax.random.randint(k_e, (B,), 0, N)
    steps = (start[:, None] + jnp.arange(n)[None, :]) % C  # (B, n)
    envs = env[:, None]
    reward = relabel(buf.base_reward[steps, envs], buf.terms[steps, envs], weights) / scale  # (B, n)
    done = buf.done[steps, envs]  # (B, n)
    # alive[k]: no episode ended before step k of the window
    alive = jnp.concatenate([jnp.ones((B, 1), bool), jnp.cumprod(~done[:, :-1], axis=1).astype(bool)], axis=1)
    gammas = config.gamma ** jnp.arange(n, dtype=jnp.float32)
    n_return = jnp.sum(jnp.where(alive, reward, 0.0) * gammas, axis=1)
    last = jnp.sum(alive, axis=1) - 1  # (B,) index of the last step inside the window
    last_step = jnp.take_along_axis(steps, last[:, None], axis=1)[:, 0]
    terminated = buf.terminated[last_step, env]
    discount = config.gamma**n * (1.0 - terminated.astype(jnp.float32))
    first = start
    return Batch(
        obs={g: x[first, env].astype(jnp.float32) for g, x in buf.obs.items()},
        next_obs={g: x[last_step, env].astype(jnp.float32) for g, x in buf.next_obs.items()},
        action=buf.action[first, env],
        reward=n_return,
        discount=discount,
    )


# ---------------------------------------------------------------------------
# Updates
# ---------------------------------------------------------------------------


def _finite(tree: Any) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


def scaled_grad(loss_fn: Callable, params: Any, ls: LossScale, fp16: bool):
    """`(aux, grads, finite)` of `loss_fn(params) -> (loss, aux)`, the loss multiplied by the loss scale under fp16."""
    scale = ls.scale if fp16 else jnp.ones((), jnp.float32)
    (_, aux), grads = jax.value_and_grad(lambda p: _scaled(loss_fn, p, scale), has_aux=True)(params)
    grads = jax.tree_util.tree_map(lambda g: g / scale, grads)
    return aux, grads, _finite(grads)


def _scaled(loss_fn, params, scale):
    loss, aux = loss_fn(params)
    return loss * scale, aux


def next_loss_scale(config: FlashSACConfig, ls: LossScale, finite: jax.Array, fp16: bool) -> LossScale:
    """x2 after `loss_scale_period` finite steps, /2 on a non-finite one (fixed under fp32)."""
    if not fp16:
        return ls
    good = jnp.where(finite, ls.good_steps + 1, 0)
    grow = good >= config.loss_scale_period
    scale = jnp.where(finite, jnp.where(grow, ls.scale * 2.0, ls.scale), jnp.maximum(ls.scale * 0.5, 1.0))
    return LossScale(scale=scale.astype(jnp.float32), good_steps=jnp.where(grow, 0, good).astype(jnp.int32))


def adam_step(optimizer, grads, opt_state, params, lr, finite, scale_updates: Callable | None = None):
    """One Adam step, skipped (params and state kept) when the gradient is not finite; `scale_updates` maps
    Adam's normalized updates (a tree like `params`) before the lr multiplies them (`residual_mean_scaling`)."""
    updates, new_opt = optimizer.update(grads, opt_state, params)
    if scale_updates is not None:
        updates = scale_updates(updates)
    new_params = jax.tree_util.tree_map(lambda p, u: p - lr * u, params, updates)
    keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, old)  # noqa: E731
    return keep(new_params, params), keep(new_opt, opt_state)


def residual_mean_scaling(config: FlashSACConfig, actor: Any, action_size: int) -> Callable | None:
    """The release's residual mean multiplier: Adam's updates of the residual head's mean gains and biases
    (the first `action_size` of `gain (2A,)` and `b (2A,)`) times `residual_mean_lr_scale`; None when it is 1
    or the head has no gains (the "upstream" head, where the release applies no multiplier)."""
    scale = config.residual_mean_lr_scale
    if scale == 1.0 or "gain" not in actor.head:
        return None
    per_output = jnp.concatenate([jnp.full((action_size,), scale, jnp.float32), jnp.ones((action_size,), jnp.float32)])

    def scale_updates(updates):
        head = dict(updates.head, gain=updates.head["gain"] * per_output, b=updates.head["b"] * per_output)
        return dataclasses.replace(updates, head=head)

    return scale_updates


def _halves(x: jax.Array, axis: int = 0) -> tuple[jax.Array, jax.Array]:
    return tuple(jnp.split(x, 2, axis=axis))


def next_action(
    config: FlashSACConfig, ts: FlashSACState, batch: Batch, key: jax.Array, dtype
) -> tuple[jax.Array, jax.Array]:
    """`(a' (B, A), log pi(a'|s') (B,))` from the current actor at `s'` (eval-mode BatchNorm, as upstream)."""
    mean, log_std, _ = actor_distribution(ts.params.actor, ts.normalizer.actor, batch.next_obs[POLICY], config.network, False, dtype)
    return squashed_sample(mean, log_std, jax.random.normal(key, mean.shape), config.action_scale)


def critic_inputs(batch: Batch, action_next: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`(obs (2B, Dc), action (2B, A))`: the concatenated batch `[(s, a); (s', a')]` both critics normalize over."""
    crit = critic_group(batch.obs)
    return (
        jnp.concatenate([batch.obs[crit], batch.next_obs[crit]], axis=0),
        jnp.concatenate([batch.action, action_next], axis=0),
    )


def target_distribution(
    config: FlashSACConfig, ts: FlashSACState, batch: Batch, action_next: jax.Array, log_prob_next: jax.Array, dtype
) -> jax.Array:
    """`(B, M)` the projected target: the lower-expected-Q target critic at `(s', a')`, entropy term included.

    The target critic runs training-mode BatchNorm over `[(s, a); (s', a')]` (its running statistics are not
    used and not updated here).
    """
    net = config.network
    obs2, act2 = critic_inputs(batch, action_next)
    logits, _ = critic_logits(ts.target_critic, ts.target_stats, obs2, act2, net, True, dtype)
    probs = jax.nn.softmax(_halves(logits, axis=1)[1], axis=-1)  # (2, B, M): the (s', a') half
    z = atoms(net)
    q = jnp.sum(probs * z, axis=-1)  # (2, B)
    lower = jnp.argmin(q, axis=0)  # (B,)
    p = jnp.where((lower == 0)[:, None], probs[0], probs[1])
    alpha = jnp.exp(ts.log_alpha)
    target_atoms = batch.reward[:, None] + batch.discount[:, None] * (z[None, :] - alpha * log_prob_next[:, None])
    return jax.lax.stop_gradient(project_distribution(p, target_atoms, z))


def critic_loss(
    config: FlashSACConfig, critic, stats: TrunkStats, target_probs: jax.Array, obs2: jax.Array, act2: jax.Array, dtype
) -> tuple[jax.Array, tuple[TrunkStats, Metrics]]:
    """Cross-entropy of both critics at `(s, a)` `(2, B, M)` to `target_probs (B, M)`, averaged; the BatchNorm
    runs in training mode over the concatenated `obs2 (2B, Dc)`, `act2 (2B, A)` (`critic_inputs`)."""
    logits, new_stats = critic_logits(critic, stats, obs2, act2, config.network, True, dtype)
    logits = _halves(logits, axis=1)[0]
    log_p = jax.nn.log_softmax(logits, axis=-1)
    loss = -jnp.mean(jnp.sum(target_probs[None] * log_p, axis=-1))
    q = jnp.sum(jax.nn.softmax(logits, axis=-1) * atoms(config.network), axis=-1)  # (2, B)
    return loss, (new_stats, {"loss/critic": loss, "value/q_mean": jnp.mean(q), "value/q_std": jnp.std(q)})


ActionGroups = tuple[tuple[str, tuple[int, ...]], ...]


def action_groups(env: Env) -> ActionGroups:
    """`((group, action indices), ...)` from the env's `action_layout()` (name -> [start, end)), its parts
    merged by kind: names with "wrist" -> "wrists", "finger" -> "fingers", "body" -> "body", others as named.
    Empty when the env has no layout."""
    layout = env.action_layout() if hasattr(env, "action_layout") else {}
    groups: dict[str, list[int]] = {}
    for name, (start, stop) in layout.items():
        kind = next((k for k, key in (("wrists", "wrist"), ("fingers", "finger"), ("body", "body")) if key in name), name)
        groups.setdefault(kind, []).extend(range(int(start), int(stop)))
    return tuple((k, tuple(v)) for k, v in groups.items())


def actor_loss(config: FlashSACConfig, actor, ts: FlashSACState, batch: Batch, key: jax.Array, dtype, groups: ActionGroups = ()):
    """`alpha log pi - min_i Q_i` at the batch's `s`; the actor's BatchNorm in training mode over `[s; s']`."""
    net = config.network
    x2 = jnp.concatenate([batch.obs[POLICY], batch.next_obs[POLICY]], axis=0)
    mean, log_std, new_stats = actor_distribution(actor, ts.normalizer.actor, x2, net, True, dtype)
    mean, log_std = _halves(mean)[0], _halves(log_std)[0]
    action, log_prob = squashed_sample(mean, log_std, jax.random.normal(key, mean.shape), config.action_scale)
    crit = critic_group(batch.obs)
    logits, _ = critic_logits(ts.params.critic, ts.normalizer.critic, batch.obs[crit], action, net, False, dtype)
    q = jnp.sum(jax.nn.softmax(logits, axis=-1) * atoms(net), axis=-1)  # (2, B)
    alpha = jax.lax.stop_gradient(jnp.exp(ts.log_alpha))
    loss = jnp.mean(alpha * log_prob - jnp.min(q, axis=0))
    std = jnp.exp(log_std)  # (B, A)
    aux = {"loss/actor": loss, "policy/entropy": -jnp.mean(log_prob), "policy/std": jnp.mean(std)}
    for name, idx in groups:
        aux[f"policy/std/{name}"] = jnp.mean(std[:, jnp.asarray(idx)])
    return loss, (new_stats, jax.lax.stop_gradient(log_prob), aux)


def update_step(
    config: FlashSACConfig, ts: FlashSACState, key: jax.Array, weights: jax.Array, scale: jax.Array, action_size: int,
    groups: ActionGroups = (),
) -> tuple[FlashSACState, Metrics]:
    """One update: on every `actor_every`-th the actor and the temperature, then the critic; polyak target.

    Learning rates: the module docstring's cosine, the critic's at its step `updates`, the actor's and the
    temperature's at theirs (`ceil(updates / actor_every)` actor steps done before this one).
    """
    dtype = compute_dtype(config)
    fp16 = dtype == jnp.float16
    adam = make_adam(config)
    k_batch, k_target, k_actor = jax.random.split(key, 3)
    batch = sample_batch(config, ts.buffer, k_batch, weights, scale)
    h_target = target_entropy(config, action_size)
    critic_fraction, actor_fraction = lr_fractions(config, ts)

    def actor_update(ts: FlashSACState) -> tuple[FlashSACState, Metrics]:
        lr = cosine_lr(config, actor_fraction)
        (a_stats, log_prob, a_aux), a_grads, a_finite = scaled_grad(
            lambda a: actor_loss(config, a, ts, batch, k_actor, dtype, groups), ts.params.actor, ts.loss_scale["actor"], fp16
        )
        actor, a_opt = adam_step(
            adam, a_grads, ts.opt_state["actor"], ts.params.actor, lr, a_finite,
            residual_mean_scaling(config, ts.params.actor, action_size),
        )
        actor = project_weights(actor)
        a_stats = jax.tree_util.tree_map(lambda n, o: jnp.where(a_finite, n, o), a_stats, ts.normalizer.actor)
        entropy = -jnp.mean(log_prob)
        # upstream update_temperature: loss alpha (H - H*), H from the actor's batch
        alpha_grad = jax.grad(lambda la: jnp.exp(la) * (entropy - h_target))(ts.log_alpha)
        alpha_finite = a_finite & jnp.isfinite(alpha_grad)
        log_alpha, alpha_opt = adam_step(adam, alpha_grad, ts.opt_state["alpha"], ts.log_alpha, lr, alpha_finite)
        ts = dataclasses.replace(
            ts,
            params=dataclasses.replace(ts.params, actor=actor),
            normalizer=dataclasses.replace(ts.normalizer, actor=a_stats),
            log_alpha=log_alpha,
            opt_state=dict(ts.opt_state, actor=a_opt, alpha=alpha_opt),
            loss_scale=dict(ts.loss_scale, actor=next_loss_scale(config, ts.loss_scale["actor"], a_finite, fp16)),
        )
        return ts, dict(a_aux, **{"optim/actor_skipped": 1.0 - a_finite.astype(jnp.float32), "optim/actor_lr": lr})

    def no_actor(ts: FlashSACState) -> tuple[FlashSACState, Metrics]:
        shapes = jax.eval_shape(actor_update, ts)[1]
        return ts, jax.tree_util.tree_map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    ts, a_aux = jax.lax.cond(ts.updates % config.actor_every == 0, actor_update, no_actor, ts)

    # the critic with the updated actor and temperature (upstream order)
    lr = cosine_lr(config, critic_fraction)
    action_next, log_prob_next = next_action(config, ts, batch, k_target, dtype)
    target = target_distribution(config, ts, batch, action_next, log_prob_next, dtype)
    obs2, act2 = critic_inputs(batch, action_next)
    (c_stats, c_aux), c_grads, c_finite = scaled_grad(
        lambda c: critic_loss(config, c, ts.normalizer.critic, target, obs2, act2, dtype), ts.params.critic,
        ts.loss_scale["critic"], fp16,
    )
    critic, c_opt = adam_step(adam, c_grads, ts.opt_state["critic"], ts.params.critic, lr, c_finite)
    critic = jax.vmap(project_weights)(critic)
    c_stats = jax.tree_util.tree_map(lambda n, o: jnp.where(c_finite, n, o), c_stats, ts.normalizer.critic)
    tau = config.tau
    polyak = lambda t, o: jax.tree_util.tree_map(lambda a, b: (1.0 - tau) * a + tau * b, t, o)  # noqa: E731
    ts = dataclasses.replace(
        ts,
        params=dataclasses.replace(ts.params, critic=critic),
        normalizer=dataclasses.replace(ts.normalizer, critic=c_stats),
        target_critic=polyak(ts.target_critic, critic),
        target_stats=polyak(ts.target_stats, c_stats),
        opt_state=dict(ts.opt_state, critic=c_opt),
        loss_scale=dict(ts.loss_scale, critic=next_loss_scale(config, ts.loss_scale["critic"], c_finite, fp16)),
        updates=ts.updates + 1,
        lr=lr,
    )
    metrics = dict(c_aux, **a_aux)
    metrics["optim/critic_skipped"] = 1.0 - c_finite.astype(jnp.float32)
    return ts, metrics


# ---------------------------------------------------------------------------
# Acting
# ---------------------------------------------------------------------------


def deterministic_action(config: FlashSACConfig, params: SACParams, normalizer: SACStats, obs: Any) -> jax.Array:
    """`action_scale tanh(mean)` for obs `(..., D)` or a dict with a "policy" group (eval-mode BatchNorm)."""
    x = obs_groups(obs)[POLICY]
    lead = x.shape[:-1]
    x2 = x.reshape((-1, x.shape[-1]))
    mean, _, _ = actor_distribution(params.actor, normalizer.actor, x2, config.network, False)
    return (config.action_scale * jnp.tanh(mean)).reshape(lead + mean.shape[-1:])


def exploration_action(
    config: FlashSACConfig, params: SACParams, normalizer: SACStats, obs: Any, noise: jax.Array, hold: jax.Array,
    key: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """`(action (N, A), noise, hold)`: the held noise `(N, A)`, all of it redrawn (with one new hold length)
    when the shared `hold ()` ran out (module docstring)."""
    k_noise, k_hold = jax.random.split(key)
    fresh = hold <= 0
    noise = jnp.where(fresh, jax.random.normal(k_noise, noise.shape), noise)
    hold = jnp.where(fresh, sample_hold(k_hold, config, ()), hold) - 1
    mean, log_std, _ = actor_distribution(
        params.actor, normalizer.actor, obs_groups(obs)[POLICY], config.network, False, compute_dtype(config)
    )
    action, _ = squashed_sample(mean, log_std, noise, config.action_scale)
    return action, noise, hold


# ---------------------------------------------------------------------------
# Train state, collection step, iteration
# ---------------------------------------------------------------------------


def init_train_state(config: FlashSACConfig, env: Env, key: jax.Array, mesh: Mesh | None = None) -> FlashSACState:
    """Fresh networks, optimizers, an empty buffer and `num_envs` reset envs with their first action."""
    validate_flashsac_config(config)
    obs_sizes, action_size = check_env(env)
    k_params, k_envs, k_act, k_loop = jax.random.split(as_raw_key(key), 4)
    actor_in = obs_sizes[POLICY]
    critic_in = obs_sizes.get("critic", actor_in)
    params, stats = init_sac(k_params, config.network, actor_in, critic_in, action_size)
    adam = make_adam(config)
    log_alpha = jnp.asarray(math.log(config.init_alpha), jnp.float32)
    scale0 = config.loss_scale_init if compute_dtype(config) == jnp.float16 else 1.0
    ls = LossScale(scale=jnp.asarray(scale0, jnp.float32), good_steps=jnp.zeros((), jnp.int32))
    envs = init_env_batch(config, env, k_envs, mesh)
    N = config.num_envs
    action, noise, hold = exploration_action(
        config, params, stats, envs.state.obs, jnp.zeros((N, action_size)), jnp.zeros((), jnp.int32), k_act
    )
    return FlashSACState(
        params=params,
        normalizer=stats,
        target_critic=params.critic,
        target_stats=stats.critic,
        log_alpha=log_alpha,
        opt_state={"actor": adam.init(params.actor), "critic": adam.init(params.critic), "alpha": adam.init(log_alpha)},
        loss_scale={"actor": ls, "critic": ls},
        reward_scaler=RewardScaler(
            running_return=jnp.zeros((N,), jnp.float32), stats=init_running_stats(1), max_abs=jnp.zeros((), jnp.float32)
        ),
        buffer=init_buffer(config, obs_sizes, action_size, len(reward_term_names(env))),
        envs=envs,
        action=action,
        noise=noise,
        hold=hold,
        key=k_loop,
        iteration=jnp.zeros((), jnp.int32),
        updates=jnp.zeros((), jnp.int32),
        lr=jnp.asarray(config.lr, jnp.float32),
        curriculum=jax.tree_util.tree_map(lambda x: x[0], envs.state.curriculum),
        last_episode_return=jnp.zeros((), jnp.float32),
        last_episode_length=jnp.zeros((), jnp.float32),
        planned_env_steps=jnp.asarray(float(config.num_iterations * config.num_envs * config.num_steps), jnp.float32),
        lr_anchor=LrAnchor(fraction=jnp.zeros((), jnp.float32), updates=jnp.zeros((), jnp.int32)),
    )


def empty_buffer_like(config: FlashSACConfig, env: Env) -> ReplayBuffer:
    """An empty buffer for `env` (what a resumed run without a saved buffer refills)."""
    obs_sizes, action_size = check_env(env)
    return init_buffer(config, obs_sizes, action_size, len(reward_term_names(env)))


def collect_step(
    config: FlashSACConfig, env: Env, ts: FlashSACState, pool: Any = None, mesh: Mesh | None = None
) -> tuple[FlashSACState, tuple[EpisodeSteps, Metrics]]:
    """Env step of all envs, insert, the updates, the next action (module docstring)."""
    key, k_reset, k_update, k_act = jax.random.split(ts.key, 4)
    N = config.num_envs
    terms = reward_term_names(env)
    envs = ts.envs
    obs = obs_groups(envs.state.obs)
    if pool is None:
        keys = jax.random.split(k_reset, N)
        state, final_obs = jax.vmap(lambda s, a, k: autoreset_step(env, s, a, k))(envs.state, ts.action, keys)
    else:
        state, final_obs = jax.vmap(lambda s, a, f: autoreset_step(env, s, a, None, fresh=f))(envs.state, ts.action, pool)
    state = shard_batch(state, mesh)
    done = state.terminated | state.truncated
    base, raw = split_reward(state.reward, state.metrics, ts.curriculum, terms)
    buffer = buffer_insert(ts.buffer, obs, obs_groups(final_obs), ts.action, base, raw, state.terminated, done)
    scaler = update_reward_scaler(config, ts.reward_scaler, state.reward, done)
    envs, episode_return, episode_length = advance_episodes(envs, state)
    steps = EpisodeSteps(state.reward, state.terminated, state.truncated, episode_return, episode_length, state.metrics)
    ts = dataclasses.replace(ts, buffer=buffer, reward_scaler=scaler, envs=envs, key=key)

    weights = term_weights(ts.curriculum, terms)
    scale = reward_scale(config, scaler)
    action_size = ts.action.shape[-1]
    groups = action_groups(env)

    def run_updates(ts):
        def body(ts, k):
            return update_step(config, ts, k, weights, scale, action_size, groups)

        ts, m = jax.lax.scan(body, ts, jax.random.split(k_update, config.updates_per_collection))
        return ts, {name: jnp.nanmean(v) for name, v in m.items()}

    def skip_updates(ts):
        shapes = jax.eval_shape(run_updates, ts)[1]
        return ts, jax.tree_util.tree_map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    ready = (buffer_transitions(buffer) >= config.learning_starts) & (buffer.size >= config.n_step)
    ts, update_metrics = jax.lax.cond(ready, run_updates, skip_updates, ts)
    action, noise, hold = exploration_action(config, ts.params, ts.normalizer, state.obs, ts.noise, ts.hold, k_act)
    ts = dataclasses.replace(ts, action=action, noise=noise, hold=hold)
    update_metrics = dict(update_metrics, **{"sac/learning": ready.astype(jnp.float32), "sac/reward_scale": scale})
    return ts, (steps, update_metrics)


def train_iteration(
    config: FlashSACConfig,
    env: Env,
    ts: FlashSACState,
    mesh: Mesh | None = None,
    curriculum_fn: CurriculumFn | None = None,
) -> tuple[FlashSACState, Metrics]:
    """`num_steps` collection steps, then the curriculum; returns the new state and scalar metrics."""
    state = ts.envs.state
    curriculum = jax.tree_util.tree_map(
        lambda c, s: jnp.broadcast_to(c.astype(s.dtype), s.shape), ts.curriculum, state.curriculum
    )
    envs = dataclasses.replace(ts.envs, state=shard_batch(dataclasses.replace(state, curriculum=curriculum), mesh))
    ts = dataclasses.replace(ts, envs=envs)
    pool = None
    if config.reset_pool:
        key, k_pool = jax.random.split(ts.key)
        pool = shard_batch(jax.vmap(env.reset)(jax.random.split(k_pool, config.num_envs), curriculum), mesh)
        ts = dataclasses.replace(ts, key=key)

    ts, (steps, update_metrics) = jax.lax.scan(lambda s, _: collect_step(config, env, s, pool, mesh), ts, None, length=config.num_steps)
    metrics = rollout_metrics(steps, ts.last_episode_return, ts.last_episode_length)
    learned = update_metrics.pop("sac/learning")
    for name, value in update_metrics.items():
        metrics[name] = jnp.nanmean(value)  # NaN until learning starts
    metrics["sac/learning"] = jnp.mean(learned)
    metrics["sac/alpha"] = jnp.exp(ts.log_alpha)
    metrics["policy/target_entropy"] = jnp.asarray(target_entropy(config, ts.action.shape[-1]), jnp.float32)
    metrics["sac/updates"] = ts.updates.astype(jnp.float32)
    metrics["replay/size"] = buffer_transitions(ts.buffer).astype(jnp.float32)
    metrics["optim/lr"] = ts.lr
    metrics["optim/loss_scale"] = ts.loss_scale["critic"].scale
    iteration = ts.iteration + 1
    next_curriculum = end_of_iteration(
        ts.curriculum, curriculum_fn, iteration, config.num_envs * config.num_steps, metrics, steps.metrics
    )
    ts = dataclasses.replace(
        ts,
        iteration=iteration,
        curriculum=next_curriculum,
        last_episode_return=metrics["episode/return"],
        last_episode_length=metrics["episode/length"],
    )
    return ts, metrics
