"""Whole-body IK planner: tracking, balance, feet, low reaches, unreachable targets."""

import math

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm import math as rot
from wbm.motion.kinematics import stand_target_poses
from wbm.motion.ik import (
    IK_COLLISION_PRIMITIVES,
    UnreachableTargetError,
    WholeBodyIK,
    ik_config,
)
from wbm.motion.format import standing_motion
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import motion_metrics
from wbm.motion.support import signed_distance_to_polygon
from wbm.math import min_jerk
from wbm.motion.synth import g1_wrist_quat, make_program


def _ramp(p0, q0, p1, q1, num_frames=60, hold=20):
    """Min-jerk from (p0, q0) to (p1, q1) over num_frames - hold frames, then hold."""
    s = min_jerk(np.arange(num_frames) / (num_frames - hold))
    pos = p0[None] + s[:, None, None] * (p1 - p0)[None]
    quat = np.stack([rot.quat_slerp(np.broadcast_to(q0[k], (num_frames, 4)), np.broadcast_to(q1[k], (num_frames, 4)), s) for k in range(2)], 1)
    return pos, quat


@pytest.mark.parametrize("program", ["reach", "lift", "torso_turn", "handover"])
def test_tracks_synthetic_programs_with_feet_fixed_and_com_inside(wbik, program):
    prog = make_program(program, np.random.default_rng([7, 0]))
    res = wbik.plan(prog.target_pos, prog.target_quat, prog.fps, hand_joint_pos=prog.hand_joint_pos)
    assert res.report.ok, res.report.describe()
    assert res.report.pos_err.max() < 0.01
    assert res.report.rot_err.max() < math.radians(5.0)
    # Check the written motion itself with MuJoCo FK, not placo's internal state.
    m = motion_metrics(res.motion, target_pos=prog.target_pos, target_quat=prog.target_quat)
    assert m["wrist_pos_err_max_m"] < 0.01 and m["wrist_rot_err_max_rad"] < math.radians(5.0)
    assert m["foot_slide_max_cm_per_frame"] < 0.1  # < 1 mm per frame
    assert m["foot_contact_frac"] == 1.0
    assert m["com_outside_frac"] == 0.0
    assert m["joint_limit_violation_frac"] == 0.0
    assert m["ground_penetration_max_m"] < 1e-3
    np.testing.assert_allclose(res.motion.hand_joint_pos, prog.hand_joint_pos, atol=1e-12)  # fingers copied


def test_low_reach_bends_knees_and_hips(wbik):
    p0, q0 = stand_target_poses()
    pitch = math.radians(50)
    fingers = [math.cos(pitch), 0.0, -math.sin(pitch)]
    q1 = np.stack([g1_wrist_quat(fingers, [0, -1, 0], 0), g1_wrist_quat(fingers, [0, 1, 0], 1)])
    p1 = np.array([[0.35, 0.2, 0.2], [0.35, -0.2, 0.2]])  # 0.2 m above the floor
    pos, quat = _ramp(p0, q0, p1, q1, num_frames=90, hold=25)
    res = wbik.plan(pos, quat, 30.0)
    assert res.report.ok, res.report.describe()
    assert res.report.pos_err[-1].max() < 0.01
    wrist_z = body_poses(res.motion, c.WRIST_BODIES)[0][-1, :, 2]
    np.testing.assert_allclose(wrist_z, 0.2, atol=0.01)
    j = dict(zip(c.BODY_JOINTS, res.motion.joint_pos[-1]))
    assert j["left_knee_joint"] > 1.5 and j["right_knee_joint"] > 1.5  # squat ...
    assert j["left_hip_pitch_joint"] < -1.5
    assert res.motion.root_pos[-1, 2] < c.STAND_ROOT_POS[2] - 0.3  # ... the pelvis comes down
    torso = body_poses(res.motion, (c.ANCHOR_BODY,))[1][-1, 0]
    tilt = math.degrees(math.acos(np.clip(rot.quat_rotate(torso, [0, 0, 1.0])[2], -1, 1)))
    assert tilt < 50.0
    m = motion_metrics(res.motion)
    assert m["com_outside_frac"] == 0.0 and m["foot_slide_max_cm_per_frame"] < 0.1


