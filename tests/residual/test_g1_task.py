"""The G1 + Dex3 residual task: the frozen tracker under a residual, resets and holds, hand-computed rewards, MJX = MuJoCo C.

The tracker is untrained (`save_untrained_tracker`): the properties here hold for any tracker.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.residual.g1_config import G1_TERM_NAMES, G1RewardWeights, g1_residual_config
from wbm.residual.g1_task import ACTION_SIZE, NUM_BODY, G1TaskInfo, hold_schedule
from wbm.residual.terms import contact_reward_terms, robot_support
from wbm.sim.env import EnvInfo

from residual_data import BOX_LIFT


def _info(env, start_frame: int, step: int, last_action=None, prev_action=None, tracker_obs=None) -> EnvInfo:
    zeros = jnp.zeros((ACTION_SIZE,), jnp.float32)
    task = G1TaskInfo(
        start_frame=jnp.asarray(start_frame, jnp.int32),
        smoothed=zeros,
        prev_action=zeros if prev_action is None else jnp.asarray(prev_action, jnp.float32),
        tracker_obs=jnp.zeros((env.tracker.obs_size,), jnp.float32) if tracker_obs is None else tracker_obs,
        tracker_action=jnp.zeros((NUM_BODY,), jnp.float32),
        voc_scale=jnp.asarray(1.0, jnp.float32),
        contact=jnp.zeros((5,), jnp.float32),
    )
    return EnvInfo(
        rng=jax.random.PRNGKey(0),
        step=jnp.asarray(step, jnp.int32),
        last_action=zeros if last_action is None else jnp.asarray(last_action, jnp.float32),
        task=task,
    )


def _reference_view(env, f: int, root_dz: float = 0.0):
    """MuJoCo C view of the robot and objects exactly on reference frame `f` (pelvis lowered by `root_dz`)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    q = np.asarray(m.qpos0, np.float64).copy()
    r = env.reference
    q[0:3] = r.root_pos_w[f] - [0.0, 0.0, root_dz]
    q[3:7] = r.root_quat_w[f]
    q[env.body_qadr] = r.joint_pos[f]
    q[env.hand_qadr] = r.hand_joint_pos[f]
    ra = env.voc_layout.root_qpos_adr
    for o, part in enumerate(r.root_parts):
        q[ra[o] : ra[o] + 3] = r.part_pos_w[f, part]
        q[ra[o] + 3 : ra[o] + 7] = r.part_quat_w[f, part]
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    return env.view_from_mjdata(d)


def _curriculum(env, **values):
    cur = dict(env.default_curriculum())
    for k, v in values.items():
        cur[k] = jnp.asarray(v, cur[k].dtype)
    return cur


def test_hold_schedule_hand_computed():
    f, o = hold_schedule(10, jnp.asarray([0, 5, 25, 30, 500]), 25, 99, 0.5)
    np.testing.assert_array_equal(np.asarray(f), [10, 10, 10, 15, 99])  # held for 25 steps, then 1 frame a step
    np.testing.assert_allclose(np.asarray(o), [0.5, 0.4, 0.0, 0.0, 0.0], atol=1e-7)  # opened 0.5, closed linearly


