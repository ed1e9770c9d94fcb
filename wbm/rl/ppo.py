"""PPO in pure JAX: rollout, GAE, minibatch epochs, and `make_train`.

One iteration (`train_iteration`):
  1. write the loop's curriculum into every env;
  2. `rollout`: `lax.scan` over `num_steps` of vmapped, auto-resetting env steps;
  3. `compute_gae` with V(final obs) bootstrapping on truncation, none on termination;
  4. `ppo_update`: `num_epochs` x `num_minibatches` clipped-surrogate steps;
  5. merge the rollout's observations into the running normalizer (after the
     update, so rollout and update see the same normalization);
  6. `curriculum_fn` picks the next curriculum.

Shapes: N envs, T steps per iteration, A action dims, D / Dc policy / critic
obs sizes, M minibatches.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
import optax
from jax.sharding import Mesh

from wbm.rl.batch import EnvBatch, Metrics, advance_episodes, as_raw_key, init_env_batch, rollout_metrics
from wbm.rl.config import PPOConfig, validate_config
from wbm.rl.curriculum import CurriculumFn, end_of_iteration
from wbm.rl.env import POLICY, Env, autoreset_step, check_env, critic_group, obs_groups
from wbm.rl.networks import (
    ActorCriticParams,
    actor_mean,
    critic_value,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
    init_actor_critic,
)
from wbm.rl.normalizer import RunningStats, init_running_stats, normalize, update_running_stats
from wbm.rl.sharding import env_mesh, replicate, shard_batch


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Transition:
    """One rollout, time-major.

    Attributes:
      obs: obs groups the networks read, `{"policy": (T, N, D)}` and optional `"critic": (T, N, Dc)`, raw.
      action: `(T, N, A)` sampled actions.
      log_prob: `(T, N)` log-density of `action` under the behaviour policy.
      mean: `(T, N, A)` behaviour policy mean (its log-std is the rollout's `params.log_std`).
      value: `(T, N)` V(obs).
      next_value: `(T, N)` V(obs the step reached, before any auto-reset).
      reward, terminated, truncated: `(T, N)`.
      episode_return, episode_length: `(T, N)` of the running episode including this step
        (the finished episode's totals where the step ended it).
      metrics: env metrics `dict[str, (T, N)]`.
    """

    obs: dict[str, jax.Array]
    action: jax.Array
    log_prob: jax.Array
    mean: jax.Array
    value: jax.Array
    next_value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    metrics: dict[str, jax.Array]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrainState:
    """Everything a run needs to continue exactly (all of it goes into checkpoints).

    Attributes:
      params: actor-critic parameters (replicated).
      opt_state: optax state of `make_optimizer(config)`.
      normalizer: running stats per obs group, `{"policy": (D,), "critic": (Dc,)}`.
      envs: the running env batch (sharded over devices).
      key: `(2,)` uint32 raw PRNG key for the next iteration.
      iteration: `()` int32 iterations completed.
      lr: `()` float32 learning rate (carried by the adaptive rule).
      curriculum: the loop's curriculum pytree (unbatched; see `wbm.rl.curriculum`).
      last_episode_return, last_episode_length: `()` mean of the latest iteration
        that finished an episode (reported while none finishes).
    """

    params: ActorCriticParams
    opt_state: Any
    normalizer: dict[str, RunningStats]
    envs: EnvBatch
    key: jax.Array
    iteration: jax.Array
    lr: jax.Array
    curriculum: Any
    last_episode_return: jax.Array
    last_episode_length: jax.Array


def global_norm(tree: Any) -> jax.Array:
    """sqrt of the sum of squares of all leaves (the norm that gradient clipping bounds)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree_util.tree_leaves(tree)))


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Global-norm clipping then Adam's scaling; the loop multiplies by -lr itself (lr is state)."""
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.scale_by_adam(eps=config.adam_eps))


