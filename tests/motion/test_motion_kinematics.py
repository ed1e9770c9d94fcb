"""Forward kinematics (MuJoCo C) against placo, velocities against finite differences."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.g1_dex3 import constants as c
from wbm import math as rot
from wbm.motion.format import standing_motion
from wbm.motion.kinematics import (
    body_poses,
    g1_mj_model,
    motion_qpos,
    reference_from_motion,
    root_angular_velocity_w,
)

BODIES = (c.ROOT_BODY, c.ANCHOR_BODY) + c.FOOT_BODIES + c.WRIST_BODIES + c.PALM_BODIES + ("left_hand_index_1_link",)


def _random_motion(num_frames=40, fps=50.0, seed=0):
    """Smooth random motion: joints and root as low-frequency sines within joint ranges."""
    rng = np.random.default_rng(seed)
    model = g1_mj_model()
    t = np.arange(num_frames)[:, None] / fps
    lo = np.array([model.jnt_range[model.joint(j).id, 0] for j in c.BODY_JOINTS])
    hi = np.array([model.jnt_range[model.joint(j).id, 1] for j in c.BODY_JOINTS])
    mid, amp = (lo + hi) / 2, (hi - lo) / 4
    joint_pos = mid + amp * np.sin(2 * np.pi * rng.uniform(0.2, 1.0, 29) * t + rng.uniform(0, 6, 29))
    rotvec = 0.4 * np.sin(2 * np.pi * 0.5 * t + rng.uniform(0, 6, 3))
    m = standing_motion(num_frames, fps)
    return dataclasses.replace(
        m,
        root_pos=m.root_pos + 0.1 * np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 6, 3)),
        root_quat=rot.quat_from_rotvec(rotvec),
        joint_pos=joint_pos,
        hand_joint_pos=m.hand_joint_pos + 0.2 * np.sin(2 * np.pi * t),
    )


def test_fk_matches_placo_on_random_configurations():
    from robots.g1_dex3.placo_model import load_robot, placo_q_from_pose

    motion = _random_motion(num_frames=5)
    pos, quat = body_poses(motion, BODIES)
    robot = load_robot()
    for t in range(motion.num_frames):
        joints = np.concatenate([motion.joint_pos[t], motion.hand_joint_pos[t]])
        robot.state.q = placo_q_from_pose(robot, motion.root_pos[t], motion.root_quat[t], joints)
        robot.update_kinematics()
        for b, name in enumerate(BODIES):
            T = robot.get_T_world_frame(name)
            np.testing.assert_allclose(pos[t, b], T[:3, 3], atol=1e-6, err_msg=name)
            np.testing.assert_allclose(rot.quat_angle_between(quat[t, b], rot.matrix_to_quat(T[:3, :3])), 0.0, atol=1e-6)


def test_root_angular_velocity_is_exact_for_constant_rate():
    fps, omega_w = 30.0, np.array([0.3, -1.2, 2.0])
    t = np.arange(20) / fps
    q0 = rot.quat_from_rotvec(np.array([0.5, 0.1, -0.3]))
    quat = rot.quat_mul(rot.quat_from_rotvec(t[:, None] * omega_w), q0)  # q(t) = exp(w t) q0: world-frame w
    np.testing.assert_allclose(root_angular_velocity_w(quat, 1 / fps), np.tile(omega_w, (20, 1)), atol=1e-9)


def test_reference_velocities_agree_with_finite_differences_of_poses():
    motion = _random_motion(num_frames=80, fps=200.0)
    ref = reference_from_motion(motion, BODIES)
    dt = 1 / motion.fps
    inner = slice(2, -2)
    # Linear: central difference of the body origins (O(dt^2) apart).
    fd_lin = np.gradient(ref.body_pos_w, dt, axis=0)
    np.testing.assert_allclose(ref.body_lin_vel_w[inner], fd_lin[inner], atol=1e-2)
    # Angular: from consecutive body orientations, world frame.
    q = ref.body_quat_w
    fd_ang = rot.quat_to_rotvec(rot.quat_mul(q[2:], rot.quat_conj(q[:-2]))) / (2 * dt)
    np.testing.assert_allclose(ref.body_ang_vel_w[2:-2], fd_ang[1:-1], rtol=2e-2, atol=1e-2)  # O(dt^2) apart
    # The root entries are the root fields; body frame = world rotated back.
    np.testing.assert_allclose(ref.body_pos_w[:, 0], ref.root_pos_w, atol=1e-12)
    np.testing.assert_allclose(ref.body_lin_vel_w[:, 0], ref.root_lin_vel_w, atol=1e-9)
    np.testing.assert_allclose(ref.body_ang_vel_w[:, 0], ref.root_ang_vel_w, atol=1e-9)
    np.testing.assert_allclose(rot.quat_rotate(ref.root_quat_w, ref.root_ang_vel_b), ref.root_ang_vel_w, atol=1e-12)
    np.testing.assert_allclose(ref.joint_vel[inner], np.gradient(motion.joint_pos, dt, axis=0)[inner], atol=1e-9)


def test_body_velocity_equals_mujoco_object_velocity():
    import mujoco

    motion = _random_motion(num_frames=3)
    ref = reference_from_motion(motion, BODIES)
    model = g1_mj_model()
    data = mujoco.MjData(model)
    data.qpos[:] = motion_qpos(motion, model)[1]
    from robots.g1_dex3.model import qvel_indices

    data.qvel[:3] = ref.root_lin_vel_w[1]
    data.qvel[3:6] = ref.root_ang_vel_b[1]
    data.qvel[qvel_indices(model)] = np.concatenate([ref.joint_vel[1], ref.hand_joint_vel[1]])
    mujoco.mj_forward(model, data)
    res = np.zeros(6)
    for b, name in enumerate(BODIES):
        # XBODY: the body frame origin (mjOBJ_BODY would be the COM frame)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, model.body(name).id, res, 0)
        np.testing.assert_allclose(ref.body_ang_vel_w[1, b], res[:3], atol=1e-10)
        np.testing.assert_allclose(ref.body_lin_vel_w[1, b], res[3:], atol=1e-10)


def test_reference_resamples_to_the_tracker_rate():
    motion = _random_motion(num_frames=31, fps=30.0)
    ref = reference_from_motion(motion, (c.ROOT_BODY,), fps=50.0)
    assert ref.fps == 50.0 and ref.num_frames == 51
    np.testing.assert_allclose(ref.root_pos_w[-1], motion.root_pos[-1], atol=1e-9)


def test_com_of_the_standing_keyframe_is_over_the_feet():
    ref = reference_from_motion(standing_motion(2), c.FOOT_BODIES)
    com = ref.com_pos_w[0]
    feet = ref.body_pos_w[0]
    assert feet[1, 1] < com[1] < feet[0, 1]
    assert -0.06 < com[0] - feet[0, 0] < 0.135  # inside the soles' x span
    np.testing.assert_allclose(ref.body_lin_vel_w, 0.0, atol=1e-12)


def test_unknown_body_name_is_reported():
    with pytest.raises(KeyError, match="not bodies"):
        body_poses(standing_motion(1), ("left_hand",))


def test_numpy_rotations_match_wbm_math():
    from wbm import math as wm

    q1 = rot.quat_xyzw_to_wxyz(Rotation.random(16, random_state=1).as_quat())
    q2 = rot.quat_xyzw_to_wxyz(Rotation.random(16, random_state=2).as_quat())
    v = np.random.default_rng(0).normal(size=(16, 3))
    np.testing.assert_allclose(rot.quat_mul(q1, q2), wm.quat_mul(q1, q2), atol=1e-6)
    np.testing.assert_allclose(rot.quat_rotate(q1, v), wm.quat_rotate(q1, v), atol=1e-5)
    np.testing.assert_allclose(rot.quat_to_matrix(q1), wm.quat_to_matrix(q1), atol=1e-6)
    np.testing.assert_allclose(rot.matrix_to_quat(rot.quat_to_matrix(q1)), wm.quat_canonical(q1), atol=1e-6)
    np.testing.assert_allclose(rot.quat_angle_between(q1, q2), wm.quat_angle_between(q1, q2), atol=1e-5)
    np.testing.assert_allclose(rot.quat_to_rotvec(q1), wm.quat_to_rotvec(q1), atol=1e-5)
    e = np.random.default_rng(1).uniform(-3, 3, size=(16, 3))
    np.testing.assert_allclose(rot.quat_to_matrix(rot.euler_xyz_to_quat(e)), wm.quat_to_matrix(wm.euler_xyz_to_quat(e)), atol=1e-5)
    np.testing.assert_allclose(rot.quat_slerp(q1, q2, np.full(16, 0.3)), wm.quat_slerp(q1, q2, np.full(16, 0.3)), atol=1e-5)


def test_upper_body_effort_is_gravity_standing_and_grows_with_speed():
    """Inverse dynamics of the waist and arms: standing still needs only gravity's torque (small, nonzero); the
    same clip played 3 times faster needs more (accelerations x 9)."""
    import pathlib

    from wbm.motion.format import load_motion
    from wbm.motion.kinematics import UPPER_BODY_JOINTS, upper_body_effort

    still = upper_body_effort(standing_motion(8))
    assert still.shape == (8, len(UPPER_BODY_JOINTS)) and 0.0 < still.max() < 0.5
    np.testing.assert_allclose(still, np.broadcast_to(still[0], still.shape), atol=1e-9)  # no motion: the same torque every frame
    wave = load_motion(pathlib.Path(__file__).resolve().parents[2] / "data" / "motions" / "0005_wave.npz")
    slow, fast = upper_body_effort(wave).max(), upper_body_effort(dataclasses.replace(wave, fps=3 * wave.fps)).max()
    assert fast > 1.5 * slow, (slow, fast)
