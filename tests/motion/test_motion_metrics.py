"""Motion quality metrics on toy motions with hand-computed values."""

import dataclasses

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.motion.format import standing_motion
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import body_joint_limits, motion_metrics, zmp_xy
from wbm.motion.support import convex_hull_clockwise, signed_distance_to_polygon


def test_standing_still_is_clean():
    m = motion_metrics(standing_motion(20))
    assert m["foot_slide_max_cm_per_frame"] == 0.0
    assert m["foot_contact_frac"] == 1.0
    assert m["com_outside_frac"] == 0.0 and m["com_margin_min_m"] > 0.02
    assert m["ground_penetration_max_m"] < 1e-9
    assert m["joint_limit_violation_frac"] == 0.0
    assert m["joint_vel_max_abs_rad_s"] == 0.0 and m["joint_jerk_max_abs_rad_s3"] == 0.0


def test_root_translation_slides_the_feet_by_exactly_that_much():
    s = standing_motion(11)
    root = s.root_pos.copy()
    root[:, 0] += 0.01 * np.arange(11)  # 1 cm per frame, feet stay at ground height
    m = motion_metrics(dataclasses.replace(s, root_pos=root))
    assert m["foot_slide_mean_cm_per_frame"] == pytest.approx(1.0, abs=1e-9)
    assert m["foot_slide_max_cm_per_frame"] == pytest.approx(1.0, abs=1e-9)
    assert m["root_lin_vel_max_m_s"] == pytest.approx(0.3, abs=1e-9)  # 1 cm * 30 fps


def test_lifted_feet_do_not_count_as_sliding_and_leave_no_support():
    s = standing_motion(10)
    root = s.root_pos.copy()
    root[5:, 2] += 0.05  # jump 5 cm on frame 5 ...
    root[5:, 0] += 0.01 * np.arange(5)  # ... and drift while airborne
    m = motion_metrics(dataclasses.replace(s, root_pos=root))
    assert m["foot_contact_frac"] == pytest.approx(0.5)
    assert m["foot_slide_max_cm_per_frame"] == 0.0
    assert m["com_outside_frac"] == pytest.approx(0.5)  # no polygon in the air


def test_ground_penetration_depth():
    s = standing_motion(4)
    root = s.root_pos.copy()
    root[2:, 2] -= 0.004  # sink 4 mm on the last two frames
    m = motion_metrics(dataclasses.replace(s, root_pos=root))
    assert m["ground_penetration_max_m"] == pytest.approx(0.004, abs=1e-5)  # the keyframe sole sits ~2 um up
    assert m["ground_penetration_frac"] == pytest.approx(0.5)


def test_joint_limit_violations():
    s = standing_motion(10)
    lo, hi = body_joint_limits()
    q = s.joint_pos.copy()
    k = c.BODY_JOINTS.index("left_knee_joint")
    q[3, k] = hi[k] + 0.12
    q[7, k] = hi[k] + 0.05
    m = motion_metrics(dataclasses.replace(s, joint_pos=q))
    assert m["joint_limit_violation_frac"] == pytest.approx(0.2)
    assert m["joint_limit_violation_max_rad"] == pytest.approx(0.12, abs=1e-9)


def test_velocity_and_jerk_of_a_cubic():
    fps = 50.0
    t = np.arange(25) / fps
    s = standing_motion(25, fps)
    q = s.joint_pos.copy()
    w = c.BODY_JOINTS.index("waist_yaw_joint")
    q[:, w] = 0.5 * t + 2.0 * t**3  # jerk = 12 rad/s^3 everywhere
    m = motion_metrics(dataclasses.replace(s, joint_pos=q))
    assert m["joint_jerk_max_abs_rad_s3"] == pytest.approx(12.0, rel=1e-6)
    assert m["joint_jerk_mean_abs_rad_s3"] == pytest.approx(12.0 / 29, rel=1e-6)
    v_end = (q[-1, w] - q[-2, w]) * fps  # the largest speed: the one-sided difference at the end
    assert m["joint_vel_max_abs_rad_s"] == pytest.approx(v_end, rel=1e-9)


def test_wrist_errors_against_offset_targets():
    s = standing_motion(6)
    pos, quat = body_poses(s, c.WRIST_BODIES)
    target_pos = pos + np.array([0.0, 0.0, 0.03])
    angle = np.radians(10.0)
    rot_z = np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])
    from wbm.math import quat_mul

    m = motion_metrics(s, target_pos=target_pos, target_quat=quat_mul(quat, rot_z))
    assert m["wrist_pos_err_max_m"] == pytest.approx(0.03, abs=1e-9)
    assert m["wrist_pos_err_mean_m"] == pytest.approx(0.03, abs=1e-9)
    assert m["wrist_rot_err_max_rad"] == pytest.approx(angle, abs=1e-9)


def test_polygon_helpers_hand_computed():
    square = convex_hull_clockwise(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))
    assert len(square) == 4
    area2 = np.sum(square[:, 0] * np.roll(square[:, 1], -1) - np.roll(square[:, 0], -1) * square[:, 1])
    assert area2 < 0  # clockwise: negative signed area
    assert signed_distance_to_polygon(np.array([0.5, 0.5]), square) == pytest.approx(0.5)
    assert signed_distance_to_polygon(np.array([0.5, 0.9]), square) == pytest.approx(0.1)
    assert signed_distance_to_polygon(np.array([1.3, 0.5]), square) == pytest.approx(-0.3)