def network_inputs(
    config: PPOConfig, normalizer: Mapping[str, RunningStats], groups: Mapping[str, jax.Array]
) -> tuple[jax.Array, jax.Array]:
    """Normalized actor input `(..., D)` and critic input `(..., Dc)` from obs groups."""
    crit = critic_group(groups)
    if not config.normalize_obs:
        return groups[POLICY], groups[crit]
    return (
        normalize(normalizer[POLICY], groups[POLICY], config.obs_clip),
        normalize(normalizer[crit], groups[crit], config.obs_clip),
    )


def rollout(
    config: PPOConfig,
    env: Env,
    params: ActorCriticParams,
    normalizer: Mapping[str, RunningStats],
    envs: EnvBatch,
    key: jax.Array,
    mesh: Mesh | None = None,
) -> tuple[EnvBatch, Transition]:
    """`config.num_steps` steps of all envs under the stochastic policy.

    Returns the env batch to continue from and the time-major `Transition`.
    """
    activation = config.network.activation
    num_envs = envs.episode_return.shape[0]
    std = jnp.exp(params.log_std)
    pool = None
    if config.reset_pool:  # one fresh reset per env for the whole rollout (see PPOConfig.reset_pool)
        key, k_pool = jax.random.split(key)
        pool = shard_batch(jax.vmap(env.reset)(jax.random.split(k_pool, num_envs), envs.state.curriculum), mesh)

    def step_all(states, actions, k_reset):
        if pool is None:
            keys = jax.random.split(k_reset, num_envs)
            return jax.vmap(lambda s, a, k: autoreset_step(env, s, a, k))(states, actions, keys)
        return jax.vmap(lambda s, a, f: autoreset_step(env, s, a, None, fresh=f))(states, actions, pool)

    def body(envs: EnvBatch, step_key: jax.Array):
        k_action, k_reset = jax.random.split(step_key)
        groups = obs_groups(envs.state.obs)
        actor_in, critic_in = network_inputs(config, normalizer, groups)
        mean = actor_mean(params, actor_in, activation)  # (N, A)
        action = mean + std * jax.random.normal(k_action, mean.shape)
        log_prob = gaussian_log_prob(action, mean, params.log_std)  # (N,)
        value = critic_value(params, critic_in, activation)  # (N,)
        state, final_obs = step_all(envs.state, action, k_reset)
        state = shard_batch(state, mesh)
        _, final_critic_in = network_inputs(config, normalizer, obs_groups(final_obs))
        next_value = critic_value(params, final_critic_in, activation)
        next_envs, episode_return, episode_length = advance_episodes(envs, state)
        transition = Transition(
            obs=groups,
            action=action,
            log_prob=log_prob,
            mean=mean,
            value=value,
            next_value=next_value,
            reward=state.reward,
            terminated=state.terminated,
            truncated=state.truncated,
            episode_return=episode_return,
            episode_length=episode_length,
            metrics=state.metrics,
        )
        return next_envs, transition

    envs, transitions = jax.lax.scan(body, envs, jax.random.split(key, config.num_steps))
    return envs, shard_batch(transitions, mesh, batch_dim=1)


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    gamma: float,
    gae_lambda: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalized advantage estimation over a time-major rollout.

    Args:
      rewards, values: `(T, N)`; `values[t]` = V(obs_t).
      next_values: `(T, N)` V of the observation step t reached, before any reset.
      terminated: `(T, N)` bool; the episode ended in a true terminal (no bootstrap).
      truncated: `(T, N)` bool; the episode was cut (bootstrap from `next_values`).
      gamma, gae_lambda: discount and GAE lambda.
    Returns:
      advantages: `(T, N)`, with
        delta_t = r_t + gamma (1 - terminated_t) next_values_t - values_t,
        A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}, done = terminated | truncated,
        and the last step bootstrapped by its own next value (A_T = 0).
      returns: `(T, N)` value targets `advantages + values`.
    """
    not_terminal = 1.0 - terminated.astype(rewards.dtype)
    continues = 1.0 - (terminated | truncated).astype(rewards.dtype)
    deltas = rewards + gamma * not_terminal * next_values - values

    def body(next_advantage, xs):
        delta, cont = xs
        advantage = delta + gamma * gae_lambda * cont * next_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(body, jnp.zeros_like(deltas[0]), (deltas, continues), reverse=True)
    return advantages, advantages + values


def minibatches(batch: Any, key: jax.Array, num_minibatches: int) -> Any:
    """Shuffles a time-major batch and splits it: leaves `(T, N, ...) -> (M, T // M, N, ...)`.

    Each env's T steps are permuted independently and dealt into the M
    minibatches, so every minibatch holds T / M random steps of every env.
    The permutation never crosses envs: with envs sharded over devices the
    shuffle is local, and its result does not depend on the number of devices.
    """
    leaves = jax.tree_util.tree_leaves(batch)
    num_steps, num_envs = leaves[0].shape[:2]
    order = jnp.argsort(jax.random.uniform(key, (num_steps, num_envs)), axis=0)  # (T, N)

    def shuffle(x):
        index = order.reshape(order.shape + (1,) * (x.ndim - 2))
        x = jnp.take_along_axis(x, index, axis=0)
        return x.reshape(num_minibatches, num_steps // num_minibatches, *x.shape[1:])

    return jax.tree_util.tree_map(shuffle, batch)


def ppo_loss(
    config: PPOConfig, params: ActorCriticParams, minibatch: Mapping[str, jax.Array], old_log_std: jax.Array
) -> tuple[jax.Array, Metrics]:
    """Clipped-surrogate PPO loss on one minibatch (any leading shape).

    `minibatch` has `actor_in (..., D)`, `critic_in (..., Dc)` (normalized),
    `action`, `mean` `(..., A)` and `log_prob`, `value`, `advantage`, `return` `(...)`.
    """
    activation = config.network.activation
    mean = actor_mean(params, minibatch["actor_in"], activation)
    log_prob = gaussian_log_prob(minibatch["action"], mean, params.log_std)
    ratio = jnp.exp(log_prob - minibatch["log_prob"])
    advantage = minibatch["advantage"]
    clipped_ratio = jnp.clip(ratio, 1.0 - config.clip_eps, 1.0 + config.clip_eps)
    policy_loss = -jnp.mean(jnp.minimum(ratio * advantage, clipped_ratio * advantage))

    value = critic_value(params, minibatch["critic_in"], activation)
    value_error = (value - minibatch["return"]) ** 2
    if config.clip_value_loss:
        value_clipped = minibatch["value"] + jnp.clip(value - minibatch["value"], -config.clip_eps, config.clip_eps)
        value_error = jnp.maximum(value_error, (value_clipped - minibatch["return"]) ** 2)
    value_loss = jnp.mean(value_error)

    entropy = gaussian_entropy(params.log_std)
    loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy
    kl = jnp.mean(gaussian_kl(minibatch["mean"], old_log_std, mean, params.log_std))
    aux = {
        "loss/policy": policy_loss,
        "loss/value": value_loss,
        "loss/entropy": entropy,
        "loss/total": loss,
        "policy/kl": jax.lax.stop_gradient(kl),
        "policy/clip_frac": jnp.mean((jnp.abs(ratio - 1.0) > config.clip_eps).astype(jnp.float32)),
    }
    return loss, aux


def adapt_lr(config: PPOConfig, lr: jax.Array, kl: jax.Array) -> jax.Array:
    """rsl_rl's rule: lr / 1.5 when KL > 2 desired, lr x 1.5 when 0 < KL < desired / 2, bounded."""
    lr = jnp.where(kl > 2.0 * config.desired_kl, jnp.maximum(lr / 1.5, config.lr_min), lr)
    lr = jnp.where((kl < 0.5 * config.desired_kl) & (kl > 0.0), jnp.minimum(lr * 1.5, config.lr_max), lr)
    return lr


