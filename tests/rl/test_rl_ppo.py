"""PPO: the toy task is solved; rollout bootstrapping; minibatching; loss and lr rules by hand."""

import dataclasses
import time

import numpy as np
import jax
import jax.numpy as jnp
import pytest

from wbm.rl.batch import EnvBatch
from wbm.rl.checkpoint import mean_action
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.env import episode_returns
from wbm.rl.networks import actor_mean, critic_value, gaussian_log_prob, init_actor_critic
from wbm.rl.normalizer import init_running_stats
from wbm.rl.ppo import (
    adapt_lr,
    make_train,
    minibatches,
    ppo_loss,
    rollout,
    scheduled_lr,
)
from wbm.rl.toy import PointMass, pd_controller, point_mass_ppo_config

# Deterministic (mean-action) return over one 100-step episode of the point mass, averaged over
# 256 envs. Measured here: zero action ~5, the PD reference policy ~74, PPO after 60 iterations ~78-82.
RETURN_THRESHOLD = 65.0


def _tiny_config(**changes) -> PPOConfig:
    base = PPOConfig(
        num_envs=16,
        num_steps=8,
        num_iterations=3,
        num_epochs=2,
        num_minibatches=2,
        network=NetworkConfig(actor_hidden=(16, 16), critic_hidden=(16, 16)),
    )
    return dataclasses.replace(base, **changes)


def _finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating))


@pytest.mark.slow  # ~10 s warm, ~40 s with a cold compilation cache on a busy 2-core CPU
def test_ppo_solves_the_point_mass():
    env = PointMass()
    config = point_mass_ppo_config()
    start = time.perf_counter()
    ts, metrics = jax.jit(make_train(config, env))(jax.random.PRNGKey(0))
    jax.block_until_ready(ts)
    wall = time.perf_counter() - start
    assert _finite(ts.params) and _finite(metrics)

    evaluate = jax.jit(lambda act, k: episode_returns(env, act, k, 256, env.episode_steps), static_argnums=0)
    learned, _ = evaluate(lambda o: mean_action(config, ts.params, ts.normalizer, o), jax.random.PRNGKey(1))
    reference, _ = evaluate(pd_controller, jax.random.PRNGKey(1))
    zero, _ = evaluate(lambda o: jnp.zeros(o["policy"].shape[:-1] + (2,)), jax.random.PRNGKey(1))
    steps = config.num_iterations * config.num_envs * config.num_steps
    print(
        f"\npoint mass: {steps} env steps in {wall:.1f} s (with compile); deterministic return "
        f"{float(learned.mean()):.1f} (PD {float(reference.mean()):.1f}, zero {float(zero.mean()):.1f}); "
        f"last stochastic episode return {float(metrics['episode/return'][-1]):.1f}"
    )
    assert float(learned.mean()) > RETURN_THRESHOLD
    # The training curve rises: the last iterations beat the first ones by a wide margin.
    returns = np.asarray(metrics["episode/return"])
    assert returns[-10:].mean() > returns[1:6].mean() + 40.0


def test_vmap_over_seeds_equals_separate_runs():
    env = PointMass()
    train = make_train(_tiny_config(), env)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    batched, _ = jax.jit(jax.vmap(train))(keys)
    single = jax.jit(train)
    for i in range(2):
        ts, _ = single(keys[i])
        for a, b in zip(jax.tree_util.tree_leaves(ts.params), jax.tree_util.tree_leaves(batched.params)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=1e-4, atol=1e-6)
    a0 = jax.tree_util.tree_leaves(batched.params)[0]
    assert not np.allclose(np.asarray(a0)[0], np.asarray(a0)[1])  # the seeds differ