def test_standing_with_soles_1_to_3_cm_up_is_supported():
    """Real retargeted clips stand with their soles 1-3 cm above z = 0: the COM is inside its support."""
    s = standing_motion(9)
    root = s.root_pos.copy()
    root[:, 2] += np.linspace(0.01, 0.03, 9)
    m = motion_metrics(dataclasses.replace(s, root_pos=root))
    assert m["com_outside_frac"] == 0.0 and m["com_margin_min_m"] > 0.02


def test_a_sole_2_cm_below_the_floor_is_2_cm_of_penetration():
    s = standing_motion(5)
    root = s.root_pos.copy()
    root[3, 2] -= 0.02
    m = motion_metrics(dataclasses.replace(s, root_pos=root))
    assert m["ground_penetration_max_m"] == pytest.approx(0.02, abs=1e-5)
    assert m["ground_penetration_frac"] == pytest.approx(0.2)


def test_a_joint_at_twice_its_velocity_limit_for_k_steps_is_k_violations():
    from wbm.motion.metrics import body_joint_velocity_limits

    fps, k = 30.0, 4
    s = standing_motion(20, fps)
    j = c.BODY_JOINTS.index("left_elbow_joint")
    v = 2.0 * body_joint_velocity_limits()[j]
    q = s.joint_pos.copy()
    q[6 : 6 + k + 1, j] += v / fps * np.arange(k + 1)  # k steps at 2x the limit from frame 6 ...
    q[6 + k + 1 :, j] = q[6 + k, j]  # ... then it holds
    m = motion_metrics(dataclasses.replace(s, joint_pos=q))
    assert m["joint_vel_violations"] == k
    assert m["joint_vel_violation_frac"] == pytest.approx(k / 19)


def test_motion_errors_hand_computed():
    from wbm.motion.metrics import motion_errors

    s = standing_motion(6)
    root = s.root_pos.copy()
    root[:, 0] += 0.05  # the whole body 5 cm forward: global error 5 cm, root-relative 0
    q = s.joint_pos.copy()
    w = c.BODY_JOINTS.index("waist_yaw_joint")
    k = c.BODY_JOINTS.index("left_knee_joint")
    q[:, w] += 0.3
    q[:3, k] += 0.12
    moved = dataclasses.replace(s, root_pos=root)
    e = motion_errors(moved, s)
    assert e["mpjpe_global_m"] == pytest.approx(0.05, abs=1e-9) and e["mpjpe_root_rel_m"] == pytest.approx(0.0, abs=1e-9)
    e = motion_errors(dataclasses.replace(s, joint_pos=q), s)
    assert e["joint_err_waist_rad"] == pytest.approx(0.1)  # 0.3 on one of 3 waist joints
    assert e["joint_err_legs_rad"] == pytest.approx(0.12 / 2 / 12)  # half the frames, one of 12 leg joints
    assert e["joint_err_arms_rad"] == 0.0
    assert e["mpjpe_root_rel_m"] > 0.01  # the waist turn moves the upper body


def test_zmp_of_a_still_com_is_the_com():
    com = np.tile([0.03, -0.01, 0.7], (12, 1))
    np.testing.assert_allclose(zmp_xy(com, 30.0), com[:, :2], atol=1e-12)


def test_zmp_of_a_constant_acceleration_is_offset_by_height_over_g_times_it():
    fps, a = 50.0, 2.0  # m/s^2 forward
    t = np.arange(40) / fps
    com = np.stack([0.5 * a * t**2, np.zeros_like(t), np.full_like(t, 0.7)], 1)
    z = zmp_xy(com, fps)
    # Away from the ends (the moving average and the differences see a parabola there), the ZMP is behind the COM
    # by z / g * a = 0.7 / 9.81 * 2 = 0.1427 m, less what the 5-frame moving average lifts a parabola by:
    # a / 2 * mean(k^2) / fps^2 = 1 * 2 / 2500 = 0.0008 m.
    inner = slice(4, -4)
    np.testing.assert_allclose((com[inner, 0] - z[inner, 0]), 0.7 / 9.81 * a - 0.5 * a * 2.0 / fps**2, atol=1e-9)
    np.testing.assert_allclose(z[inner, 1], 0.0, atol=1e-12)


def test_standing_still_keeps_the_zmp_on_the_com():
    m = motion_metrics(standing_motion(20))
    assert m["zmp_outside_frac"] == 0.0
    assert m["zmp_margin_min_m"] == pytest.approx(m["com_margin_min_m"], abs=1e-9)


def test_a_hard_sway_puts_the_zmp_outside_while_the_com_stays_inside():
    s = standing_motion(60)
    root = s.root_pos.copy()
    t = np.arange(60) / s.fps
    root[:, 0] += 0.03 * np.sin(2 * np.pi * 3.0 * t)  # 3 Hz, +-3 cm: peak acceleration 10.7 m/s^2, ZMP ~0.75 m off
    m = motion_metrics(dataclasses.replace(s, root_pos=root))
    assert m["com_outside_frac"] == 0.0  # the feet move with the root: the COM stays over them
    assert m["zmp_outside_frac"] > 0.5 and m["zmp_margin_min_m"] < -0.3
    slow = root.copy()
    slow[:, 0] = s.root_pos[:, 0] + 0.03 * np.sin(2 * np.pi * 0.3 * t)  # 0.3 Hz: 0.1 m/s^2, ZMP within 1 cm of the COM
    assert motion_metrics(dataclasses.replace(s, root_pos=slow))["zmp_outside_frac"] == 0.0
