"""Plans: robot frame from a demo, human -> G1 wrist mapping, plan.npz round trip, `wbm plan`."""

import math

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm import math as rot
from wbm.motion.kinematics import stand_target_poses
from wbm.motion.kinematics import body_poses
from wbm.motion.plan import (
    PlanFormatError,
    human_wrist_to_g1_wrist,
    load_plan,
    plan_from_wrists,
    robot_frame_from_demo,
    robot_to_world,
    save_plan,
    world_to_robot,
)
from wbm.math import min_jerk


def test_robot_frame_faces_the_objects_at_the_standoff():
    wrists = np.zeros((5, 2, 3))
    wrists[:, 0] = [1.0, 1.2, 0.9]
    wrists[:, 1] = [1.0, 0.8, 0.9]  # midpoint (1, 1)
    objects = np.tile(np.array([[1.0, 2.0, 0.8], [1.0, 2.2, 0.8]]), (5, 1, 1))  # centroid (1, 2.1): along +y
    pos, quat = robot_frame_from_demo(wrists, objects, standoff=0.4)
    np.testing.assert_allclose(pos, [1.0, 1.7, 0.0], atol=1e-12)
    np.testing.assert_allclose(rot.quat_rotate(quat, [1.0, 0, 0]), [0, 1.0, 0], atol=1e-12)  # robot x -> world y
    # The objects land 0.4 m straight ahead of the pelvis in the robot frame, heights unchanged.
    p_r, _ = world_to_robot(objects[0], np.tile([1.0, 0, 0, 0], (2, 1)), pos, quat)
    np.testing.assert_allclose(p_r.mean(axis=0), [0.4, 0.0, 0.8], atol=1e-12)
    back, _ = robot_to_world(p_r, np.tile([1.0, 0, 0, 0], (2, 1)), pos, quat)
    np.testing.assert_allclose(back, objects[0], atol=1e-12)


def test_human_wrist_axes_map_to_the_g1_wrist_axes():
    # Human wrist frames of both hands: fingers along +x, palm down (-z_world = palm normal -> z_h = +z).
    q_h = np.tile([1.0, 0.0, 0.0, 0.0], (1, 2, 1))
    _, q_g = human_wrist_to_g1_wrist(np.zeros((1, 2, 3)), q_h)
    for side, palm_axis in ((0, [0, -1.0, 0]), (1, [0, 1.0, 0])):  # G1 palm normal: -y left, +y right
        np.testing.assert_allclose(rot.quat_rotate(q_g[0, side], [1.0, 0, 0]), [1.0, 0, 0], atol=1e-12)  # fingers
        np.testing.assert_allclose(rot.quat_rotate(q_g[0, side], palm_axis), [0, 0, -1.0], atol=1e-12)  # palm down


def _demo_like(num_frames=45):
    """Human wrists moving from a rest pose toward a box 0.45 m ahead at table height."""
    rest = np.array([[0.2, 0.2, 0.9], [0.2, -0.2, 0.9]])
    grasp = np.array([[0.42, 0.16, 0.85], [0.42, -0.16, 0.85]])
    s = min_jerk(np.arange(num_frames) / (num_frames - 10))
    wrist_pos = rest[None] + s[:, None, None] * (grasp - rest)[None]
    # Fingers forward, palms facing each other: left palm -> -y_world, right palm -> +y_world.
    q_left = rot.quat_from_rotvec(np.array([-math.pi / 2, 0, 0]))  # human z (back of hand) -> +y_world
    q_right = rot.quat_from_rotvec(np.array([math.pi / 2, 0, 0]))  # human z -> -y_world
    wrist_quat = np.tile(np.stack([q_left, q_right]), (num_frames, 1, 1))
    objects = np.tile(np.array([[[0.5, 0.0, 0.85]]]), (num_frames, 1, 1))
    return wrist_pos, wrist_quat, objects


def test_plan_from_wrists_round_trip(tmp_path):
    wrist_pos, wrist_quat, objects = _demo_like()
    demo = tmp_path / "demo.npz"
    demo.write_bytes(b"not really a demo, only hashed")
    plan = plan_from_wrists(wrist_pos, wrist_quat, objects, 30.0, demo_path=str(demo))
    assert plan.planner == "ik" and plan.hand_reference == "open"
    assert not plan.unreachable.any() and plan.wrist_pos_err.max() < 0.01
    np.testing.assert_allclose(plan.motion.hand_joint_pos, 0.0)  # open hand
    # The motion's wrists, mapped back to the world, land on the human wrists.
    wp, wq = body_poses(plan.motion, c.WRIST_BODIES)
    wp_w, _ = robot_to_world(wp, wq, plan.world_from_robot_pos, plan.world_from_robot_quat)
    np.testing.assert_allclose(wp_w, wrist_pos, atol=0.01)
    assert len(plan.demo_sha256) == 64

    path = save_plan(tmp_path / "demo.plan.npz", plan)
    back = load_plan(path)
    np.testing.assert_allclose(back.motion.joint_pos, plan.motion.joint_pos, atol=1e-5)
    np.testing.assert_allclose(back.target_pos, plan.target_pos, atol=1e-6)
    np.testing.assert_allclose(back.world_from_robot_quat, plan.world_from_robot_quat, atol=1e-12)
    assert back.planner_settings["standoff"] == plan.planner_settings["standoff"]
    assert back.planner_settings["iterations"] == 4
    assert back.target_frames == c.WRIST_BODIES and back.demo_sha256 == plan.demo_sha256
    # A plan is also a valid motion file.
    from wbm.motion.format import load_motion

    assert load_motion(path).num_frames == plan.motion.num_frames


def test_load_plan_rejects_a_motion_file_and_missing_fields(tmp_path):
    from wbm.motion.format import save_motion, standing_motion

    p = save_motion(tmp_path / "m.npz", standing_motion(3))
    with pytest.raises(PlanFormatError, match="wbm.plan"):
        load_plan(p)
    wrist_pos, wrist_quat, objects = _demo_like(15)
    plan_path = save_plan(tmp_path / "p.npz", plan_from_wrists(wrist_pos, wrist_quat, objects, 30.0))
    with np.load(plan_path) as z:
        data = {k: z[k] for k in z.files if k != "wrist_pos_err"}
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(PlanFormatError, match="wrist_pos_err is missing"):
        load_plan(tmp_path / "bad.npz")


def test_stand_targets_are_the_keyframe_wrists():
    pos, quat = stand_target_poses()
    from wbm.motion.format import standing_motion

    p, q = body_poses(standing_motion(1), c.WRIST_BODIES)
    np.testing.assert_allclose(pos, p[0], atol=1e-6)
    np.testing.assert_allclose(rot.quat_angle_between(quat, q[0]), 0.0, atol=1e-6)
