"""The G1 + Dex3 residual task (the release's G1 recipe): the frozen tracker under a residual, held and immediate
resets, hand-computed rewards and terminations, MJX = MuJoCo C.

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
from wbm.residual.g1_task import ACTION_SIZE, NUM_BODY, G1TaskInfo, offset_scale, reference_frame, settling_voc_scale
from wbm.math import quat_mul
from wbm.residual.terms import contact_reward_terms, robot_support
from wbm.sim.env import EnvError, EnvInfo

from residual_data import BOX_LIFT
from xla_effort import FAST_COMPILE


# `FAST_COMPILE` (tests/xla_effort.py): these programs' compile is mostly code generation. In this test, from an
# empty cache: the code generation of reset + step 53 -> 28 s (their HLO passes ~22 s either way), the test
# 198 -> 161 CPU s (docs/benchmarks.md, "Issue 31, fifth pass"). The code runs slower, which 3 calls do not
# notice; its results are checked against MuJoCo C below either way.


def _info(env, start_frame: int, step: int, last_action=None, prev_action=None, tracker_obs=None, hold: int = 0) -> EnvInfo:
    zeros = jnp.zeros((ACTION_SIZE,), jnp.float32)
    task = G1TaskInfo(
        start_frame=jnp.asarray(start_frame, jnp.int32),
        hold=jnp.asarray(hold, jnp.int32),
        offset=zeros,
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


def _reference_view(env, f: int, root_dz: float = 0.0, object_tilt: float = 0.0):
    """MuJoCo C view of the robot and objects exactly on reference frame `f` (pelvis lowered by `root_dz`, each
    object turned by `object_tilt` rad about its own x axis)."""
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
        tilt = np.array([np.cos(object_tilt / 2), np.sin(object_tilt / 2), 0.0, 0.0])
        q[ra[o] + 3 : ra[o] + 7] = quat_mul(r.part_quat_w[f, part], tilt)  # body-frame turn
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    return env.view_from_mjdata(d)


def _curriculum(env, **values):
    cur = dict(env.default_curriculum())
    for k, v in values.items():
        cur[k] = jnp.asarray(v, cur[k].dtype)
    return cur


def test_reset_timeline_hand_computed():
    t = jnp.asarray([0, 5, 50, 51, 55, 500])
    np.testing.assert_array_equal(np.asarray(reference_frame(10, t, 50, 99)), [10, 10, 10, 11, 15, 99])  # held 50 steps
    np.testing.assert_array_equal(np.asarray(reference_frame(10, t, 0, 99)), [10, 15, 60, 61, 65, 99])  # immediate
    np.testing.assert_allclose(np.asarray(offset_scale(jnp.asarray([0, 10, 40, 60]), 40)), [1.0, 0.75, 0.0, 0.0])
    # VOC 1 for 40 steps, linear to the curriculum's 0.2 over the next 10, then 0.2; an immediate start: 0.2 at once.
    s = jnp.asarray([0, 40, 45, 50, 60])
    np.testing.assert_allclose(np.asarray(settling_voc_scale(s, 50, 10, 0.2)), [1.0, 1.0, 0.6, 0.2, 0.2], atol=1e-6)
    np.testing.assert_allclose(np.asarray(settling_voc_scale(s, 0, 10, 0.2)), [0.2] * 5, atol=1e-6)


def test_residual_at_zero_is_exactly_the_tracker(g1_env, g1_backend):
    env = g1_env
    state = g1_backend.reset(jax.random.PRNGKey(1), _curriculum(env))
    info, cur = state.info, state.curriculum
    assert int(info.task.hold) == 50
    obs_t = info.task.tracker_obs
    # The tracker's observation is the tracker's own contract: built here from the state and the held reference
    # window with the reset offsets (the shoulder yaws spread +-0.2 rad) on every future frame.
    f0 = int(info.task.start_frame)
    d = g1_backend.data
    view = env.view_from_mjdata(d)
    K = len(env.tracker.future_steps)
    joints = np.tile(env.reference.joint_pos[f0], (K, 1))
    joints[:, env.shoulder_yaw] += [0.2, -0.2]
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
    # The fingers start open and close onto the reference as the offset decays: 1/40 of the way after one step.
    np.testing.assert_allclose(np.asarray(ctrl0)[env.hand_act], env.reference.hand_joint_pos[f0] / 40.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(info0.task.tracker_action), np.asarray(env.tracker.action(obs_t)), rtol=0, atol=1e-6)
    # No smoothing: an action of 10 on body joint 3 and on finger 2 moves their targets by 0.15 x 10 x the tracker's
    # scale (0.25 effort / kp) and by 0.15 x 10 rad, on this very step; nothing else moves.
    a = np.zeros(ACTION_SIZE, np.float32)
    a[3], a[NUM_BODY + 2] = 10.0, 10.0
    ctrl1, _ = control(info, jnp.asarray(a), cur, jax.random.PRNGKey(2))
    diff = np.asarray(ctrl1) - np.asarray(ctrl0)
    g = c.JOINT_GAINS[c.BODY_JOINTS[3]]
    assert diff[env.body_act[3]] == pytest.approx(0.15 * 10.0 * 0.25 * g.effort_limit / g.kp, rel=1e-5)
    assert diff[env.hand_act[2]] == pytest.approx(1.5, abs=1e-5)
    assert np.count_nonzero(np.abs(diff) > 1e-7) == 2


def test_resets(g1_env):
    env = g1_env
    T = env.num_frames
    init = jax.jit(jax.vmap(env.initial_state, in_axes=(0, None)))
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    s = init(keys, _curriculum(env, voc_scale=0.25))
    f0 = np.asarray(s.task.start_frame)
    assert f0.min() >= 0 and f0.max() <= T - 2 and len(np.unique(f0)) > 20  # random plan frames
    assert np.all(np.asarray(s.task.hold) == 50)
    qpos = np.asarray(s.qpos)
    r = env.reference
    np.testing.assert_allclose(qpos[:, 0:3], r.root_pos_w[f0], atol=1e-6)  # the robot restored at the frame
    body = qpos[:, env.body_qadr]
    ref = r.joint_pos[f0]
    others = np.setdiff1d(np.arange(NUM_BODY), env.shoulder_yaw)
    np.testing.assert_allclose(body[:, others], ref[:, others], atol=1e-6)
    np.testing.assert_allclose(body[:, env.shoulder_yaw] - ref[:, env.shoulder_yaw], np.broadcast_to([0.2, -0.2], (64, 2)), atol=1e-6)
    np.testing.assert_allclose(qpos[:, env.hand_qadr], 0.0, atol=1e-6)  # fingers fully open
    np.testing.assert_allclose(np.asarray(s.task.offset)[:, NUM_BODY:], -r.hand_joint_pos[f0], atol=1e-6)
    roots = r.root_parts
    ra = env.voc_layout.root_qpos_adr[0]
    np.testing.assert_allclose(qpos[:, ra : ra + 3], r.part_pos_w[f0][:, roots[0]], atol=1e-6)
    assert np.all(np.asarray(s.task.voc_scale) == 1.0)  # the hold starts at VOC 1 whatever the curriculum's
    # Evaluation and late-training frame-0 starts are immediate: frame 0, no hold, no offsets, the reference fingers.
    for cur, voc in ((env.eval_curriculum(), 0.0), (_curriculum(env, frame0_prob=1.0, voc_scale=0.25), 0.25)):
        ev = init(keys[:4], cur)
        assert np.all(np.asarray(ev.task.start_frame) == 0) and np.all(np.asarray(ev.task.hold) == 0)
        np.testing.assert_allclose(np.asarray(ev.task.offset), 0.0)
        np.testing.assert_allclose(np.asarray(ev.qpos)[:, env.hand_qadr], np.broadcast_to(r.hand_joint_pos[0], (4, 14)), atol=1e-6)
        np.testing.assert_allclose(np.asarray(ev.qpos)[:, env.body_qadr], np.broadcast_to(r.joint_pos[0], (4, 29)), atol=1e-6)
        np.testing.assert_allclose(np.asarray(ev.task.voc_scale), voc)
    assert env.episode_steps == T - 1 + env.cfg.hold_steps and env.eval_episode_steps == T - 1
    np.testing.assert_array_equal(env.eval_frames(3), [0, 1, 2])


def test_reward_terms_hand_computed(g1_env):
    env = g1_env
    r = env.reference
    dt = env.ctrl_dt
    human = r.contact_mask.any(axis=(1, 2, 3))  # (T,)
    assert not human[0], "box_lift: the human should not touch the box at frame 0"
    view = _reference_view(env, 0)
    assert not bool(np.any(np.asarray(view.contacts.mask))), "the reference pose at frame 0 should not touch the box"
    N = 60  # past the 50 masked steps; a 60-step hold keeps the reference at frame 0
    a = np.linspace(-10.0, 10.0, ACTION_SIZE).astype(np.float32)
    p = np.full(ACTION_SIZE, 2.5, np.float32)
    evaluate = jax.jit(env.evaluate)
    ev = evaluate(view, _info(env, 0, N, last_action=a, prev_action=p, hold=N), jnp.asarray(a), _curriculum(env))
    t = {k: float(v) for k, v in ev.terms.items()}
    w = G1RewardWeights()
    assert set(t) == set(G1_TERM_NAMES)
    assert all(np.isfinite(list(t.values())))
    # On the reference: every tracking kernel is 1 (x its weight x dt), no contact anywhere, no termination.
    for k in ("pelvis_pos", "pelvis_rot", "body", "object_pos", "palm_pos", "palm_rot"):
        assert t[k] == pytest.approx(getattr(w, k) * dt, rel=2e-4), k
    for k in ("cws", "missed", "unintended", "force_closure", "position", "termination", "progress"):
        assert t[k] == 0.0, k  # progress: the held frame is the start frame
    assert t["action_rate"] == pytest.approx(w.action_rate * dt * float(np.sum((a - p) ** 2)), rel=1e-5)
    assert t["action"] == pytest.approx(w.action * dt * float(np.sum(a**2)), rel=1e-5)
    q = np.concatenate([np.asarray(view.qpos)[env.body_qadr], np.asarray(view.qpos)[env.hand_qadr]])
    lo, hi = np.array([env.mj_model.joint(j).range for j in (*c.BODY_JOINTS, *c.HAND_JOINTS)]).T
    mid, half = 0.5 * (lo + hi), 0.45 * (hi - lo)
    excess = np.maximum(mid - half - q, 0) + np.maximum(q - mid - half, 0)
    assert t["soft_joint_limit"] == pytest.approx(w.soft_joint_limit * dt * float(excess.sum()), rel=1e-4, abs=1e-9)
    assert float(ev.reward) == pytest.approx(sum(t.values()), rel=1e-6)
    assert not bool(ev.terminated)
    # Progress: halfway from the start frame to the last frame.
    T = env.num_frames
    ev = evaluate(view, _info(env, 0, (T - 1) // 2), jnp.zeros(ACTION_SIZE), _curriculum(env))
    assert float(ev.terms["progress"]) == pytest.approx(dt * ((T - 1) // 2) / (T - 1), rel=1e-5)
    # Against a frame where the human holds the box, the untouched robot misses every active direction.
    fg = int(np.flatnonzero(human)[np.flatnonzero(human).size // 2])
    ev = evaluate(view, _info(env, fg, N, hold=N), jnp.zeros(ACTION_SIZE), _curriculum(env))
    assert float(ev.metrics["contact/missed"]) == pytest.approx(1.0)
    assert float(ev.metrics["contact/cws"]) == 0.0 and float(ev.metrics["contact/unintended"]) == 0.0
    assert float(ev.terms["missed"]) == pytest.approx(-1.0 * dt)
    # The pelvis 0.3 m low moves both wrists 0.3 m off the plan's: a palm termination after the 50 masked steps
    # only (the pelvis itself is within its 0.70 m); 0.8 m low, the pelvis ends the episode at once.
    low = _reference_view(env, 0, root_dz=0.3)
    for step, ends in ((50, False), (51, True)):
        ev = evaluate(low, _info(env, 0, step, hold=N), jnp.zeros(ACTION_SIZE), _curriculum(env))
        assert bool(ev.terminated) == ends and float(ev.metrics["termination/palm"]) == float(ends), step
        assert float(ev.metrics["termination/pelvis"]) == 0.0
    assert float(ev.terms["termination"]) == pytest.approx(-300.0 * dt)
    lower = _reference_view(env, 0, root_dz=0.8)
    ev = evaluate(lower, _info(env, 0, 1, hold=N), jnp.zeros(ACTION_SIZE), _curriculum(env))
    assert bool(ev.terminated) and float(ev.metrics["termination/pelvis"]) == 1.0
    ev = evaluate(lower, _info(env, 0, 1, hold=N), jnp.zeros(ACTION_SIZE), env.eval_curriculum())
    assert not bool(ev.terminated) and float(ev.metrics["deviated"]) == 1.0  # evaluation episodes run on


def test_object_rotation_term_sees_a_tilt_the_position_term_does_not(g1_env):
    """The opt-in object orientation term (`--g1.weights.object-rot`): a box turned 20 deg about its own x axis keeps its
    position (the release's object term is unchanged) and earns exp(-0.349^2 / 0.4^2) = 0.47 of the weight."""
    env = g1_env
    dt = env.ctrl_dt
    evaluate = jax.jit(env.evaluate)
    cur = _curriculum(env, **{"w/object_rot": 5.0})
    info = _info(env, 0, 60, hold=60)
    straight = evaluate(_reference_view(env, 0), info, jnp.zeros(ACTION_SIZE), cur)
    tilted = evaluate(_reference_view(env, 0, object_tilt=np.radians(20.0)), info, jnp.zeros(ACTION_SIZE), cur)
    assert float(straight.terms["object_rot"]) == pytest.approx(5.0 * dt, rel=1e-4)
    assert float(tilted.terms["object_rot"]) == pytest.approx(5.0 * dt * np.exp(-(np.radians(20.0) / 0.4) ** 2), rel=1e-3)
    assert float(tilted.terms["object_pos"]) == pytest.approx(float(straight.terms["object_pos"]), rel=1e-5)
    assert float(tilted.metrics["err/object_rot"]) == pytest.approx(np.radians(20.0), rel=1e-3)
    # Default weights (the release's G1 objective): the term is computed, logged, and pays nothing.
    assert float(evaluate(_reference_view(env, 0), info, jnp.zeros(ACTION_SIZE), _curriculum(env)).terms["object_rot"]) == 0.0


def test_g1_task_options_reach_every_variant():
    """`--g1.weights.object-pos/--g1.object-pos-sigma/--g1.weights.object-rot/--g1.max-object-rot-err` set the task
    of every variant trained side by side, whose contact weights stay the variant's; a bad value is refused (the
    Sharpa refusal: tests/cli)."""
    from wbm import cli
    from wbm.errors import UsageError
    from wbm.residual.train import variant_grid, variant_task

    line = ["train", "residual", "--robot", "g1_dex3", "--demo", str(BOX_LIFT)]
    _, command = cli.parse([*line, "--g1.weights.object-pos", "10", "--g1.object-pos-sigma", "0.1",
                            "--g1.weights.object-rot", "5", "--g1.max-object-rot-err", "0.70", "--g1.iterations", "6"])
    command.check_options()
    task = command.task_config("cws", plan="plan.npz")
    for v in variant_grid(["cws", "none"], [0]):
        t = variant_task(task, v)
        assert (t.weights.object_pos, t.weights.object_rot, t.object_pos_sigma, t.max_object_rot_err) == (10.0, 5.0, 0.1, 0.70)
        assert t.weights.cws == (10.0 if v.contact_reward == "cws" else 0.0) and t.iterations == 6
    _, plain = cli.parse(line)
    assert plain.task_config("cws", plan="plan.npz") == g1_residual_config(str(BOX_LIFT), "plan.npz", "cws")  # the library's defaults
    for bad in (["--g1.max-object-rot-err", "4.0"], ["--g1.object-pos-sigma", "0"]):
        with pytest.raises(UsageError, match="expected in"):
            cli.parse([*line, *bad])[1].check_options()


def test_force_closure_gated_by_the_human_hands(g1_env, g1_reference):
    """The release's G1 force closure: per hand, the fraction of directions the robot's grasp resists, averaged
    over the hands the human uses at the frame; the per-hand reduction needs no human contact at all."""
    env = g1_env
    r = g1_reference
    cfg = g1_residual_config(str(BOX_LIFT), env.cfg.plan, "force_closure", tracker=env.cfg.tracker)
    w = cfg.weights
    assert (w.force_closure, w.cws, w.missed, w.unintended) == (5.0, 0.0, 0.0, 0.0)  # the release's G1: no unintended term
    both = r.contact_mask.any(-1).all(axis=(1, 2))
    fg = int(np.flatnonzero(both)[np.flatnonzero(both).size // 2])
    pts, nrm, mask = r.contact_pos_p[fg], r.contact_normal_p[fg], r.contact_mask[fg]  # the human grasp as robot contacts
    sigma_r = np.asarray(robot_support(pts, nrm, mask, r.basis, r.part_rc, cfg.cone_mu, cfg.cone_edges))  # (2, K, B)
    covered = np.mean(sigma_r.max(axis=1) > cfg.force_closure_eps, -1)  # (2,)
    gated = contact_reward_terms(cfg, r.sigma_h[fg], sigma_r, pts, mask, pts, mask, "human_gated")
    assert float(gated["force_closure"]) == pytest.approx(float(covered.mean()), abs=1e-6) and covered.min() > 0.1
    one = mask.copy()
    one[0] = False  # the human uses the right hand only: the left hand's grasp earns nothing
    gated = contact_reward_terms(cfg, r.sigma_h[fg], sigma_r, pts, one, pts, mask, "human_gated")
    assert float(gated["force_closure"]) == pytest.approx(float(covered[1]), abs=1e-6)
    none = contact_reward_terms(cfg, r.sigma_h[fg], sigma_r, pts, np.zeros_like(mask), pts, mask, "human_gated")
    assert float(none["force_closure"]) == 0.0
    per_hand = contact_reward_terms(cfg, np.zeros_like(r.sigma_h[fg]), sigma_r, pts, np.zeros_like(mask), pts, mask, "per_hand")
    assert float(per_hand["force_closure"]) == pytest.approx(float(np.mean(sigma_r > cfg.force_closure_eps, -1).max(-1).sum()), abs=1e-6)
    # The env runs the variant on a reference without any human contact: finite, no CWS, no force closure.
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.sim.mujoco_c import MujocoBackend

    blind = dataclasses.replace(r, contact_mask=np.zeros_like(r.contact_mask), sigma_h=np.zeros_like(r.sigma_h))
    benv = G1ResidualEnv(cfg, tracker=env.tracker, reference=blind)
    out = MujocoBackend(benv).rollout(lambda o: np.zeros(ACTION_SIZE, np.float32), jax.random.PRNGKey(0), 5, stop_when_done=False)
    assert np.all(np.isfinite(out["reward"])) and np.all(out["metrics/nan_resets"] == 0)
    assert np.all(out["metrics/reward/cws"] == 0.0) and np.all(out["metrics/contact/force_closure"] == 0.0)
    for k in ("contacts/left", "contacts/right", "residual/body", "residual/fingers", "err/wrist_pos", "object/lift"):
        assert np.all(np.isfinite(out[f"metrics/{k}"])), k
    assert np.all(out["metrics/residual/body"] == 0.0)  # zero action: zero residual


def test_without_human_contacts_force_closure_is_each_hands_own(g1_env, g1_reference):
    """The video-reference case (`--g1.no-human-contacts`): the task knows no human contact and scores each hand's
    own force closure, summed over the hands; the variants that score the human's contacts are refused."""
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.sim.contacts import ContactReadout

    env, r = g1_env, g1_reference
    cfg = g1_residual_config(str(BOX_LIFT), env.cfg.plan, "force_closure", tracker=env.cfg.tracker, human_contacts=False)
    blind = G1ResidualEnv(cfg, tracker=env.tracker, reference=r)
    assert not np.any(np.asarray(blind.human_mask)) and not np.any(np.asarray(blind.sigma_h))
    assert r.contact_mask.any()  # the fixture's reference keeps its contacts
    both = r.contact_mask.any(-1).all(axis=(1, 2))
    fg = int(np.flatnonzero(both)[np.flatnonzero(both).size // 2])
    # The robot's contacts set to the human grasp of frame fg, fitted to the readout's slots per hand and part.
    view = _reference_view(env, fg)
    slots = view.contacts.mask.shape[-1]
    pad = lambda x: np.concatenate([x, np.zeros((*x.shape[:2], max(slots - x.shape[2], 0), *x.shape[3:]), x.dtype)], 2)[:, :, :slots]  # noqa: E731
    grasp = ContactReadout(
        points_p=jnp.asarray(pad(r.contact_pos_p[fg])), normals_p=jnp.asarray(pad(r.contact_normal_p[fg])),
        mask=jnp.asarray(pad(r.contact_mask[fg])), dist=jnp.zeros_like(view.contacts.dist), force=jnp.ones_like(view.contacts.force),
    )
    view = dataclasses.replace(view, contacts=grasp)
    sigma_r = np.asarray(robot_support(grasp.points_p, grasp.normals_p, grasp.mask, r.basis, r.part_rc, cfg.cone_mu, cfg.cone_edges))
    per_hand = float(np.mean(sigma_r > cfg.force_closure_eps, -1).max(-1).sum())  # (best part per hand) summed
    assert per_hand > 0.2
    assert float(blind.contact_terms(view, fg)["force_closure"]) == pytest.approx(per_hand, abs=1e-6)
    assert float(env.contact_terms(view, fg)["force_closure"]) > 0.0  # the human-gated one, with the human's hands
    for variant in ("cws", "position"):
        bad = g1_residual_config(str(BOX_LIFT), env.cfg.plan, variant, tracker=env.cfg.tracker, human_contacts=False)
        with pytest.raises(EnvError, match="human_contacts is off .* score the human's contacts"):
            G1ResidualEnv(bad, tracker=env.tracker, reference=r)


def test_mjx_steps_at_batch_2_match_mujoco_c(g1_env, g1_backend):
    """Compiled for a short compile (`FAST_COMPILE`): the same programs, for 1 reset and 2 steps."""
    env = g1_env
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    cur = env.eval_curriculum()
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)), compiler_options=FAST_COMPILE)
    step = jax.jit(jax.vmap(env.step), compiler_options=FAST_COMPILE)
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