def test_residual_at_zero_is_exactly_the_tracker(g1_env, g1_backend):
    env = g1_env
    state = g1_backend.reset(jax.random.PRNGKey(1), _curriculum(env))
    info, cur = state.info, state.curriculum
    obs_t = info.task.tracker_obs
    # The tracker's observation is the tracker's own contract: built here from the state and the held,
    # opened reference window (reset at step 0: every future step is inside the 25-step hold).
    f0 = int(info.task.start_frame)
    d = g1_backend.data
    view = env.view_from_mjdata(d)
    K = len(env.tracker.future_steps)
    opening = 0.5 * (1.0 - np.asarray(env.tracker.future_steps, np.float32) / env.cfg.hold_steps)  # (K,)
    joints = np.tile(env.reference.joint_pos[f0], (K, 1))
    for j in env.shoulder_yaw:
        joints[:, j] *= 1.0 - opening
    expect = env.tracker.build_obs(
        d.qpos[3:7], d.qvel[3:6], d.qpos[env.body_qadr], d.qvel[env.body_dadr], np.zeros(29, np.float32),
        view.xpos[env.anchor_body], view.xquat[env.anchor_body], joints,
        np.tile(env.reference.anchor_pos_w[f0], (K, 1)), np.tile(env.reference.anchor_quat_w[f0], (K, 1)),
    )
    np.testing.assert_allclose(np.asarray(obs_t), np.asarray(expect), atol=1e-5)
    np.testing.assert_allclose(np.asarray(state.obs["policy"][: env.tracker.obs_size]), np.asarray(obs_t), atol=1e-7)
    control = jax.jit(env.control)
    ctrl0, info0 = control(info, jnp.zeros(ACTION_SIZE), cur, jax.random.PRNGKey(2))
    tracker_targets = env.tracker.policy(obs_t)
    # The tracker's targets, to float32 rounding (jit fuses `ref + scale * a` differently from eager code).
    np.testing.assert_allclose(np.asarray(ctrl0)[env.body_act], np.asarray(tracker_targets), rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ctrl0)[env.hand_act], env.reference.hand_joint_pos[f0], atol=1e-7)  # held frame
    np.testing.assert_allclose(np.asarray(info0.task.tracker_action), np.asarray(env.tracker.action(obs_t)), rtol=0, atol=1e-6)
    # A unit action on body joint 3 and finger 2: smoothed 0.7 (0.3 x previous 0 + 0.7 x new), scaled 0.5 / 0.15.
    a = np.zeros(ACTION_SIZE, np.float32)
    a[3], a[NUM_BODY + 2] = 1.0, 1.0
    ctrl1, info1 = control(info, jnp.asarray(a), cur, jax.random.PRNGKey(2))
    diff = np.asarray(ctrl1) - np.asarray(ctrl0)
    assert diff[env.body_act[3]] == pytest.approx(0.7 * 0.5, abs=1e-6)
    assert diff[env.hand_act[2]] == pytest.approx(0.7 * 0.15, abs=1e-6)
    assert np.count_nonzero(np.abs(diff) > 1e-7) == 2
    np.testing.assert_allclose(np.asarray(info1.task.smoothed), 0.7 * a, atol=1e-7)


def test_resets(g1_env):
    env = g1_env
    T = env.num_frames
    init = jax.jit(jax.vmap(env.initial_state, in_axes=(0, None)))
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    s = init(keys, _curriculum(env))
    f0 = np.asarray(s.task.start_frame)
    assert f0.min() >= 0 and f0.max() <= T - 2 and len(np.unique(f0)) > 20  # random plan frames
    qpos = np.asarray(s.qpos)
    r = env.reference
    np.testing.assert_allclose(qpos[:, 0:3], r.root_pos_w[f0], atol=1e-6)  # the robot restored at the frame
    body = qpos[:, env.body_qadr]
    ref = r.joint_pos[f0]
    others = np.setdiff1d(np.arange(NUM_BODY), env.shoulder_yaw)
    np.testing.assert_allclose(body[:, others], ref[:, others], atol=1e-6)
    np.testing.assert_allclose(body[:, env.shoulder_yaw], 0.5 * ref[:, env.shoulder_yaw], atol=1e-6)  # opened by 0.5
    hands = qpos[:, env.hand_qadr].reshape(-1, 2, 7)
    ref_h = r.hand_joint_pos[f0].reshape(-1, 2, 7)
    big = np.abs(ref_h) > 0.05
    u = (hands / np.where(big, ref_h, 1.0))
    u_hand = np.stack([np.nanmedian(np.where(big[:, h], u[:, h], np.nan), axis=-1) for h in range(2)], 1)  # (N, 2)
    np.testing.assert_allclose(np.where(big, u, 0.0), np.where(big, u_hand[..., None], 0.0), atol=1e-4)  # one u per hand
    assert np.nanmin(u_hand) >= 0.0 and np.nanmax(u_hand) < 0.7 and np.nanmax(u_hand) > 0.5  # u ~ U[0, 0.7)
    roots = r.root_parts
    ra = env.voc_layout.root_qpos_adr[0]
    np.testing.assert_allclose(qpos[:, ra : ra + 3], r.part_pos_w[f0][:, roots[0]], atol=1e-6)
    assert np.all(np.asarray(s.task.voc_scale) == 1.0)
    ev = init(keys[:4], env.eval_curriculum())
    assert np.all(np.asarray(ev.task.start_frame) == 0)
    np.testing.assert_allclose(np.asarray(ev.qpos)[:, env.hand_qadr], np.broadcast_to(r.hand_joint_pos[0], (4, 14)), atol=1e-6)
    assert np.all(np.asarray(ev.task.voc_scale) == 0.0)
    late = init(keys, _curriculum(env, frame0_prob=1.0))
    assert np.all(np.asarray(late.task.start_frame) == 0)
    assert env.episode_steps == T - 1 + env.cfg.hold_steps