def test_without_the_torso_task_low_reaches_stoop():
    p0, q0 = stand_target_poses()
    p1 = np.array([[0.35, 0.2, 0.2], [0.35, -0.2, 0.2]])
    pos, quat = _ramp(p0, q0, p1, q0, num_frames=60, hold=15)
    res = WholeBodyIK(ik_config(torso_upright_weight=0.0, on_unreachable="report")).plan(pos, quat, 30.0)
    knee = res.motion.joint_pos[-1, c.BODY_JOINTS.index("left_knee_joint")]
    torso = body_poses(res.motion, (c.ANCHOR_BODY,))[1][-1, 0]
    tilt = math.degrees(math.acos(np.clip(rot.quat_rotate(torso, [0, 0, 1.0])[2], -1, 1)))
    assert knee < 1.5 and tilt > 70.0  # the trunk folds over (measured 1.2 rad, 105 deg; 2.6 rad, 35 deg with it)


def _far_targets(num_frames=30):
    p0, q0 = stand_target_poses()
    p1 = p0 + np.array([0.9, 0.0, 0.2])  # ~1 m in front of the pelvis: out of reach with fixed feet
    return _ramp(p0, q0, p1, q0, num_frames=num_frames, hold=10)


def test_unreachable_targets_are_reported_not_hidden(wbik):
    pos, quat = _far_targets()
    res = wbik.plan(pos, quat, 30.0)
    rep = res.report
    assert not rep.ok and rep.unreachable[-1] and not rep.unreachable[0]
    assert rep.pos_err[-1].max() > 0.2
    s = rep.summary()
    assert s["num_unreachable"] == int(rep.unreachable.sum()) and s["first_bad_frames"][0] > 0
    assert "unreachable" in rep.describe()
    # Balance holds even when the hands cannot get there.
    assert rep.com_margin.min() > 0.0
    assert motion_metrics(res.motion)["com_outside_frac"] == 0.0


def test_unreachable_modes_raise_and_warn():
    pos, quat = _far_targets(num_frames=20)
    with pytest.raises(UnreachableTargetError) as err:
        WholeBodyIK(ik_config(on_unreachable="raise", self_collisions=False)).plan(pos, quat, 30.0)
    assert err.value.report.unreachable.any()
    with pytest.warns(UserWarning, match="unreachable"):
        WholeBodyIK(ik_config(on_unreachable="warn", self_collisions=False)).plan(pos, quat, 30.0)


def test_feet_follow_given_foot_targets(wbik):
    num_frames = 30
    p0, q0 = stand_target_poses()
    pos, quat = np.broadcast_to(p0, (num_frames, 2, 3)).copy(), np.broadcast_to(q0, (num_frames, 2, 4)).copy()
    stand_feet, foot_quat = body_poses(standing_motion(1), c.FOOT_BODIES)
    foot_pos = np.repeat(stand_feet, num_frames, axis=0)
    foot_quat = np.repeat(foot_quat, num_frames, axis=0)
    shift = 0.03 * min_jerk(np.arange(num_frames) / 20)
    foot_pos[:, :, 0] += shift[:, None]  # both feet 3 cm forward
    res = wbik.plan(pos, quat, 30.0, foot_pos=foot_pos, foot_quat=foot_quat)
    got = body_poses(res.motion, c.FOOT_BODIES)[0]
    np.testing.assert_allclose(got, foot_pos, atol=1e-3)
    # The stand feet are restored for the next fixed-feet plan.
    res2 = wbik.plan(pos[:5], quat[:5], 30.0)
    np.testing.assert_allclose(body_poses(res2.motion, c.FOOT_BODIES)[0], np.repeat(stand_feet, 5, axis=0), atol=1e-6)