def scheduled_lr(config: PPOConfig, iteration: jax.Array, lr: jax.Array) -> jax.Array:
    """The lr an iteration starts with: carried (adaptive), constant, or linear/cosine in `iteration`."""
    if config.lr_schedule == "adaptive":
        return lr
    if config.lr_schedule == "fixed":
        return jnp.asarray(config.lr, jnp.float32)
    frac = jnp.clip(iteration.astype(jnp.float32) / config.num_iterations, 0.0, 1.0)
    if config.lr_schedule == "linear":
        shape = 1.0 - frac
    else:
        shape = 0.5 * (1.0 + jnp.cos(math.pi * frac))
    return (config.lr_min + (config.lr - config.lr_min) * shape).astype(jnp.float32)


def ppo_update(
    config: PPOConfig,
    optimizer: optax.GradientTransformation,
    params: ActorCriticParams,
    opt_state: Any,
    lr: jax.Array,
    normalizer: Mapping[str, RunningStats],
    transitions: Transition,
    advantages: jax.Array,
    returns: jax.Array,
    key: jax.Array,
    mesh: Mesh | None = None,
) -> tuple[ActorCriticParams, Any, jax.Array, Metrics]:
    """`num_epochs` passes of `num_minibatches` gradient steps over one rollout.

    `advantages`, `returns`: `(T, N)` from `compute_gae` (advantages already
    standardized if the config asks). With the adaptive schedule the lr is
    adjusted before every step from the KL between the behaviour policy and
    the current one on that minibatch.

    Returns the new params, optimizer state, lr and the mean of the loss terms.
    """
    actor_in, critic_in = network_inputs(config, normalizer, transitions.obs)
    batch = {
        "actor_in": actor_in,
        "critic_in": critic_in,
        "action": transitions.action,
        "mean": transitions.mean,
        "log_prob": transitions.log_prob,
        "value": transitions.value,
        "advantage": advantages,
        "return": returns,
    }
    old_log_std = params.log_std

    def minibatch_step(carry, minibatch):
        params, opt_state, lr = carry
        grad_fn = jax.value_and_grad(lambda p: ppo_loss(config, p, minibatch, old_log_std), has_aux=True)
        (_, aux), grads = grad_fn(params)
        if config.lr_schedule == "adaptive":
            lr = adapt_lr(config, lr, aux["policy/kl"])
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, jax.tree_util.tree_map(lambda u: -lr * u, updates))
        params = replicate(params, mesh)
        aux = dict(aux, **{"optim/grad_norm": global_norm(grads)})
        return (params, opt_state, lr), aux

    def epoch(carry, epoch_key):
        shuffled = shard_batch(minibatches(batch, epoch_key, config.num_minibatches), mesh, batch_dim=2)
        return jax.lax.scan(minibatch_step, carry, shuffled)

    (params, opt_state, lr), aux = jax.lax.scan(
        epoch, (params, opt_state, lr), jax.random.split(key, config.num_epochs)
    )
    metrics = {name: jnp.mean(value) for name, value in aux.items()}
    metrics["optim/lr"] = lr
    return params, opt_state, lr, metrics


