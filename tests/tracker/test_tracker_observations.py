"""Observation builders by hand, the reference table, the scene's collision pairs."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from tracker_helpers import CLIPS, MOTIONS, c_view, info_at
from wbm.math import quat_from_axis_angle, quat_mul
from wbm.motion.format import load_motion, resample_motion
from wbm.motion.kinematics import reference_from_motion
from wbm.sim.scene import candidate_collision_pairs
from wbm.tracker.config import TRACKED_BODIES, tracker_env_config
from wbm.tracker.observations import layout_slices, policy_layout, policy_observation, rot6d
from wbm.tracker.reference import window_indices


def _yaw(angle):
    return np.asarray(quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), angle), np.float32)


def test_policy_observation_blocks_by_hand():
    rng = np.random.default_rng(0)
    default = rng.normal(size=29).astype(np.float32)
    q, qd, a = rng.normal(size=(3, 29)).astype(np.float32)
    offset = np.full(29, 0.01, np.float32)
    roll90 = np.asarray(quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), math.pi / 2), np.float32)
    anchor_quat = _yaw(math.pi / 2)
    anchor_pos = np.array([1.0, 2.0, 0.8], np.float32)
    ref_joint = rng.normal(size=(4, 29)).astype(np.float32)
    ref_pos = np.tile(anchor_pos + np.array([0.0, 1.0, 0.0], np.float32), (4, 1))  # 1 m along world +y
    ref_quat = np.stack([anchor_quat, np.asarray(quat_mul(_yaw(math.pi / 2), anchor_quat)), anchor_quat, anchor_quat])
    obs = np.asarray(
        policy_observation(roll90, [0.1, 0.2, 0.3], q, qd, a, anchor_pos, anchor_quat, ref_joint, ref_pos, ref_quat, default, offset)
    )
    layout = policy_layout(4)
    sl = layout_slices(layout)
    assert obs.shape == (245,) and sum(n for _, n in layout) == 245
    np.testing.assert_allclose(obs[sl["gravity_b"]], [0.0, -1.0, 0.0], atol=1e-6)  # rolled 90 deg about x
    np.testing.assert_allclose(obs[sl["base_ang_vel_b"]], [0.1, 0.2, 0.3], atol=1e-7)
    np.testing.assert_allclose(obs[sl["joint_pos"]], q - default - offset, atol=1e-6)
    np.testing.assert_allclose(obs[sl["joint_vel"]], qd, atol=1e-7)
    np.testing.assert_allclose(obs[sl["last_action"]], a, atol=1e-7)
    np.testing.assert_allclose(obs[sl["ref_joint_pos"]], (ref_joint - default).reshape(-1), atol=1e-6)
    # The anchor faces world +y, so 1 m along +y is 1 m straight ahead (+x of the anchor frame).
    np.testing.assert_allclose(obs[sl["ref_anchor_pos_b"]].reshape(4, 3), np.tile([1.0, 0.0, 0.0], (4, 1)), atol=1e-6)
    rot = obs[sl["ref_anchor_rot6d_b"]].reshape(4, 6)
    np.testing.assert_allclose(rot[0], [1, 0, 0, 1, 0, 0], atol=1e-6)  # same orientation
    np.testing.assert_allclose(rot[1], [0, -1, 1, 0, 0, 0], atol=1e-6)  # 90 deg more yaw: columns x' = y, y' = -x
    np.testing.assert_allclose(np.asarray(rot6d(jnp.asarray(_yaw(0.0)))), [1, 0, 0, 1, 0, 0], atol=1e-7)


def test_window_indices_hold_the_last_frame():
    np.testing.assert_array_equal(window_indices(np.int32(95), np.int32(100), (1, 2, 5, 10)), [96, 97, 100, 100])
    np.testing.assert_array_equal(
        np.asarray(window_indices(jnp.asarray([0, 99]), jnp.asarray([100, 100]), (1, 2, 5, 10))), [[1, 2, 5, 10], [100, 100, 100, 100]]
    )


def test_the_reference_table_is_the_motion_reference_at_50_hz(table):
    motion = load_motion(MOTIONS / f"{CLIPS[1]}.npz")
    ref = reference_from_motion(resample_motion(motion, 50.0), TRACKED_BODIES)
    sl = table.clip_slice(1)
    assert table.clip_length[1] == ref.num_frames == sl.stop - sl.start
    assert table.frame_clip[sl.start] == 1 and table.frame_clip[sl.start - 1] == 0
    for field in ("root_pos_w", "joint_pos", "body_pos_w", "body_quat_w", "body_lin_vel_w", "hand_joint_pos"):
        np.testing.assert_allclose(table.frames[field][sl], getattr(ref, field), atol=1e-5, err_msg=field)
    assert table.fingerprint() == table.fingerprint() and len(table.fingerprint()) == 40


def test_only_the_sole_spheres_touch_the_floor(eval_env):
    m = eval_env.mj_model
    pairs = candidate_collision_pairs(m)
    names = sorted(tuple(sorted((m.geom(a).name, m.geom(b).name))) for a, b in pairs)
    assert len(pairs) == 8  # 4 sole spheres per foot against the floor (33 with every robot primitive)
    assert all("floor" in n and any(g in n for g in c.FOOT_GEOMS) for n in names)


def test_env_sizes_and_action_scale(eval_env):
    env = eval_env
    assert env.policy_obs_size == 245 and env.critic_obs_size == 451
    assert env.action_size == 29
    # 0.25 x effort / kp: hip pitch (7520-14) 0.547, knee (7520-22) 0.351, ankle (2 x 5020, 35 N m) 0.307,
    # shoulder (5020) 0.439, wrist pitch (4010) 0.0745 rad.
    scale = dict(zip(c.BODY_JOINTS, env.action_scale))
    for joint, value in (
        ("left_hip_pitch_joint", 0.547),
        ("left_knee_joint", 0.351),
        ("left_ankle_pitch_joint", 0.307),
        ("left_shoulder_pitch_joint", 0.439),
        ("left_wrist_pitch_joint", 0.0745),
    ):
        assert scale[joint] == pytest.approx(value, abs=2e-3), joint


def test_observe_on_the_reference_sees_zero_anchor_deltas(eval_env):
    env = eval_env
    clip, frame = 1, 40
    q, v = env.reference_qpos(clip)[frame], env.reference_qvel(clip)[frame]
    obs = env.observe(c_view(env, q, v), info_at(env, clip, frame), None)
    pol = np.asarray(obs["policy"])
    crit = np.asarray(obs["critic"])
    np.testing.assert_array_equal(crit[: pol.size], pol)  # eval: no noise, the critic starts with the policy obs
    sl = layout_slices(env.policy_layout)
    np.testing.assert_allclose(pol[sl["joint_pos"]], env.table.frames["joint_pos"][env.table.clip_start[1] + frame] - env.default_joint_pos, atol=1e-5)
    # Future anchor poses relative to the robot's anchor: 1, 2, 5, 10 frames ahead of a slow motion are close.
    future = pol[sl["ref_anchor_pos_b"]].reshape(4, 3)
    assert np.all(np.linalg.norm(future, axis=1) < 0.1)
    assert tracker_env_config().future_steps == (1, 2, 5, 10)


def test_untrained_tracker_checkpoint_has_the_trained_contract(train_env, tmp_path):
    """`save_untrained_tracker` (tests and CPU smoke runs of the residual tasks) stores what a trained one does."""
    import numpy as np

    from wbm.tracker.policy import TrackerPolicy, default_tracker_spec, save_untrained_tracker, tracker_spec

    assert default_tracker_spec() == tracker_spec(train_env)
    policy = TrackerPolicy.load(save_untrained_tracker(tmp_path / "tracker", seed=3, hidden=(16,)))
    assert policy.spec == tracker_spec(train_env) and policy.checkpoint.iteration == 0
    obs = np.random.default_rng(0).normal(size=policy.obs_size).astype(np.float32)
    targets = np.asarray(policy.policy(obs))
    assert targets.shape == (29,) and np.all(np.isfinite(targets))
    # The targets are the observation's next reference plus scale x action (the policy's contract).
    ref_next = obs[policy._next_ref][:29] + np.asarray(policy.spec.default_joint_pos)
    np.testing.assert_allclose(targets, ref_next + np.asarray(policy.spec.action_scale) * np.asarray(policy.action(obs)), atol=1e-6)