def test_rollout_bootstraps_from_the_obs_before_reset():
    env = PointMass(episode_steps=5)
    config = _tiny_config(num_envs=4, num_steps=12, num_minibatches=4)
    params = jax.jit(lambda k: init_actor_critic(k, config.network, {"policy": 4, "critic": 6}, 2))(jax.random.PRNGKey(0))
    normalizer = {"policy": init_running_stats(4), "critic": init_running_stats(6)}
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 4))
    envs = EnvBatch(state=state, episode_return=jnp.zeros(4), episode_length=jnp.zeros(4, jnp.int32))
    _, tr = jax.jit(lambda e, k: rollout(config, env, params, normalizer, e, k))(envs, jax.random.PRNGKey(2))

    assert tr.action.shape == (12, 4, 2) and tr.obs["critic"].shape == (12, 4, 6)
    truncated = np.asarray(tr.truncated)
    np.testing.assert_array_equal(truncated, (np.arange(12) % 5 == 4)[:, None].repeat(4, 1))  # 5-step episodes
    value, next_value = np.asarray(tr.value), np.asarray(tr.next_value)
    running = ~truncated[:-1]
    # Within an episode, V(obs the step reached) is the next step's V(obs).
    np.testing.assert_allclose(next_value[:-1][running], value[1:][running], rtol=1e-5, atol=1e-6)
    # After a truncation the next obs is a fresh episode (time left = 1), and next_value is not its value.
    time_left = np.asarray(tr.obs["critic"])[..., 4]
    assert np.all(time_left[1:][~running] == 1.0)
    assert np.all(np.abs(next_value[:-1][~running] - value[1:][~running]) > 1e-6)
    # Episode totals at the done steps are the sums of that episode's rewards.
    rewards = np.asarray(tr.reward)
    np.testing.assert_allclose(np.asarray(tr.episode_return)[4], rewards[0:5].sum(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(tr.episode_return)[9], rewards[5:10].sum(0), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(tr.episode_length)[[4, 9]], 5)


def test_minibatches_deal_a_permutation_of_every_envs_steps():
    T, N, M = 8, 3, 4
    index = jnp.arange(T * N).reshape(T, N)  # sample id = t * N + n
    batch = {"id": index, "vec": jnp.stack([index, -index], axis=-1)}
    mb = minibatches(batch, jax.random.PRNGKey(0), M)
    assert mb["id"].shape == (M, T // M, N) and mb["vec"].shape == (M, T // M, N, 2)
    ids = np.asarray(mb["id"])
    np.testing.assert_array_equal(np.sort(ids.reshape(-1, N), axis=0), np.asarray(index))  # each env: all its steps once
    np.testing.assert_array_equal(ids % N, np.broadcast_to(np.arange(N), ids.shape))  # never crosses envs
    np.testing.assert_array_equal(np.asarray(mb["vec"])[..., 1], -ids)  # leaves shuffled alike
    assert not np.array_equal(ids.reshape(T, N), np.asarray(index))  # actually shuffled
    other = np.asarray(minibatches(batch, jax.random.PRNGKey(1), M)["id"])
    assert not np.array_equal(ids, other)


def test_ppo_loss_clipping_by_hand():
    config = _tiny_config(clip_eps=0.2, value_coef=1.0, entropy_coef=0.0)
    params = jax.jit(lambda k: init_actor_critic(k, config.network, {"policy": 3}, 2))(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 3))
    mean = actor_mean(params, obs, "elu")
    action = mean + 0.3
    log_prob_now = gaussian_log_prob(action, mean, params.log_std)
    value_now = critic_value(params, obs, "elu")
    minibatch = {
        "actor_in": obs,
        "critic_in": obs,
        "action": action,
        "mean": mean,
        "log_prob": log_prob_now + jnp.log(2.0),  # the behaviour policy was twice as likely: ratio 0.5
        "value": value_now - 1.0,
        "return": value_now + 1.0,
    }
    loss_pos, aux = ppo_loss(config, params, {**minibatch, "advantage": jnp.ones(5)}, params.log_std)
    np.testing.assert_allclose(float(aux["loss/policy"]), -0.5, rtol=1e-5)  # min(0.5 A, 0.8 A), A = +1
    _, aux_neg = ppo_loss(config, params, {**minibatch, "advantage": -jnp.ones(5)}, params.log_std)
    np.testing.assert_allclose(float(aux_neg["loss/policy"]), 0.8, rtol=1e-5)  # min(-0.5, -0.8) = -0.8
    # Clipped value: prediction limited to value_old + 0.2 = v - 0.8, error (1.8)^2 > 1^2.
    np.testing.assert_allclose(float(aux["loss/value"]), 1.8**2, rtol=1e-5)
    _, aux_unclipped = ppo_loss(dataclasses.replace(config, clip_value_loss=False), params, {**minibatch, "advantage": jnp.ones(5)}, params.log_std)
    np.testing.assert_allclose(float(aux_unclipped["loss/value"]), 1.0, rtol=1e-5)
    assert float(aux["policy/clip_frac"]) == 1.0
    assert abs(float(aux["policy/kl"])) < 1e-6  # same mean and std as the stored behaviour policy
    np.testing.assert_allclose(float(loss_pos), -0.5 + 1.8**2, rtol=1e-5)


def test_adaptive_and_scheduled_lr_rules():
    c = _tiny_config(desired_kl=0.01, lr_min=1e-5, lr_max=1e-2, lr=1e-3, num_iterations=100)
    lr = jnp.asarray(1e-3)
    np.testing.assert_allclose(float(adapt_lr(c, lr, jnp.asarray(0.05))), 1e-3 / 1.5, rtol=1e-6)
    np.testing.assert_allclose(float(adapt_lr(c, lr, jnp.asarray(0.001))), 1.5e-3, rtol=1e-6)
    for kl in (0.01, 0.02, 0.005, 0.0):  # inside [0.005, 0.02] (edges included) and KL = 0: unchanged
        np.testing.assert_allclose(float(adapt_lr(c, lr, jnp.asarray(kl))), 1e-3, rtol=1e-6)
    np.testing.assert_allclose(float(adapt_lr(c, jnp.asarray(1.2e-5), jnp.asarray(1.0))), 1e-5, rtol=1e-6)
    np.testing.assert_allclose(float(adapt_lr(c, jnp.asarray(8e-3), jnp.asarray(1e-4))), 1e-2, rtol=1e-6)

    it = lambda i: jnp.asarray(i, jnp.int32)  # noqa: E731
    mid = 0.5 * (1e-3 + 1e-5)
    np.testing.assert_allclose(float(scheduled_lr(dataclasses.replace(c, lr_schedule="linear"), it(50), lr)), mid, rtol=1e-5)
    np.testing.assert_allclose(float(scheduled_lr(dataclasses.replace(c, lr_schedule="linear"), it(100), lr)), 1e-5, rtol=1e-5)
    cosine = dataclasses.replace(c, lr_schedule="cosine")
    np.testing.assert_allclose(float(scheduled_lr(cosine, it(0), lr)), 1e-3, rtol=1e-5)
    np.testing.assert_allclose(float(scheduled_lr(cosine, it(50), lr)), mid, rtol=1e-5)
    np.testing.assert_allclose(float(scheduled_lr(cosine, it(25), lr)), 1e-5 + (1e-3 - 1e-5) * 0.5 * (1 + np.cos(np.pi / 4)), rtol=1e-5)
    np.testing.assert_allclose(float(scheduled_lr(dataclasses.replace(c, lr_schedule="fixed"), it(70), jnp.asarray(5.0))), 1e-3, rtol=1e-6)
    np.testing.assert_allclose(float(scheduled_lr(c, it(70), jnp.asarray(5.0))), 5.0)  # adaptive: the carried value
