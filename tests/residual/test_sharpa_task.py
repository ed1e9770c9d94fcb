"""The Sharpa residual task's hooks: resets, residual actions, VOC tracking, terminations (MuJoCo C / jnp)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbm.residual.config import TERM_NAMES, contact_reward_weights, weights_to_dict
from wbm.residual.sharpa_task import ACTION_SIZE, residual_targets


def _curriculum(env, **values):
    cur = dict(env.default_curriculum())
    for k, v in values.items():
        cur[k] = jnp.asarray(v, cur[k].dtype)
    return cur


def test_initial_states(box_env):
    env = box_env
    T = env.num_frames
    init = jax.jit(jax.vmap(env.initial_state, in_axes=(0, None)))
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    s = init(keys, _curriculum(env))
    f0 = np.asarray(s.task.start_frame)
    assert f0.min() >= 0 and f0.max() <= T - 2 and len(np.unique(f0)) > 20  # random reference frames
    ref_q = np.asarray(env.ref_joint_pos)[f0]  # (N, 2, 22)
    q = np.asarray(s.qpos)[:, env.finger_qpos]
    open_q = env.open_pose[None]
    denom = ref_q - open_q
    big = np.abs(denom) > 0.05
    frac = ((q - open_q) / np.where(big, denom, 1.0))[big]
    assert frac.min() >= -1e-5 and frac.max() <= 0.7 + 1e-5  # closed by a factor in [0, 0.7) from open toward the reference
    assert frac.max() > 0.5 and frac.min() < 0.2  # and the factor is random
    qa = env.wrist_layout.qpos_adr[0]
    np.testing.assert_allclose(np.asarray(s.qpos)[:, qa : qa + 3], np.asarray(env.ref_wrist_pos)[f0, 0], atol=1e-6)
    # Late training: every reset at frame 0; evaluation: frame 0 with the reference fingers, no VOC.
    late = init(keys, _curriculum(env, frame0_prob=1.0))
    assert np.all(np.asarray(late.task.start_frame) == 0)
    ev = init(keys[:4], env.eval_curriculum())
    assert np.all(np.asarray(ev.task.start_frame) == 0)
    np.testing.assert_allclose(np.asarray(ev.qpos)[:, env.finger_qpos], np.broadcast_to(env.ref_joint_pos[0], (4, 2, 22)), atol=1e-6)
    assert np.all(np.asarray(ev.task.voc_scale) == 0.0)


def test_residual_scales_clips_and_ema(box_env):
    env = box_env
    cfg = env.cfg
    a = np.zeros(ACTION_SIZE, np.float32)
    a[0], a[3], a[12] = 1.0, 1.0, -1.0
    pos, rot, fingers = residual_targets(cfg, a)
    assert float(pos[0, 0]) == pytest.approx(0.05)
    assert float(rot[0, 0]) == pytest.approx(0.15)
    assert float(fingers[0, 0]) == pytest.approx(-0.15)
    pos, rot, fingers = residual_targets(cfg, 100.0 * np.ones(ACTION_SIZE, np.float32))
    np.testing.assert_allclose(np.asarray(pos), 0.2)  # 0.2 m per axis
    np.testing.assert_allclose(np.linalg.norm(np.asarray(rot), axis=-1), 1.0, rtol=1e-6)  # 1 rad rotation
    np.testing.assert_allclose(np.asarray(fingers), 1.0)
    # One control step from a reset: smoothed = 0.7 a (0.3 x the previous 0), targets = reference at frame f0 + 1 plus the residual.
    cur, _, info0 = jax.jit(env.begin_reset)(jax.random.PRNGKey(3), env.eval_curriculum())  # no physics: no MJX compile
    action = jnp.asarray(a)
    ctrl, info = jax.jit(env.control)(info0, action, cur, jax.random.PRNGKey(4))
    np.testing.assert_allclose(np.asarray(info.task.smoothed), 0.7 * a, atol=1e-7)
    np.testing.assert_allclose(np.asarray(info.task.wrist_target[0, :3]), np.asarray(env.ref_wrist_pos[1, 0]) + [0.035, 0, 0], atol=1e-6)
    expect = np.asarray(env.ref_joint_pos[1, 0, 0]) - 0.7 * 0.15
    assert float(ctrl[env.finger_act[0, 0]]) == pytest.approx(expect, abs=1e-6)


def _rollout(backend, cur, action_fn, steps, key=0):
    return backend.rollout(action_fn, jax.random.PRNGKey(key), steps, curriculum=cur, stop_when_done=False)


def test_object_tracks_reference_with_voc_and_not_without(box_env, box_backend):
    """Zero residual from frame 0: with the VOC at 1 the box follows its reference closely; at 0 it does not."""
    env = box_env
    zero = lambda obs: np.zeros(ACTION_SIZE, np.float32)  # noqa: E731
    steps = env.num_frames - 1
    with_voc = _rollout(box_backend, _curriculum(env, frame0_prob=1.0, voc_scale=1.0), zero, steps)
    assert len(with_voc["reward"]) == steps and not with_voc["terminated"].any()
    assert with_voc["metrics/nan_resets"].max() == 0
    assert with_voc["metrics/err/object_pos"].max() < 0.03  # m (measured 1.6 cm)
    assert with_voc["metrics/err/object_rot"].max() < 0.2  # rad (measured 0.08)
    assert with_voc["metrics/contact/cws"].max() > 0.5  # the reference hands grasp like the human
    # The env's reward terms are the curriculum's weights times the unweighted terms.
    w = weights_to_dict(contact_reward_weights("cws"))
    np.testing.assert_allclose(with_voc["metrics/reward/cws"], w["w/cws"] * with_voc["metrics/contact/cws"], rtol=1e-5, atol=1e-6)
    assert all(f"metrics/reward/{k}" in with_voc for k in TERM_NAMES)
    # VOC 0 after the 20-step warm-up, and the `none` weights: no contact reward, the box slips.
    none = {k: v for k, v in weights_to_dict(contact_reward_weights("none")).items()}
    no_voc = _rollout(box_backend, _curriculum(env, frame0_prob=1.0, voc_scale=0.0, **none), zero, steps)
    scale = no_voc["metrics/voc_scale"]
    assert np.all(scale[:20] == 1.0) and np.all(scale[20:] == 0.0)  # the post-reset warm-up
    assert np.all(no_voc["metrics/reward/cws"] == 0.0) and no_voc["metrics/contact/cws"].max() > 0.3
    assert no_voc["metrics/err/object_pos"].max() > 2 * with_voc["metrics/err/object_pos"].max()
    assert no_voc["metrics/err/object_rot"].max() > 3 * with_voc["metrics/err/object_rot"].max()


def _ramp(index: int, rate: float, top: float):
    """A policy whose raw action `index` grows by `rate` per step up to `top` (restarts with each rollout)."""
    step = [0]

    def policy(obs):
        step[0] += 1
        a = np.zeros(ACTION_SIZE, np.float32)
        a[index] = min(top, rate * step[0])
        return a

    return policy


def test_wrist_deviation_terminates_training_but_not_evaluation(box_env, box_backend):
    env = box_env
    # Left wrist up, the raw action ramping by 1 per step to 6 (the residual reaches its 0.2 m clip). A
    # one-step jump of the target by >= 10 cm makes the wrist controller diverge in MuJoCo C (its torque
    # term follows the unclipped commanded acceleration), so the push ramps.
    train = _rollout(box_backend, _curriculum(env, frame0_prob=1.0), _ramp(2, 1.0, 6.0), 10)
    done = np.flatnonzero(train["terminated"])
    assert done.size and done[0] <= 6
    assert train["metrics/reward/termination"][done[0]] == pytest.approx(-100.0)
    assert train["metrics/err/wrist_pos"][done[0]] > 0.15 / 2  # mean of the two wrists: the left one > 0.15 m
    ev = _rollout(box_backend, env.eval_curriculum(), _ramp(2, 1.0, 6.0), 10)
    assert not ev["terminated"].any() and ev["metrics/deviated"].max() == 1.0
    assert ev["metrics/nan_resets"].max() == 0


def test_observation_layout(box_env, box_backend):
    env = box_env
    K, A, L = env.num_parts, env.num_hinges, 22
    size = 2 * 6 + 2 * 6 + 2 * 3 + 3 * 44 + K * 24 + 2 * A + ACTION_SIZE + 2 * L * 7 + 1
    state = box_backend.reset(jax.random.PRNGKey(0), _curriculum(env, frame0_prob=1.0))
    assert state.obs["policy"].shape == (size,)
    assert state.obs["critic"].shape == (size + 2 + 2 * L + 5,)
    # Frame 0: the gravity block of each hand is a unit vector, and the phase is 0.
    g = np.asarray(state.obs["policy"][24:30]).reshape(2, 3)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0, rtol=1e-5)
    assert float(state.obs["policy"][-1]) == 0.0


def test_perturbations_come_from_the_human_wrench_matrix(box_reference):
    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.sharpa_task import SharpaResidualEnv
    from wbm.rewards.wrench import friction_cone

    from residual_data import BOX_LIFT

    env = SharpaResidualEnv(sharpa_residual_config(str(BOX_LIFT), perturb_probability=1.0), reference=box_reference)
    ref = box_reference
    f = int(np.flatnonzero(ref.contact_mask.any(-1).all(axis=(1, 2)))[10])  # a frame where both hands hold the box
    cur, _, info0 = jax.jit(env.begin_reset)(jax.random.PRNGKey(0), _curriculum(env))
    info = dataclasses.replace(info0, step=jnp.asarray(0, jnp.int32), task=dataclasses.replace(info0.task, start_frame=jnp.asarray(f - 1, jnp.int32)))
    control = jax.jit(env.control)
    zero = jnp.zeros(ACTION_SIZE)
    weight = float(ref.part_mass[0]) * 9.81
    edges = np.asarray(friction_cone(ref.contact_normal_p[f][ref.contact_mask[f]], env.cfg.cone_mu, env.cfg.cone_edges))
    edges = edges.reshape(-1, 3)  # every unit edge force of the human's contacts at frame f
    for k in range(5):
        _, out = control(info, zero, cur, jax.random.PRNGKey(k))
        p = out.task.perturb
        assert 2 <= int(p.remaining) <= 10
        force = np.asarray(p.wrench_p[0, :3])
        assert 0.05 * weight - 1e-5 <= np.linalg.norm(force) <= 0.3 * weight + 1e-5
        # The disturbance pushes against one of the human's cone edges (the grasp could resist it).
        assert np.max(edges @ (-force / np.linalg.norm(force))) == pytest.approx(1.0, abs=1e-5)
    _, out = control(info, zero, env.eval_curriculum(), jax.random.PRNGKey(0))
    assert int(out.task.perturb.remaining) == 0 and float(np.abs(np.asarray(out.task.perturb.wrench_p)).max()) == 0.0