def test_collision_model_is_clear_at_the_standing_keyframe(wbik):
    wbik.reset()
    dists = wbik.robot.distances()
    assert len(dists) > 30
    assert min(d.min_distance for d in dists) > wbik.config.collision_margin
    # Cylinders run along their segment: the thigh axis in hip_yaw_link.
    seg = np.array(IK_COLLISION_PRIMITIVES["thigh"].segment)
    axis = (seg[3:] - seg[:3]) / np.linalg.norm(seg[3:] - seg[:3])
    geom = next(g for g in wbik.robot.collision_model.geometryObjects if g.name.startswith("left_hip_yaw_link"))
    np.testing.assert_allclose(abs(geom.placement.rotation[:, 2] @ axis), 1.0, atol=1e-9)
    np.testing.assert_allclose(geom.placement.translation, (seg[:3] + seg[3:]) / 2, atol=1e-6)


def test_support_polygon_is_clockwise_and_holds_the_standing_com(wbik):
    poly = np.array(wbik.com_constraint.polygon)
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    assert area2 < 0  # placo needs clockwise
    assert poly[:, 0].max() - poly[:, 0].min() == pytest.approx(0.175, abs=1e-6)  # heel -0.05 to toe +0.125 spheres
    wbik.reset()
    assert signed_distance_to_polygon(wbik.robot.com_world()[:2], poly) > wbik.config.com_margin


def test_clamp_target_turns_and_moves_at_most_the_step():
    """The per-iteration target clamp shared by the IK and the refinement: against scipy's rotation vectors
    (what the IK used before), a far target is turned exactly `max_rad` toward along the same axis and moved
    `max_m` along the same line; a near one is returned as it is."""
    from scipy.spatial.transform import Rotation

    from wbm.motion.ik import clamp_target

    rng = np.random.default_rng(0)
    for _ in range(20):
        T_c, T_t = np.eye(4), np.eye(4)
        T_c[:3, :3] = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        T_t[:3, :3] = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        T_c[:3, 3], T_t[:3, 3] = rng.normal(size=3), rng.normal(size=3)
        out = clamp_target(T_c, T_t, 0.05, 0.3)
        rv = Rotation.from_matrix(T_c[:3, :3].T @ T_t[:3, :3]).as_rotvec()
        expected = T_c[:3, :3] @ Rotation.from_rotvec(rv * min(1.0, 0.3 / np.linalg.norm(rv))).as_matrix()
        np.testing.assert_allclose(out[:3, :3], expected, atol=1e-9)
        d = T_t[:3, 3] - T_c[:3, 3]
        np.testing.assert_allclose(out[:3, 3], T_c[:3, 3] + d * min(1.0, 0.05 / np.linalg.norm(d)), atol=1e-12)
    near = T_c.copy()
    near[:3, 3] += 0.01
    np.testing.assert_array_equal(clamp_target(T_c, near, 0.05, 0.3), near)
    # Near in one and far in the other (the plain-float check must send both to the clamp).
    turned = near.copy()
    turned[:3, :3] = T_c[:3, :3] @ Rotation.from_rotvec([0.0, 0.0, 0.5]).as_matrix()
    out = clamp_target(T_c, turned, 0.05, 0.3)
    np.testing.assert_allclose(Rotation.from_matrix(T_c[:3, :3].T @ out[:3, :3]).as_rotvec(), [0.0, 0.0, 0.3], atol=1e-9)
    np.testing.assert_array_equal(out[:3, 3], turned[:3, 3])
    moved = T_c.copy()
    moved[:3, 3] += [0.2, 0.0, 0.0]
    out = clamp_target(T_c, moved, 0.05, 0.3)
    np.testing.assert_allclose(out[:3, 3], T_c[:3, 3] + [0.05, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(out[:3, :3], T_c[:3, :3])