def update_normalizer(
    config: PPOConfig, normalizer: Mapping[str, RunningStats], transitions: Transition
) -> dict[str, RunningStats]:
    """Merges every observed `(T, N, D)` group of the rollout into the running stats."""
    if not config.normalize_obs:
        return dict(normalizer)
    return {group: update_running_stats(normalizer[group], transitions.obs[group]) for group in normalizer}


def init_train_state(config: PPOConfig, env: Env, key: jax.Array, mesh: Mesh | None = None) -> TrainState:
    """Fresh parameters, optimizer, normalizer and `num_envs` reset envs."""
    obs_sizes, action_size = check_env(env)
    k_params, k_envs, k_loop = jax.random.split(as_raw_key(key), 3)
    params = replicate(init_actor_critic(k_params, config.network, obs_sizes, action_size), mesh)
    envs = init_env_batch(config, env, k_envs, mesh)
    state = envs.state
    return TrainState(
        params=params,
        opt_state=make_optimizer(config).init(params),
        normalizer={group: init_running_stats(size) for group, size in obs_sizes.items()},
        envs=envs,
        key=k_loop,
        iteration=jnp.zeros((), jnp.int32),
        lr=jnp.asarray(config.lr, jnp.float32),
        curriculum=jax.tree_util.tree_map(lambda x: x[0], state.curriculum),
        last_episode_return=jnp.zeros((), jnp.float32),
        last_episode_length=jnp.zeros((), jnp.float32),
    )


