"""The Sharpa residual task trains what the CHORD release trains (issue 14): one test per departure fixed.

Each test fails on the behaviour before the fix (noted per test). The unintended-contact
reduction is pinned in tests/rewards/test_contact_rewards.py
(`test_unintended_contact_sums_over_hands_as_the_release`) and the paper's success metric in
tests/residual/test_residual_metrics.py (`test_completion_ratio_is_the_fraction_of_rollouts_that_succeed`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from wbm.residual.config import RewardWeights, sharpa_residual_config
from wbm.residual.sharpa_task import ACTION_SIZE, contact_reward_terms, robot_support

from residual_data import BOX_LIFT


def _densest_frame(ref) -> int:
    return int(np.argmax(ref.contact_mask.sum(axis=(1, 2, 3))))


def test_release_basis_scores_flipped_normals_below_0_4(box_reference):
    """Before: the basis torque half was also divided by rc; flipped normals scored CWS 0.72."""
    ref = box_reference
    cfg = sharpa_residual_config(str(BOX_LIFT))
    b = np.asarray(ref.basis)  # (K, B, 6)
    force_share = np.mean(np.sum(b[..., :3] ** 2, -1))
    assert 0.4 < force_share < 0.6  # plain normalized standard normal: 0.5 in expectation (before: 0.06)
    f = _densest_frame(ref)
    pts, nrm, mask = ref.contact_pos_p[f], ref.contact_normal_p[f], ref.contact_mask[f]

    def cws(p, n):
        sigma_r = robot_support(p, n, mask, ref.basis, ref.part_rc, cfg.cone_mu, cfg.cone_edges)
        return float(contact_reward_terms(cfg, ref.sigma_h[f], sigma_r, pts, mask, p, mask)["cws"])

    assert cws(pts, nrm) == pytest.approx(1.0, abs=1e-5)
    assert cws(pts, -nrm) < 0.4  # pulling instead of pushing: most of the wrench space is lost (0.33; before 0.72)
    assert cws(pts + 0.03, nrm) > 0.9  # every point 3 cm off along each axis: a small loss (0.91; before 0.88)


def test_action_smoothing_keeps_0_3_of_the_previous_action(box_env):
    """Release `filter_residual`: applied = 0.3 previous + 0.7 new. Before: 0.3 new + 0.7 previous."""
    env = box_env
    cur, _, info = jax.jit(env.begin_reset)(jax.random.PRNGKey(0), env.eval_curriculum())
    control = jax.jit(env.control)
    a1 = jnp.asarray(np.linspace(-1.0, 1.0, ACTION_SIZE), jnp.float32)
    a2 = jnp.asarray(np.full(ACTION_SIZE, 0.5), jnp.float32)
    _, info = control(info, a1, cur, jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.asarray(info.task.smoothed), 0.7 * np.asarray(a1), atol=1e-6)
    _, info = control(info, a2, cur, jax.random.PRNGKey(2))
    np.testing.assert_allclose(np.asarray(info.task.smoothed), 0.3 * 0.7 * np.asarray(a1) + 0.7 * np.asarray(a2), atol=1e-6)


def test_fingers_reset_between_open_and_0_7_of_the_reference(box_env):
    """Release: q = u q_ref, u ~ U[0, 0.7) (0 = open). Before: q = (1 - u) q_ref, 30-100 % closed."""
    env = box_env
    assert np.all(env.open_pose == 0.0)
    keys = jax.random.split(jax.random.PRNGKey(5), 64)
    s = jax.jit(jax.vmap(env.initial_state, in_axes=(0, None)))(keys, env.default_curriculum())
    ref_q = np.asarray(env.ref_joint_pos)[np.asarray(s.task.start_frame)]  # (N, 2, 22)
    q = np.asarray(s.qpos)[:, env.finger_qpos]
    big = np.abs(ref_q) > 0.05
    u = (q / np.where(big, ref_q, 1.0))[big]
    assert u.min() >= -1e-6 and u.max() < 0.7 + 1e-6
    # One factor per hand, uniform on [0, 0.7): the mean is near 0.35 (before: 0.65).
    per_hand = np.where(big, q / np.where(big, ref_q, 1.0), np.nan)
    assert np.nanmean(per_hand) == pytest.approx(0.35, abs=0.07)


def test_object_task_is_the_release_keypoint_laplace_and_dominates_imitation():
    """Release: 6 keypoints at +-1 m per part, exp(-d / 0.1), weight 20; imitation 0.25 + 0.25.
    Before: Gaussian position/rotation kernels (weight 10) with no gradient beyond ~10 cm, imitation 3."""
    from wbm.rewards.tracking import object_keypoint_laplace, object_pos_exp

    cfg = sharpa_residual_config(str(BOX_LIFT))
    w = cfg.weights
    assert w.object_keypoints == 20.0 and w.object_pos == 0.0 and w.object_rot == 0.0 and w.relative == 0.0
    imitation = w.wrist_pos + w.wrist_rot + w.fingers
    assert imitation == pytest.approx(0.5) and w.object_keypoints / imitation == pytest.approx(40.0)
    assert (cfg.object_keypoint_offset, cfg.object_keypoint_scale) == (1.0, 0.1)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    kern = lambda p, q: float(object_keypoint_laplace(p, q, np.zeros(3), q0, 1.0, 0.1))  # noqa: E731
    assert kern(np.array([0.2, 0.0, 0.0]), q0) == pytest.approx(math.exp(-2.0), rel=1e-5)  # every keypoint 20 cm off
    a = 0.1
    qz = np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])
    chord = 2.0 * math.sin(a / 2)  # the 4 keypoints off the z axis move by this (1 m arms), the 2 on it stay
    assert kern(np.zeros(3), qz) == pytest.approx(math.exp(-(4 * chord / 6) / 0.1), rel=1e-5)
    # At 20 cm the Laplacian still pulls (slope 1/0.1 x e^-2 per m); the old Gaussian (sigma 5 cm) is flat.
    grad = lambda f: float(jnp.linalg.norm(jax.grad(f)(jnp.array([0.2, 0.0, 0.0]))))  # noqa: E731
    assert grad(lambda p: object_keypoint_laplace(p, q0, jnp.zeros(3), q0, 1.0, 0.1)) == pytest.approx(10 * math.exp(-2.0), rel=1e-4)
    assert grad(lambda p: object_pos_exp(p, jnp.zeros(3), 0.05)) < 1e-4  # 1.8e-5


def test_hands_and_fingers_collide_with_each_other(box_env):
    """The release keeps hand self-collision on. Before: no robot-robot pair, the hands passed through each other."""
    from robots.sharpa import constants as sc
    from robots.sharpa.model import self_collision_pairs

    m = box_env.mj_model
    assert sharpa_residual_config(str(BOX_LIFT)).hand_self_collision
    # 49 hand-hand + 2 x 5 neighbouring phalanges; the fingertips' 2 x 15 are pruned by measurement
    # (`SharpaResidualConfig.inter_finger_tip_collision`).
    assert m.npair == len(self_collision_pairs(inter_finger_tips=False)) == 59
    name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))  # noqa: E731
    pairs = {frozenset((name(a), name(b))) for a, b in zip(m.pair_geom1, m.pair_geom2)}
    assert frozenset(("left_index_MP_fit", "left_middle_MP_fit")) in pairs
    assert frozenset(("left_index_fingertip_collision", "left_middle_fingertip_collision")) not in pairs
    assert frozenset(("left_palm_radial_collision", "right_palm_ulnar_collision")) in pairs
    # Put the right palm onto the left one: MuJoCo C finds hand-hand contacts.
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    lq, rq = box_env.wrist_layout.qpos_adr
    d.qpos[rq : rq + 7] = d.qpos[lq : lq + 7]
    d.qpos[rq] += 0.01
    mujoco.mj_forward(m, d)
    body_side = lambda g: "left" if name(g).startswith("left_") else "right" if name(g).startswith("right_") else None  # noqa: E731
    hand_hand = [(c.geom1, c.geom2) for c in d.contact[: d.ncon] if {body_side(c.geom1), body_side(c.geom2)} == set(sc.SIDES)]
    assert len(hand_hand) >= 3


def test_reference_plays_at_half_speed_by_default(box_reference):
    """Release: the reference plays at 0.5x. Before: 1x, and no option."""
    from wbm.residual.reference import load_sharpa_reference
    from wbm.residual.sharpa_task import CONTROL_HZ

    assert sharpa_residual_config(str(BOX_LIFT)).playback_speed == 0.5
    half = box_reference
    full = load_sharpa_reference(BOX_LIFT, CONTROL_HZ, playback_speed=1.0)
    assert half.playback_speed == 0.5 and full.playback_speed == 1.0
    assert half.num_frames == 2 * full.num_frames - 1  # the same duration on a grid twice as dense
    # Frame 2t at 0.5x is demo time t / 20 s, frame t at 1x.
    np.testing.assert_allclose(half.part_pos_w[::2], full.part_pos_w, atol=1e-6)
    np.testing.assert_allclose(half.wrist_pos_w[::2], full.wrist_pos_w, atol=1e-6)
    np.testing.assert_allclose(half.joint_pos[::2], full.joint_pos, atol=1e-6)
    np.testing.assert_array_equal(half.basis, full.basis)
    with pytest.raises(ValueError, match="playback_speed"):
        load_sharpa_reference(BOX_LIFT, CONTROL_HZ, playback_speed=0.0)


def test_evaluation_follows_the_release_protocol_with_episodes_that_differ(box_env, tmp_path):
    """Frame 0, VOC 0, reference fingers; objects shifted by up to 1 cm by default so that the episodes differ
    (at 0, the release's protocol, they start on their reference and repeat one rollout: every "4 episodes" of
    2026-12-23 measured one); episodes, noise and invalid frames in every table."""
    from wbm.commands.residual import EvalResidual, TrainResidual
    from wbm.residual.evaluate import summary_markdown
    from wbm.residual.learners import residual_ppo_config
    from wbm.residual.train import EVAL_OBJECT_NOISE, RunConfig

    env = box_env
    run = RunConfig(task=env.cfg, learner=residual_ppo_config(2), variants=(), out=str(tmp_path))
    assert EVAL_OBJECT_NOISE == 0.01 and run.eval_object_noise == EVAL_OBJECT_NOISE
    assert EvalResidual(checkpoint=tmp_path).eval.object_noise == EVAL_OBJECT_NOISE == TrainResidual().eval_object_noise
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    init = jax.jit(jax.vmap(env.initial_state, in_axes=(0, None)))
    ra = env.voc_layout.root_qpos_adr[0]
    ref = np.broadcast_to(env.ref_part_pos[0, 0], (4, 3))
    for noise in (run.eval_object_noise, 0.0):
        s = init(keys, env.eval_curriculum(noise))
        assert np.all(np.asarray(s.task.start_frame) == 0) and np.all(np.asarray(s.task.voc_scale) == 0.0)
        np.testing.assert_allclose(np.asarray(s.qpos)[:, env.finger_qpos], np.broadcast_to(env.ref_joint_pos[0], (4, 2, 22)), atol=1e-6)
        box = np.asarray(s.qpos)[:, ra : ra + 3]
        offset = box - ref
        assert np.all(np.abs(offset[:, :2]) <= noise + 1e-6) and np.allclose(offset[:, 2], 0.0, atol=1e-6)
        starts = {tuple(np.round(b, 6)) for b in box}
        assert len(starts) == (4 if noise > 0 else 1)  # four episodes differ, or repeat one
    table = summary_markdown("t", {"run": {"episodes": 4, "completion_ratio": 0.5, "task_success": 0.0, "invalid_frames": 3, "object_noise_m": 0.01}})
    header, row = [l for l in table.splitlines() if l.startswith("| ")]
    assert header.rstrip().endswith("invalid_frames | episodes | object_noise_m |") and row.rstrip().endswith("| 3 | 4 | 0.010 |")
    assert "completion_ratio" in header and "task_success" in header


def test_training_results_table_states_episodes_noise_and_invalid_frames(tmp_path):
    from wbm.residual.train import Variant, eval_line, write_results

    e = {"episodes": 32, "task_success": 1.0, "completion_ratio": 0.8125, "add_auc": 0.588, "invalid_frames": 125}
    results = {
        "demo": "data/demos/box_lift.npz", "robot": "sharpa_bimanual", "runs_side_by_side": 1, "device": "cpu",
        "num_envs_per_run": 2, "num_steps": 10, "iterations": 1, "env_steps_per_run": 20, "wall_minutes": 1.0,
        "compile_s": 1.0, "eval_s": 1.0, "gpu_minutes_per_run": 1.0, "eval_episodes": 32, "eval_object_noise_m": 0.01,
        "runs": {"cws_s0": {"contact_reward": "cws", "seed": 0, "final_voc_scale": 0.0, "eval": e}},
    }
    write_results(tmp_path, results)
    lines = (tmp_path / "results.md").read_text().splitlines()
    header = next(l for l in lines if l.startswith("| run |")).split(" | ")
    row = next(l for l in lines if l.startswith("| cws_s0 |")).split(" | ")
    cell = dict(zip(header, row))
    assert (cell["episodes"], cell["object noise cm"], cell["invalid frames"]) == ("32", "1", "125")
    assert any("32 episodes per run" in l and "up to 1 cm" in l for l in lines)
    line = eval_line([Variant("cws", 0)], [e], 32, 0.01)
    assert "invalid frames 125" in line and line.endswith("(32 episodes, objects shifted by up to 1 cm)")


def test_ppo_starts_at_the_release_std():
    """Release: initial std 0.1. Before: PPO started at 0.5."""
    from wbm.commands.residual import TrainResidual
    from wbm.residual.learners import residual_ppo_config

    assert residual_ppo_config(4).network.init_std == 0.1
    assert TrainResidual().ppo.network.init_std == 0.1


def test_reward_weights_are_data_with_every_term_logged():
    """The new object term is a curriculum weight like every other (vmapped variants differ only in numbers)."""
    from wbm.residual.config import TERM_NAMES, weights_to_dict

    assert "object_keypoints" in TERM_NAMES
    assert weights_to_dict(RewardWeights())["w/object_keypoints"] == 20.0