def test_reward_terms_hand_computed(g1_env):
    env = g1_env
    r = env.reference
    human = r.contact_mask.any(axis=(1, 2, 3))  # (T,)
    assert not human[0], "box_lift: the human should not touch the box at frame 0"
    view = _reference_view(env, 0)
    assert not bool(np.any(np.asarray(view.contacts.mask))), "the reference pose at frame 0 should not touch the box"
    N = env.cfg.hold_steps
    a = np.linspace(-1.0, 1.0, ACTION_SIZE).astype(np.float32)
    p = np.full(ACTION_SIZE, 0.25, np.float32)
    evaluate = jax.jit(env.evaluate)
    ev = evaluate(view, _info(env, 0, N, last_action=a, prev_action=p), jnp.asarray(a), _curriculum(env))
    t = {k: float(v) for k, v in ev.terms.items()}
    w = G1RewardWeights()
    assert set(t) == set(G1_TERM_NAMES)
    assert all(np.isfinite(list(t.values())))
    # On the reference: every tracking kernel is 1 (x its weight), no contact anywhere, no termination.
    for k in ("object", "body", "fingers", "anchor_pos", "anchor_rot"):
        assert t[k] == pytest.approx(getattr(w, k), rel=2e-4), k
    for k in ("cws", "missed", "unintended", "force_closure", "position", "termination"):
        assert t[k] == 0.0, k
    assert t["action_rate"] == pytest.approx(w.action_rate * float(np.sum((a - p) ** 2)), rel=1e-5)
    assert t["action"] == pytest.approx(w.action * float(np.sum(a**2)), rel=1e-5)
    assert float(ev.reward) == pytest.approx(sum(t.values()), rel=1e-6)
    assert not bool(ev.terminated)
    # Against a frame where the human holds the box, the untouched robot misses every active direction.
    fg = int(np.flatnonzero(human)[np.flatnonzero(human).size // 2])
    ev = evaluate(view, _info(env, fg, N), jnp.zeros(ACTION_SIZE), _curriculum(env))
    assert float(ev.metrics["contact/missed"]) == pytest.approx(1.0)
    assert float(ev.metrics["contact/cws"]) == 0.0 and float(ev.metrics["contact/unintended"]) == 0.0
    assert float(ev.terms["missed"]) == pytest.approx(-1.0)
    # The anchor 0.3 m below its reference ends a training episode (> 0.25 m), not an evaluation one.
    low = _reference_view(env, 0, root_dz=0.3)
    ev = evaluate(low, _info(env, 0, N), jnp.zeros(ACTION_SIZE), _curriculum(env))
    assert bool(ev.terminated) and float(ev.terms["termination"]) == -100.0
    assert float(ev.metrics["termination/anchor_z"]) == 1.0
    ev = evaluate(low, _info(env, 0, N), jnp.zeros(ACTION_SIZE), env.eval_curriculum())
    assert not bool(ev.terminated) and float(ev.metrics["deviated"]) == 1.0


def test_force_closure_needs_no_human_contacts(g1_env, g1_reference):
    """The video-reference case: no human contact at all. Per-hand force closure still scores the robot's grasp."""
    env = g1_env
    r = g1_reference
    cfg = g1_residual_config(str(BOX_LIFT), env.cfg.plan, "force_closure", tracker=env.cfg.tracker)
    assert cfg.weights.force_closure == 5.0 and cfg.weights.cws == 0.0 and cfg.weights.missed == 0.0
    both = r.contact_mask.any(-1).all(axis=(1, 2))
    fg = int(np.flatnonzero(both)[np.flatnonzero(both).size // 2])
    pts, nrm, mask = r.contact_pos_p[fg], r.contact_normal_p[fg], r.contact_mask[fg]  # the human grasp as robot contacts
    sigma_r = robot_support(pts, nrm, mask, r.basis, r.part_rc, cfg.cone_mu, cfg.cone_edges)  # (2, K, B)
    none_h = np.zeros_like(r.sigma_h[fg])
    no_mask = np.zeros_like(mask)
    per_hand = contact_reward_terms(cfg, none_h, sigma_r, pts, no_mask, pts, mask, "per_hand")
    union = contact_reward_terms(cfg, none_h, sigma_r, pts, no_mask, pts, mask)
    fc = np.mean(np.asarray(sigma_r) > cfg.force_closure_eps, -1)  # (2, K): fraction of resisted directions
    assert float(per_hand["force_closure"]) == pytest.approx(float(fc.max(-1).sum()), abs=1e-6)
    assert float(per_hand["force_closure"]) > 0.1
    assert float(union["force_closure"]) == 0.0  # the Sharpa reduction pays nothing without human contacts
    assert float(per_hand["cws"]) == 0.0 and float(per_hand["missed"]) == 0.0
    # Touching a part the human never touches: the release's penalty, summed over hands (each hand 1 + mean sr^2).
    expect = sum(1.0 + float(np.mean(np.asarray(sigma_r)[h, 0] ** 2)) for h in range(2))
    assert float(per_hand["unintended"]) == pytest.approx(expect, rel=1e-5)
    # The env itself runs the variant on a reference without any human contact.
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.sim.mujoco_c import MujocoBackend

    blind = dataclasses.replace(r, contact_mask=np.zeros_like(r.contact_mask), sigma_h=np.zeros_like(r.sigma_h))
    benv = G1ResidualEnv(cfg, tracker=env.tracker, reference=blind)
    out = MujocoBackend(benv).rollout(lambda o: np.zeros(ACTION_SIZE, np.float32), jax.random.PRNGKey(0), 5, stop_when_done=False)
    assert np.all(np.isfinite(out["reward"])) and np.all(out["metrics/nan_resets"] == 0)
    assert np.all(out["metrics/reward/cws"] == 0.0) and np.all(out["metrics/contact/missed"] == 0.0)


def test_mjx_steps_at_batch_2_match_mujoco_c(g1_env, g1_backend):
    env = g1_env
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    cur = env.eval_curriculum()
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step))
    s = reset(keys, cur)
    zero = jnp.zeros((2, ACTION_SIZE))
    for _ in range(2):
        s = step(s, zero)
    assert s.obs["policy"].shape == (2, env.observation_size()["policy"][0])
    assert np.all(np.isfinite(np.asarray(s.obs["policy"]))) and np.all(np.isfinite(np.asarray(s.reward)))
    assert np.all(np.asarray(s.metrics["nan_resets"]) == 0)
    sc = g1_backend.reset(keys[0], cur)
    for _ in range(2):
        sc = g1_backend.step(sc, np.zeros(ACTION_SIZE, np.float32))
    np.testing.assert_allclose(np.asarray(s.data.qpos[0, :7]), g1_backend.data.qpos[:7], atol=2e-3)  # pelvis
    assert float(s.reward[0]) == pytest.approx(float(sc.reward), rel=2e-2)
    assert int(s.info.step[0]) == 2 and int(s.info.task.start_frame[0]) == 0
