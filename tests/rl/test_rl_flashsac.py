"""FlashSAC: categorical projection by hand, weight projection, BatchNorm modes, reward relabeling,
n-step windows, held noise, checkpoint resume, and the toy task solved with fewer env steps than PPO."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from wbm.rl import flashsac
from wbm.rl.checkpoint import STATE_FILE, load_checkpoint, load_policy, load_train_state, mean_action, save_checkpoint
from wbm.rl.env import episode_returns
from wbm.rl.flashsac_config import FlashSACConfig, FlashSACNetworkConfig, flashsac_config, validate_flashsac_config
from wbm.rl.flashsac_networks import (
    actor_distribution,
    apply_trunk,
    batch_norm,
    init_bn_stats,
    init_sac,
    init_trunk,
    project_distribution,
    project_weights,
    squashed_sample,
)
from wbm.rl.learner import fill_fresh
from wbm.rl.toy import PointMass, point_mass_flashsac_config


def _tiny(**changes) -> FlashSACConfig:
    base = FlashSACConfig(
        num_envs=4,
        num_steps=5,
        num_iterations=10,
        updates_per_collection=2,
        batch_size=8,
        buffer_capacity=4 * 40,
        learning_starts=4 * 6,
        precision="fp32",
        network=FlashSACNetworkConfig(actor_width=8, critic_width=8, num_atoms=11),
    )
    return dataclasses.replace(base, **changes)


# ---------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------


def test_categorical_projection_hand_computed():
    support = jnp.asarray([-1.0, 0.0, 1.0])
    probs = jnp.asarray([0.2, 0.3, 0.5])
    # r = 0.5, discount 0.5: targets 0.5 + 0.5 z = [0, 0.5, 1.0]
    # mass 0.2 at 0 -> atom 0; 0.3 at 0.5 -> half to atoms 0 and 1; 0.5 at 1 -> atom 1 (index 2)
    out = project_distribution(probs, 0.5 + 0.5 * support, support)
    np.testing.assert_allclose(np.asarray(out), [0.0, 0.2 + 0.15, 0.15 + 0.5], atol=1e-6)
    # targets beyond the support are clipped onto its ends: r = 3 puts everything on the top atom
    np.testing.assert_allclose(np.asarray(project_distribution(probs, 3.0 + support, support)), [0, 0, 1], atol=1e-6)
    # r = -0.25, discount 1: [-1.25, -0.25, 0.75] -> [0.2 + 0.075, 0.225 + 0.125, 0.375]
    out = project_distribution(probs, -0.25 + support, support)
    np.testing.assert_allclose(np.asarray(out), [0.275, 0.35, 0.375], atol=1e-6)
    assert abs(float(out.sum()) - 1.0) < 1e-6


def test_weight_projection_matches_upstream():
    net = FlashSACNetworkConfig(actor_width=8, critic_width=8)
    params, _ = init_sac(jax.random.PRNGKey(0), net, 5, 7, 3)
    # an "Adam step" that scales and perturbs every leaf
    bumped = jax.tree_util.tree_map(lambda x: 3.0 * x + 0.1, params)
    actor = project_weights(bumped.actor)
    critic = jax.vmap(project_weights)(bumped.critic)
    one_critic = jax.tree_util.tree_map(lambda x: x[1], critic)
    for t in (actor.trunk, one_critic.trunk):
        for w in (t.embed, *(b["up"] for b in t.blocks), *(b["down"] for b in t.blocks)):
            np.testing.assert_allclose(np.linalg.norm(np.asarray(w), axis=0), 1.0, rtol=1e-5)
        # each BatchNorm's scale and bias together: |scale|^2 + |bias|^2 = features
        pairs = [(t.in_scale, t.in_bias)] + [(b[f"{k}_scale"], b[f"{k}_bias"]) for b in t.blocks for k in ("up", "down")]
        for scale, bias in pairs:
            sq = np.sum(np.square(np.asarray(scale))) + np.sum(np.square(np.asarray(bias)))
            np.testing.assert_allclose(sq, scale.shape[-1], rtol=1e-5)
        np.testing.assert_allclose(np.linalg.norm(np.asarray(t.out_scale)), math.sqrt(t.out_scale.shape[-1]), rtol=1e-5)
    # the projection keeps the pair's direction (the bias is rescaled with the scale, not left alone)
    b0, p0 = bumped.actor.trunk.blocks[0], actor.trunk.blocks[0]
    ratio = np.asarray(p0["up_bias"]) / np.asarray(b0["up_bias"])
    np.testing.assert_allclose(ratio, np.asarray(p0["up_scale"]) / np.asarray(b0["up_scale"]), rtol=1e-5)
    assert not np.allclose(ratio, 1.0)
    # heads: the matrices projected (critic `w`, actor `dir`), biases and the actor's gains free
    np.testing.assert_allclose(np.linalg.norm(np.asarray(one_critic.head["w"]), axis=0), 1.0, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(actor.head["dir"]), axis=0), 1.0, rtol=1e-5)
    for k in ("gain", "b"):
        np.testing.assert_array_equal(np.asarray(actor.head[k]), np.asarray(bumped.actor.head[k]))
    assert not np.allclose(np.linalg.norm(np.asarray(bumped.actor.trunk.embed), axis=0), 1.0)


def test_residual_block_normalizes_after_both_matrices_and_the_actor_starts_at_init_std():
    net = FlashSACNetworkConfig(actor_width=8, critic_width=8, num_blocks=1, init_std=0.05, log_std_min=-12.3, log_std_max=-0.3)
    params, stats = init_sac(jax.random.PRNGKey(0), net, 5, 7, 3)
    x = jax.random.normal(jax.random.PRNGKey(1), (32, 5)) * 3.0 + 1.0
    t = params.actor.trunk
    h, _ = apply_trunk(t, stats.actor, x, True, 0.01)
    # by hand: h0 = BN(x) embed; h1 = h0 + relu(BN(relu(BN(h0 up)) down)); RMSNorm
    def bn(z):
        z = np.asarray(z)
        return (z - z.mean(0)) / np.sqrt(z.var(0) + 1e-5)
    h0 = bn(x) @ np.asarray(t.embed)
    b = t.blocks[0]
    h1 = h0 + np.maximum(bn(np.maximum(bn(h0 @ np.asarray(b["up"])), 0.0) @ np.asarray(b["down"])), 0.0)
    h1 = h1 / np.sqrt(np.mean(h1**2, axis=-1, keepdims=True) + 1e-6)
    np.testing.assert_allclose(np.asarray(h), h1, rtol=1e-4, atol=1e-5)
    # the zero-gain head: mean 0 and std exactly init_std for every state
    mean, log_std, _ = actor_distribution(params.actor, stats.actor, x, net, False)
    np.testing.assert_array_equal(np.asarray(mean), 0.0)
    np.testing.assert_allclose(np.exp(np.asarray(log_std)), 0.05, rtol=1e-5)
    # the bounds bind: a huge raw log-std gives at most exp(log_std_max)
    big = dataclasses.replace(params.actor, head=dict(params.actor.head, b=params.actor.head["b"] + 100.0))
    _, log_std, _ = actor_distribution(big, stats.actor, x, net, False)
    np.testing.assert_allclose(np.asarray(log_std), -0.3, atol=1e-5)
    # the upstream head (no gains): state-dependent mean and std from the start, std centred on init_std
    up = dataclasses.replace(net, actor_head="upstream")
    params, stats = init_sac(jax.random.PRNGKey(0), up, 5, 7, 3)
    assert "gain" not in params.actor.head
    mean, log_std, _ = actor_distribution(params.actor, stats.actor, x, up, False)
    assert np.std(np.asarray(mean)) > 0.1 and np.std(np.asarray(log_std)) > 0.1
    with pytest.raises(ValueError, match="actor_head"):
        validate_flashsac_config(FlashSACConfig(network=dataclasses.replace(net, actor_head="gained")))
    with pytest.raises(ValueError, match="init_std"):
        validate_flashsac_config(FlashSACConfig(network=dataclasses.replace(net, init_std=1.0)))  # above exp(-0.3)


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_sharpa_recipe_bounds_the_std_and_moves_the_residual_mean_at_a_tenth_of_the_lr():
    recipe = flashsac_config()
    assert recipe.network.log_std_max == pytest.approx(math.log(0.15)) and recipe.residual_mean_lr_scale == 0.1
    validate_flashsac_config(recipe)  # the initial std 0.1 lies inside (e^-10, 0.15)
    params, stats = init_sac(jax.random.PRNGKey(0), dataclasses.replace(recipe.network, actor_width=8, critic_width=8), 5, 7, 3)
    x = jax.random.normal(jax.random.PRNGKey(1), (16, 5))
    big = dataclasses.replace(params.actor, head=dict(params.actor.head, b=params.actor.head["b"] + 100.0))
    _, log_std, _ = actor_distribution(big, stats.actor, x, recipe.network, False)
    np.testing.assert_allclose(np.exp(np.asarray(log_std)), 0.15, rtol=1e-5)
    # one actor update from the same state at scale 1 and 0.1: only the mean half of the residual head's gains
    # and biases moves 10x less; its directions, the log-std half and the trunk move the same
    env = PointMass(episode_steps=7)
    cfg = _tiny(learning_starts=10**9)
    ts = _collect(cfg, env, 8)
    ts = dataclasses.replace(ts, params=dataclasses.replace(ts.params, actor=dataclasses.replace(
        ts.params.actor, head=dict(ts.params.actor.head, gain=jnp.full((4,), 0.3)))))  # off zero: directions get gradients
    weights, scale, key = flashsac.term_weights(ts.curriculum, env.reward_terms), jnp.ones(()), jax.random.PRNGKey(5)
    moved = {}
    for s in (1.0, 0.1):
        new, _ = flashsac.update_step(dataclasses.replace(cfg, residual_mean_lr_scale=s), ts, key, weights, scale, 2)
        moved[s] = jax.tree_util.tree_map(lambda a, b: np.asarray(a - b), new.params.actor, ts.params.actor)
    for name in ("gain", "b"):
        full, slow = moved[1.0].head[name], moved[0.1].head[name]
        assert np.all(np.abs(full[:2]) > 1e-6)
        # atol: float32 rounding of the differences (ulp of 0.3 ~3e-8)
        np.testing.assert_allclose(slow[:2], 0.1 * full[:2], rtol=1e-4, atol=6e-8)
        np.testing.assert_allclose(slow[2:], full[2:], rtol=1e-5, atol=6e-8)
    np.testing.assert_allclose(moved[0.1].head["dir"], moved[1.0].head["dir"], rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(moved[0.1].trunk.embed, moved[1.0].trunk.embed, rtol=1e-4, atol=1e-8)
    with pytest.raises(ValueError, match="residual_mean_lr_scale"):
        validate_flashsac_config(dataclasses.replace(cfg, residual_mean_lr_scale=0.0))


def test_batch_norm_train_and_eval_modes():
    x = jax.random.normal(jax.random.PRNGKey(0), (64, 3)) * jnp.asarray([2.0, 0.5, 1.0]) + jnp.asarray([1.0, -3.0, 0.0])
    stats = init_bn_stats(3)
    one, zero = jnp.ones(3), jnp.zeros(3)
    y, new = batch_norm(x, one, zero, stats, True, 0.01)
    np.testing.assert_allclose(np.asarray(y.mean(0)), 0.0, atol=1e-5)  # batch moments
    np.testing.assert_allclose(np.asarray(y.std(0)), 1.0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(new["mean"]), 0.01 * np.asarray(x.mean(0)), rtol=1e-5)
    # the running variance is the unbiased one (x B / (B - 1)), as torch and the release keep it
    np.testing.assert_allclose(np.asarray(new["var"]), 0.99 + 0.01 * np.asarray(x.var(0)) * 64 / 63, rtol=1e-5)
    y_eval, same = batch_norm(x, one, zero, new, False, 0.01)  # running moments, unchanged
    expect = (np.asarray(x) - np.asarray(new["mean"])) / np.sqrt(np.asarray(new["var"]) + 1e-5)
    np.testing.assert_allclose(np.asarray(y_eval), expect, rtol=1e-5, atol=1e-6)
    assert same is new
    # eval mode is per-sample: the output of one row does not depend on the others
    params, tstats = init_trunk(jax.random.PRNGKey(1), 3, 8, FlashSACNetworkConfig())
    full, _ = apply_trunk(params, tstats, x, False, 0.01)
    single, _ = apply_trunk(params, tstats, x[:1], False, 0.01)
    np.testing.assert_allclose(np.asarray(full[:1]), np.asarray(single), rtol=1e-5, atol=1e-6)
    train_full, _ = apply_trunk(params, tstats, x, True, 0.01)
    train_half, _ = apply_trunk(params, tstats, x[:32], True, 0.01)
    assert not np.allclose(np.asarray(train_full[:1]), np.asarray(train_half[:1]), atol=1e-4)
    # BatchNorm off (FlashSACNetworkConfig.batch_norm): per-sample in both modes, statistics untouched, and
    # train mode equals eval mode even with statistics far from the batch's
    skewed = jax.tree_util.tree_map(lambda s: s + 3.0, tstats)
    off_train, off_stats = apply_trunk(params, skewed, x, True, 0.01, use_batch_norm=False)
    off_eval, _ = apply_trunk(params, tstats, x[:1], False, 0.01, use_batch_norm=False)
    np.testing.assert_allclose(np.asarray(off_train[:1]), np.asarray(off_eval), rtol=1e-5, atol=1e-6)
    for a, b in zip(jax.tree_util.tree_leaves(off_stats), jax.tree_util.tree_leaves(skewed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    on_eval, _ = apply_trunk(params, skewed, x[:1], False, 0.01)
    assert not np.allclose(np.asarray(off_eval), np.asarray(on_eval), atol=1e-3)  # the switch does switch


def test_squashed_log_prob_matches_a_change_of_variables():
    mean, log_std = jnp.asarray([[0.3, -0.2]]), jnp.log(jnp.asarray([[0.5, 0.2]]))
    noise = jnp.asarray([[0.7, -1.1]])
    action, log_prob = squashed_sample(mean, log_std, noise, 2.0)
    u = mean + jnp.exp(log_std) * noise
    gauss = jax.scipy.stats.norm.logpdf(u, mean, jnp.exp(log_std)).sum()
    jac = jnp.log(2.0 * (1.0 - jnp.tanh(u) ** 2)).sum()  # d action / d u = 2 (1 - tanh^2)
    np.testing.assert_allclose(float(log_prob[0]), float(gauss - jac), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(action), 2.0 * np.tanh(np.asarray(u)), rtol=1e-6)


def test_target_entropy_formula():
    cfg = FlashSACConfig(target_sigma=0.1, action_scale=10.0)
    expect = 0.5 * 56 * math.log(2 * math.pi * math.e * 0.01) + 56 * math.log(10.0)
    assert abs(flashsac.target_entropy(cfg, 56) - expect) < 1e-9


def test_hold_lengths_follow_the_truncated_zeta():
    cfg = FlashSACConfig(noise_max_hold=16, noise_zeta=2.0)
    lengths = np.asarray(flashsac.sample_hold(jax.random.PRNGKey(0), cfg, (200_000,)))
    assert lengths.min() == 1 and lengths.max() == 16
    p = 1.0 / np.arange(1, 17) ** 2
    p /= p.sum()
    freq = np.bincount(lengths, minlength=17)[1:] / lengths.size
    np.testing.assert_allclose(freq, p, atol=3e-3)


def test_loss_scale_grows_and_halves():
    cfg = FlashSACConfig(loss_scale_period=3)
    ls = flashsac.LossScale(scale=jnp.asarray(8.0), good_steps=jnp.asarray(0, jnp.int32))
    for _ in range(3):
        ls = flashsac.next_loss_scale(cfg, ls, jnp.asarray(True), True)
    assert float(ls.scale) == 16.0 and int(ls.good_steps) == 0
    ls = flashsac.next_loss_scale(cfg, ls, jnp.asarray(False), True)
    assert float(ls.scale) == 8.0 and int(ls.good_steps) == 0
    # a skipped step keeps the parameters and the optimizer state
    import optax

    adam = optax.scale_by_adam()
    p = jnp.ones(3)
    state = adam.init(p)
    new_p, new_state = flashsac.adam_step(adam, jnp.full(3, jnp.nan), state, p, 0.1, jnp.asarray(False))
    np.testing.assert_array_equal(np.asarray(new_p), 1.0)
    assert int(new_state.count) == 0


# ---------------------------------------------------------------------------
# Replay
# ---------------------------------------------------------------------------


def _collect(cfg, env, steps, key=0):
    init = jax.jit(lambda k: flashsac.init_train_state(cfg, env, k))
    step = jax.jit(lambda s: flashsac.collect_step(cfg, env, s)[0])
    ts = init(jax.random.PRNGKey(key))
    for _ in range(steps):
        ts = step(ts)
    return ts


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_relabeling_equals_recomputing_the_rewards_with_new_weights():
    env = PointMass(episode_steps=7)
    cfg = _tiny(learning_starts=10**9)  # collect only
    ts = _collect(cfg, env, 12)
    buf = ts.buffer
    new_cur = dict(env.default_curriculum(), **{"w/reach": jnp.asarray(3.0), "w/effort": jnp.asarray(0.5), "w/exit": jnp.asarray(-2.0)})
    weights = flashsac.term_weights(new_cur, env.reward_terms)
    relabeled = flashsac.relabel(buf.base_reward, buf.terms, weights)  # (C, N)

    # Recompute: re-collect with the same key and the new weights in the curriculum (the weights
    # change neither the resets nor the actions of an actor that is not updated): the env's own rewards.
    def with_weights(ts0):
        cur = dict(ts0.curriculum, **{k: new_cur[k] for k in ("w/reach", "w/effort", "w/exit")})
        return dataclasses.replace(ts0, curriculum=cur, envs=dataclasses.replace(ts0.envs, state=dataclasses.replace(
            ts0.envs.state, curriculum=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (cfg.num_envs,)), cur)
        )))

    ts2 = with_weights(jax.jit(lambda k: flashsac.init_train_state(cfg, env, k))(jax.random.PRNGKey(0)))
    step = jax.jit(lambda s: flashsac.collect_step(cfg, env, s))
    rewards = []
    for _ in range(12):
        ts2, (steps, _) = step(ts2)
        rewards.append(np.asarray(steps.reward))
    rewards = np.stack(rewards)  # (12, N)
    np.testing.assert_array_equal(np.asarray(ts2.buffer.action[:12]), np.asarray(buf.action[:12]))  # same actions
    np.testing.assert_allclose(np.asarray(relabeled[:12]), rewards, rtol=1e-5, atol=1e-6)
    # and the old weights give back the collected rewards, which differ from the new ones
    old = flashsac.relabel(buf.base_reward, buf.terms, flashsac.term_weights(ts.curriculum, env.reward_terms))
    assert not np.allclose(np.asarray(old[:12]), rewards, atol=1e-3)


def test_fp16_replay_observations_halve_the_buffer_and_sample_float32_within_rounding():
    sizes = {"policy": 5, "critic": 7}
    cfg32, cfg16 = _tiny(), _tiny(replay_obs_dtype="float16")
    b32, b16 = (flashsac.init_buffer(c, sizes, 2, 3) for c in (cfg32, cfg16))
    assert b16.obs["policy"].dtype == jnp.float16 and b16.next_obs["critic"].dtype == jnp.float16
    assert b16.action.dtype == jnp.float32 and b32.obs["policy"].dtype == jnp.float32
    # C x N = 40 x 4 slots; obs and next_obs of 5 + 7 values lose 2 of their 4 bytes each
    saved = flashsac.buffer_bytes(cfg32, sizes, 2, 3) - flashsac.buffer_bytes(cfg16, sizes, 2, 3)
    assert saved == 40 * 4 * 2 * (5 + 7) * 2
    rng = np.random.default_rng(0)
    for t in range(10):
        obs = {g: jnp.asarray(rng.normal(0.0, 30.0, (4, d)), jnp.float32) for g, d in sizes.items()}
        nxt = jax.tree_util.tree_map(lambda x: x + 1.0, obs)
        args = (obs, nxt, jnp.zeros((4, 2)), jnp.zeros(4), jnp.zeros((4, 3)), jnp.zeros(4, bool), jnp.zeros(4, bool))
        b32, b16 = flashsac.buffer_insert(b32, *args), flashsac.buffer_insert(b16, *args)
    key, w, one = jax.random.PRNGKey(3), jnp.zeros(3), jnp.ones(())
    s32, s16 = flashsac.sample_batch(cfg32, b32, key, w, one), flashsac.sample_batch(cfg16, b16, key, w, one)
    for g in sizes:
        for a, b in ((s16.obs[g], s32.obs[g]), (s16.next_obs[g], s32.next_obs[g])):
            assert a.dtype == jnp.float32
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2.0**-11, atol=0)  # fp16: 11 significant bits
            assert not np.array_equal(np.asarray(a), np.asarray(b))  # stored rounded, not at full precision
    with pytest.raises(ValueError, match="replay_obs_dtype"):
        validate_flashsac_config(_tiny(replay_obs_dtype="bfloat16"))
    if jax.default_backend() == "cpu":
        assert flashsac.replay_obs_dtype(_tiny(replay_obs_dtype="auto")) == jnp.float32  # default off on the CPU


def test_n_step_window_stops_at_episode_end():
    cfg = _tiny(n_step=3, gamma=0.5, batch_size=64)
    C, N = 6, 1
    buf = flashsac.init_buffer(dataclasses.replace(cfg, num_envs=1, buffer_capacity=C), {"policy": 1}, 1, 0)
    rewards = [1.0, 2.0, 4.0, 8.0, 16.0]
    done = [False, True, False, False, False]
    term = [False, True, False, False, False]
    for t in range(5):
        o = jnp.full((N, 1), float(t))
        buf = flashsac.buffer_insert(
            buf, {"policy": o}, {"policy": o + 0.5}, jnp.zeros((N, 1)), jnp.full((N,), rewards[t]), jnp.zeros((N, 0)),
            jnp.full((N,), term[t]), jnp.full((N,), done[t]),
        )
    batch = flashsac.sample_batch(dataclasses.replace(cfg, num_envs=1), buf, jax.random.PRNGKey(0), jnp.zeros(0), jnp.asarray(2.0))
    obs = np.asarray(batch.obs["policy"][:, 0]).astype(int)
    assert set(obs) == {0, 1, 2}  # complete windows only: starts 0..size - n
    expect = {
        0: (0.5 * (1 + 0.5 * 2), 1.5, 0.0),  # ends at step 1 (terminated): no bootstrap
        1: (0.5 * 2, 1.5, 0.0),
        2: (0.5 * (4 + 0.5 * 8 + 0.25 * 16), 4.5, 0.125),  # full window, discount 0.5^3
    }
    for i, o in enumerate(obs):
        r, nxt, disc = expect[o]
        assert abs(float(batch.reward[i]) - r) < 1e-6
        assert float(batch.next_obs["policy"][i, 0]) == nxt
        assert abs(float(batch.discount[i]) - disc) < 1e-7
    # a window cut by a truncation bootstraps with gamma^n whatever its length (upstream's n-step buffer)
    trunc = flashsac.init_buffer(dataclasses.replace(cfg, num_envs=1, buffer_capacity=C), {"policy": 1}, 1, 0)
    for t in range(3):
        o = jnp.full((N, 1), float(t))
        trunc = flashsac.buffer_insert(
            trunc, {"policy": o}, {"policy": o + 0.5}, jnp.zeros((N, 1)), jnp.full((N,), rewards[t]), jnp.zeros((N, 0)),
            jnp.zeros((N,), bool), jnp.full((N,), t == 0),
        )
    batch = flashsac.sample_batch(dataclasses.replace(cfg, num_envs=1), trunc, jax.random.PRNGKey(0), jnp.zeros(0), jnp.asarray(1.0))
    assert set(np.asarray(batch.obs["policy"][:, 0]).astype(int)) == {0}
    np.testing.assert_allclose(np.asarray(batch.reward), 1.0)  # the reward stops at the truncation
    np.testing.assert_allclose(np.asarray(batch.next_obs["policy"][:, 0]), 0.5)
    np.testing.assert_allclose(np.asarray(batch.discount), 0.125, rtol=1e-6)  # 0.5^3, not 0.5^1


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_exploration_noise_is_held():
    cfg = _tiny(learning_starts=10**9)
    env = PointMass()
    ts = jax.jit(lambda k: flashsac.init_train_state(cfg, env, k))(jax.random.PRNGKey(0))
    step = jax.jit(lambda s: flashsac.collect_step(cfg, env, s)[0])
    noises, holds = [np.asarray(ts.noise)], [np.asarray(ts.hold)]
    for _ in range(20):
        ts = step(ts)
        noises.append(np.asarray(ts.noise))
        holds.append(np.asarray(ts.hold))
    assert holds[0].shape == ()  # one hold for all envs (upstream and the release)
    redraws = 0
    for t in range(1, 21):
        if holds[t - 1] > 0:  # the hold still runs: every env keeps its draw
            np.testing.assert_array_equal(noises[t], noises[t - 1])
        else:  # every env redraws at once
            redraws += 1
            assert np.all(np.any(noises[t] != noises[t - 1], axis=-1))
    assert redraws >= 2
    # one draw per env and dimension, not one shared value
    assert len(np.unique(np.round(noises[-1], 6))) == noises[-1].size


# ---------------------------------------------------------------------------
# Updates
# ---------------------------------------------------------------------------


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_update_step_normalizes_over_current_and_next_and_decays_lr_over_the_plan():
    env = PointMass(episode_steps=7)
    cfg = _tiny(learning_starts=10**9)  # collect only; the update is called by hand
    ts = _collect(cfg, env, 8)
    total = 8  # critic updates the plan holds
    ts = dataclasses.replace(ts, updates=jnp.asarray(4, jnp.int32),
                             planned_env_steps=jnp.asarray(total * cfg.num_envs / cfg.updates_per_collection, jnp.float32))
    weights, scale = flashsac.term_weights(ts.curriculum, env.reward_terms), jnp.ones(())
    key = jax.random.PRNGKey(5)
    batch = flashsac.sample_batch(cfg, ts.buffer, jax.random.split(key, 3)[0], weights, scale)  # update_step's batch
    groups = (("x", (0,)), ("y", (1,)))
    new, m = flashsac.update_step(cfg, ts, key, weights, scale, 2, groups)
    rate = cfg.network.bn_rate

    def moved(old, batch_mean):
        return (1.0 - rate) * np.asarray(old) + rate * np.asarray(batch_mean)

    # the actor's input BatchNorm ran over [s; s'] (update 4 is an actor update: 4 % 2 == 0)
    pol = np.concatenate([np.asarray(batch.obs["policy"]), np.asarray(batch.next_obs["policy"])])
    np.testing.assert_allclose(np.asarray(new.normalizer.actor.inputs["mean"]), moved(ts.normalizer.actor.inputs["mean"], pol.mean(0)), rtol=1e-5, atol=1e-6)
    # both critics' input BatchNorm ran over [(s, a); (s', a')]: the observation columns show it
    crit = np.concatenate([np.asarray(batch.obs["critic"]), np.asarray(batch.next_obs["critic"])])
    got = np.asarray(new.normalizer.critic.inputs["mean"])[:, :6]
    np.testing.assert_allclose(got, moved(ts.normalizer.critic.inputs["mean"][:, :6], crit.mean(0)), rtol=1e-5, atol=1e-6)
    assert not np.allclose(got, moved(ts.normalizer.critic.inputs["mean"][:, :6], np.asarray(batch.obs["critic"]).mean(0)), atol=1e-6)
    # the action columns of the concatenation: the buffer's actions and the updated actor's a' (not a alone)
    a_only = moved(ts.normalizer.critic.inputs["mean"][:, 6:], np.asarray(batch.action).mean(0))
    assert not np.allclose(np.asarray(new.normalizer.critic.inputs["mean"])[:, 6:], a_only, atol=1e-7)
    # cosine over the plan: the critic's step 4 of 8 is halfway; the actor's clock is at its step 2 of 8
    half = cfg.lr_min + (cfg.lr - cfg.lr_min) * 0.5
    np.testing.assert_allclose(float(new.lr), half, rtol=1e-6)
    np.testing.assert_allclose(float(m["optim/actor_lr"]), cfg.lr_min + (cfg.lr - cfg.lr_min) * 0.5 * (1 + math.cos(math.pi * 2 / 8)), rtol=1e-6)
    # the temperature moves against the entropy gap (loss alpha (H - H*))
    gap = float(m["policy/entropy"]) - flashsac.target_entropy(cfg, 2)
    assert np.sign(float(new.log_alpha - ts.log_alpha)) == -np.sign(gap)
    # the std per action group: the groups' means of the per-dimension std
    assert np.isfinite(float(m["policy/std/x"])) and np.isfinite(float(m["policy/std/y"]))
    np.testing.assert_allclose(0.5 * (float(m["policy/std/x"]) + float(m["policy/std/y"])), float(m["policy/std"]), rtol=1e-5)
    # past the plan the lr stays at lr_min
    late, _ = flashsac.update_step(cfg, dataclasses.replace(ts, updates=jnp.asarray(40, jnp.int32)), key, weights, scale, 2)
    np.testing.assert_allclose(float(late.lr), cfg.lr_min, rtol=1e-6)


def test_action_groups_merge_the_layout_by_kind():
    class Sharpa:
        def action_layout(self):
            return {"left_wrist_pos": (0, 3), "left_wrist_rot": (3, 6), "right_wrist_pos": (6, 9),
                    "right_wrist_rot": (9, 12), "left_fingers": (12, 34), "right_fingers": (34, 56)}

    class G1:
        def action_layout(self):
            return {"body": (0, 29), "fingers": (29, 43)}

    groups = dict(flashsac.action_groups(Sharpa()))
    assert set(groups) == {"wrists", "fingers"}
    assert groups["wrists"] == tuple(range(12)) and groups["fingers"] == tuple(range(12, 56))
    assert dict(flashsac.action_groups(G1())) == {"body": tuple(range(29)), "fingers": tuple(range(29, 43))}
    assert flashsac.action_groups(PointMass()) == ()


# ---------------------------------------------------------------------------
# Checkpoints and resume
# ---------------------------------------------------------------------------


def _iterate(cfg, env):
    return jax.jit(lambda s: flashsac.train_iteration(cfg, env, s))


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_resume_equals_an_uninterrupted_run(tmp_path):
    env = PointMass(episode_steps=9)
    cfg = _tiny()
    init = jax.jit(lambda k: flashsac.init_train_state(cfg, env, k))
    it = _iterate(cfg, env)
    ts = init(jax.random.PRNGKey(3))
    for _ in range(3):  # past the warm-up: updates are running
        ts, _ = it(ts)
    assert int(ts.updates) > 0
    sizes, A = {"policy": 4, "critic": 6}, 2
    save_checkpoint(tmp_path / "full", cfg, ts, obs_sizes=sizes, action_size=A, include_replay=True)
    save_checkpoint(tmp_path / "small", cfg, ts, obs_sizes=sizes, action_size=A)
    uninterrupted = [ts]
    for _ in range(3):
        uninterrupted.append(it(uninterrupted[-1])[0])

    template = jax.eval_shape(init, jax.random.PRNGKey(3))
    resumed = jax.device_put(load_train_state(tmp_path / "full", template))
    for k in range(3):
        resumed, _ = it(resumed)
        for a, b in zip(jax.tree_util.tree_leaves(resumed), jax.tree_util.tree_leaves(uninterrupted[k + 1])):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

    # Without the buffer (the default): everything else restored exactly, an empty buffer refills
    # through the warm-up, during which nothing is updated.
    small = load_train_state(tmp_path / "small", template)
    assert small.buffer is None
    small = fill_fresh(jax.device_put(small), init(jax.random.PRNGKey(99)))
    assert int(small.buffer.size) == 0
    for a, b in zip(jax.tree_util.tree_leaves(small.params), jax.tree_util.tree_leaves(ts.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    after, _ = it(small)
    assert int(after.updates) == int(ts.updates)  # 5 x 4 = 20 transitions < warm-up 24: still refilling
    after, _ = it(after)
    assert int(after.updates) > int(ts.updates)

    # A checkpoint written before the lr anchor existed loads with a fresh run's anchor, under which its lr
    # schedule is the one it trained with (wbm.rl.flashsac.FlashSACState.FILLED_ON_LOAD).
    state_file = tmp_path / "small" / STATE_FILE
    saved = load_file(str(state_file))
    old = {k: v for k, v in saved.items() if not k.startswith("lr_anchor/")}
    assert len(old) == len(saved) - 2
    save_file(old, str(state_file))
    aged = load_train_state(tmp_path / "small", template)
    assert float(aged.lr_anchor.fraction) == 0.0 and int(aged.lr_anchor.updates) == 0
    assert aged.lr_anchor.updates.dtype == np.int32
    np.testing.assert_array_equal(np.asarray(aged.updates), np.asarray(small.updates))


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_checkpoint_policy_round_trip(tmp_path):
    env = PointMass()
    cfg = _tiny()
    ts = _collect(cfg, env, 2)
    path = save_checkpoint(tmp_path / "c", cfg, ts, obs_sizes={"policy": 4, "critic": 6}, action_size=2, metadata={"x": 1})
    ckpt = load_checkpoint(path)
    assert ckpt.config == cfg and ckpt.metadata == {"x": 1}
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, 4))
    policy = load_policy(path)
    expect = mean_action(cfg, ts.params, ts.normalizer, obs)
    np.testing.assert_allclose(np.asarray(policy(obs)), np.asarray(expect), rtol=1e-6)
    assert np.all(np.abs(np.asarray(expect)) <= cfg.action_scale)
    # The policy file is the actor: at the recipe's widths the twin critics are 4x its size, and a GPU run's
    # bundle of policies must fit what a call hands back (the critics stay in the train state).
    names = load_file(str(path / "policy.safetensors")).keys()
    assert names and all(n.startswith(("params/actor/", "normalizer/actor/")) for n in names)
    assert any(k.startswith("params/critic/") for k in load_file(str(path / "train_state.safetensors")))


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="buffer_capacity"):
        validate_flashsac_config(FlashSACConfig(num_envs=4096, buffer_capacity=4096 * 3, n_step=3))
    with pytest.raises(ValueError, match="precision"):
        validate_flashsac_config(FlashSACConfig(precision="bf16"))


# ---------------------------------------------------------------------------
# Learning: the toy task with at least 4x fewer env steps than PPO
# ---------------------------------------------------------------------------

# Deterministic return over one 100-step episode of the point mass, 256 envs (as the PPO test).
RETURN_THRESHOLD = 65.0
EVAL_ENVS = 256


def _steps_to_threshold(init, iterate, act, steps_per_iteration: int, max_iterations: int, every: int):
    env = PointMass()
    evaluate = jax.jit(lambda ts, k: episode_returns(env, lambda o: act(ts, o), k, EVAL_ENVS, env.episode_steps)[0].mean())
    ts = init(jax.random.PRNGKey(0))
    history = []
    for i in range(1, max_iterations + 1):
        ts, _ = iterate(ts)
        jax.block_until_ready(ts)  # one executable at a time (the CPU client has hung running two at once)
        if i % every == 0:
            ret = float(evaluate(ts, jax.random.PRNGKey(1)))
            history.append((i * steps_per_iteration, ret))
            if ret > RETURN_THRESHOLD:
                return i * steps_per_iteration, history
    return None, history


@pytest.mark.slow  # ~3.5 min on a 2-core CPU (both learners compile and train to the threshold)
def test_flashsac_solves_the_point_mass_with_fewer_env_steps_than_ppo():
    """The hang this test used to show on the 2-core host (blocked forever in `block_until_ready`) was the
    twin critics' vmapped orthogonal init (batched CPU QRs waiting on each other); the init is vmap-safe now
    (`wbm.rl.networks.orthogonal_init`, `tests/rl/test_orthogonal_init.py`)."""
    from wbm.rl import ppo
    from wbm.rl.toy import point_mass_ppo_config

    env = PointMass()
    pcfg = point_mass_ppo_config()
    ppo_steps, ppo_hist = _steps_to_threshold(
        jax.jit(lambda k: ppo.init_train_state(pcfg, env, k)),
        jax.jit(lambda s: ppo.train_iteration(pcfg, env, s)),
        lambda ts, o: mean_action(pcfg, ts.params, ts.normalizer, o),
        pcfg.num_envs * pcfg.num_steps, 2 * pcfg.num_iterations, 1,  # evaluated every iteration (3,072 env steps)
    )
    scfg = point_mass_flashsac_config()
    assert scfg.network.batch_norm  # the release's networks, BatchNorm on (issue 27)
    sac_steps, sac_hist = _steps_to_threshold(
        jax.jit(lambda k: flashsac.init_train_state(scfg, env, k)),
        jax.jit(lambda s: flashsac.train_iteration(scfg, env, s)),
        lambda ts, o: mean_action(scfg, ts.params, ts.normalizer, o),
        scfg.num_envs * scfg.num_steps, 30_000 // (scfg.num_envs * scfg.num_steps), 2,  # every 400 env steps
    )
    print(f"\nenv steps to a deterministic return of {RETURN_THRESHOLD}: PPO {ppo_steps}, FlashSAC {sac_steps}")
    print(f"PPO {ppo_hist[-3:]}\nFlashSAC {sac_hist}")
    assert ppo_steps is not None, f"PPO never reached {RETURN_THRESHOLD}: {ppo_hist}"
    assert sac_steps is not None, f"FlashSAC never reached {RETURN_THRESHOLD}: {sac_hist}"
    # Issue 27 asks for 4x with the release's networks, BatchNorm on; measured here (seed 0, 2-core CPU,
    # evaluated every 400 env steps): PPO 36,864 env steps, FlashSAC 6,000 (6.1x; 249 s). The benchmark (PPO 43,008 /
    # 43,008 / 33,792): 6,000 / 7,200 / 8,400 on seeds 0 / 1 / 2 = 7.2x / 6.0x / 4.02x, docs/benchmarks.md; BatchNorm off: 5,600 / 6,000 / 5,600). Before issue 27's networks, BatchNorm on took 24,400 (1.76x).
    assert ppo_steps >= 4.0 * sac_steps


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_train_loop_runs_either_learner_with_the_same_columns_and_resumes(tmp_path):
    """`wbm.rl.loop.train_loop` (the tracker's loop) takes a FlashSACConfig as it takes a PPOConfig."""
    from wbm.rl.config import NetworkConfig, PPOConfig
    from wbm.rl.loop import train_loop

    env = PointMass(episode_steps=9)
    cfg = _tiny()
    rows = []
    ts = train_loop(cfg, env, jax.random.PRNGKey(0), 2, lambda step, row: rows.append((step, row)), tmp_path / "sac", checkpoint_every=1)
    assert [s for s, _ in rows] == [20, 40] and int(ts.iteration) == 2
    more = []
    ts2 = train_loop(cfg, env, jax.random.PRNGKey(0), 3, lambda step, row: more.append(row), tmp_path / "sac", checkpoint_every=1)
    assert int(ts2.iteration) == 3 and len(more) == 1
    assert more[0]["replay/size"] == 20.0  # resumed without the buffer: refilling
    for a, b in zip(jax.tree_util.tree_leaves(ts.params), jax.tree_util.tree_leaves(load_checkpoint(tmp_path / "sac" / "iter_00000002").params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    sac_row = rows[-1][1]
    for key in ("loss/critic", "sac/alpha", "policy/entropy", "value/q_mean", "replay/size", "time/updates_per_s"):
        assert key in sac_row, key
    assert np.isfinite(sac_row["loss/critic"]) and sac_row["time/updates_per_s"] > 0
    ppo_rows = []
    pcfg = PPOConfig(num_envs=4, num_steps=4, num_minibatches=2, num_epochs=1, network=NetworkConfig(actor_hidden=(8,), critic_hidden=(8,)))
    train_loop(pcfg, env, jax.random.PRNGKey(0), 1, lambda step, row: ppo_rows.append(row))
    shared = {k for k in ppo_rows[0] if k.startswith(("episode/", "env/", "reward/", "curriculum/", "time/env"))}
    assert shared and shared <= set(sac_row)  # the curves of the two learners compare column by column
    with pytest.raises(Exception, match="algo"):
        train_loop(pcfg, env, jax.random.PRNGKey(0), 4, None, tmp_path / "sac", checkpoint_every=1)


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a tiny learner, a few steps (tests/xla_effort.py)
def test_fp16_matmuls_with_the_dynamic_loss_scale_train_finite():
    env = PointMass(episode_steps=9)
    cfg = _tiny(precision="fp16", loss_scale_init=2.0**15, loss_scale_period=4)
    assert flashsac.compute_dtype(cfg) == jnp.float16
    it = _iterate(cfg, env)
    ts = jax.jit(lambda k: flashsac.init_train_state(cfg, env, k))(jax.random.PRNGKey(0))
    assert float(ts.loss_scale["critic"].scale) == 2.0**15
    for _ in range(4):
        ts, m = it(ts)
    assert int(ts.updates) > 8
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(ts.params))
    # finite steps double the scale every 4 good steps (or halve it after an overflow): it moved
    assert float(ts.loss_scale["critic"].scale) != 2.0**15
    assert np.isfinite(float(m["loss/critic"]))