def train_iteration(
    config: PPOConfig,
    env: Env,
    ts: TrainState,
    mesh: Mesh | None = None,
    curriculum_fn: CurriculumFn | None = None,
) -> tuple[TrainState, Metrics]:
    """One PPO iteration (see the module docstring); returns the new state and scalar metrics."""
    key, k_rollout, k_update = jax.random.split(ts.key, 3)
    state = ts.envs.state
    curriculum = jax.tree_util.tree_map(
        lambda c, s: jnp.broadcast_to(c.astype(s.dtype), s.shape), ts.curriculum, state.curriculum
    )
    envs = dataclasses.replace(ts.envs, state=shard_batch(dataclasses.replace(state, curriculum=curriculum), mesh))

    envs, transitions = rollout(config, env, ts.params, ts.normalizer, envs, k_rollout, mesh)
    advantages, returns = compute_gae(
        transitions.reward,
        transitions.value,
        transitions.next_value,
        transitions.terminated,
        transitions.truncated,
        config.gamma,
        config.gae_lambda,
    )
    if config.normalize_advantages:
        advantages = (advantages - jnp.mean(advantages)) / (jnp.std(advantages) + 1e-8)

    lr = scheduled_lr(config, ts.iteration, ts.lr)
    params, opt_state, lr, update_metrics = ppo_update(
        config, make_optimizer(config), ts.params, ts.opt_state, lr, ts.normalizer, transitions, advantages,
        returns, k_update, mesh,
    )
    normalizer = replicate(update_normalizer(config, ts.normalizer, transitions), mesh)

    metrics = rollout_metrics(transitions, ts.last_episode_return, ts.last_episode_length)
    metrics.update(update_metrics)
    metrics["policy/std"] = jnp.mean(jnp.exp(params.log_std))
    residual_var = jnp.var(returns - transitions.value)
    metrics["value/explained_variance"] = 1.0 - residual_var / jnp.maximum(jnp.var(returns), 1e-8)
    iteration = ts.iteration + 1
    next_curriculum = end_of_iteration(
        ts.curriculum, curriculum_fn, iteration, config.num_envs * config.num_steps, metrics, transitions.metrics
    )

    ts = TrainState(
        params=params,
        opt_state=opt_state,
        normalizer=normalizer,
        envs=envs,
        key=key,
        iteration=iteration,
        lr=lr,
        curriculum=next_curriculum,
        last_episode_return=metrics["episode/return"],
        last_episode_length=metrics["episode/length"],
    )
    return ts, metrics


def make_train(
    config: PPOConfig,
    env: Env,
    *,
    mesh: Mesh | None = None,
    curriculum_fn: CurriculumFn | None = None,
) -> Callable[[jax.Array], tuple[TrainState, Metrics]]:
    """`train(key) -> (final TrainState, metrics stacked (num_iterations,))`.

    Pure: `jax.jit(train)` compiles the whole run, `jax.vmap(train)` trains
    several seeds at once. `mesh` (default: all local devices) shards the envs.
    """
    mesh = env_mesh() if mesh is None else mesh
    validate_config(config, mesh.size)

    def train(key: jax.Array) -> tuple[TrainState, Metrics]:
        ts = init_train_state(config, env, key, mesh)

        def body(ts, _):
            return train_iteration(config, env, ts, mesh, curriculum_fn)

        return jax.lax.scan(body, ts, None, length=config.num_iterations)

    return train
