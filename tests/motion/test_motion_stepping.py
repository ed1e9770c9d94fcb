"""Stepping: footstep rendering (swing profile, COM over the stance foot) and planning with
stepping when the wrist targets leave the reach of planted feet."""

import math

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm import math as rot
from wbm.motion import stepping
from wbm.motion.ik import plan_wrist_trajectory
from wbm.motion.kinematics import body_poses, stand_target_poses
from wbm.math import min_jerk


def test_a_swing_rises_travels_while_up_and_lands_flat():
    feet, ankle_z = stepping.stand_feet()
    timing = stepping.StepTiming(shift_s=0.5, swing_s=0.6, settle_s=0.5, clearance_m=0.05)
    targets = stepping.step_targets(feet, stepping.feet_centre(feet) + [0.2, 0.0, 0.0], 2, stepping.LEFT, "walk")
    steps = stepping.schedule_footsteps(targets, feet, 0.0, timing)
    assert [s.side for s in steps] == [stepping.LEFT, stepping.RIGHT]
    assert [s.t_lift for s in steps] == pytest.approx([0.5, 1.6]) and steps[0].length == pytest.approx(0.2)
    tr = stepping.render_footsteps(steps, feet, ankle_z, np.array([0.035, 0.0]), 120, 30.0, timing)
    z = tr.foot_pos[..., 2] - ankle_z
    assert z[:, 0].max() == pytest.approx(0.05, abs=1e-3) and z.min() == 0.0
    for s in steps:  # mid-travel (neither where it lifted nor where it lands), the foot is well up
        xy = tr.foot_pos[:, s.side, :2]
        travelling = (np.linalg.norm(xy - s.start[:2], axis=-1) > 1e-9) & (np.linalg.norm(xy - s.end[:2], axis=-1) > 1e-9)
        assert travelling.sum() > 5 and (z[travelling, s.side] > 0.79 * 0.05).all()
    moving = np.linalg.norm(np.diff(tr.foot_pos[..., :2], axis=0), axis=-1) > 0  # (T-1, 2)
    assert not (moving & ~tr.swing[1:] & ~tr.swing[:-1]).any()  # a stance foot never moves
    np.testing.assert_allclose(tr.foot_pos[-1, :, 0], feet[:, 0] + 0.2, atol=1e-12)
    np.testing.assert_allclose(tr.foot_pos[-1, :, 2], ankle_z, atol=1e-12)
    # COM: over the stance (right) foot's sole centre when the left lifts, between the feet at the end.
    lift = int(round(0.5 * 30))
    np.testing.assert_allclose(tr.com_xy[lift], stepping.sole_centre_xy(feet[1]), atol=1e-9)
    np.testing.assert_allclose(tr.com_xy[-1], [0.035 + 0.2, 0.0], atol=1e-9)


def test_turn_steps_rotate_the_feet_about_the_centre():
    feet, _ = stepping.stand_feet()
    targets = stepping.step_targets(feet, stepping.feet_centre(feet) + [0.0, 0.0, math.radians(60)], 4, stepping.LEFT, "shuffle")
    assert [s for s, _ in targets] == [0, 1, 0, 1]
    final = {s: p for s, p in targets}
    c0 = stepping.feet_centre(feet)
    for side, p in final.items():
        assert p[2] == pytest.approx(math.radians(60))
        np.testing.assert_allclose(np.linalg.norm(p[:2] - c0[:2]), np.linalg.norm(feet[side, :2] - c0[:2]), atol=1e-9)


def _far_reach(x=0.9, num_frames=300, ramp=120):
    """Both wrists from rest to `x` m in front at chest height (z = 1.0 m), then held."""
    p0, q0 = stand_target_poses()
    p1 = np.array([[x, 0.2, 1.0], [x, -0.2, 1.0]])
    s = min_jerk(np.arange(num_frames) / ramp)
    pos = p0[None] + s[:, None, None] * (p1 - p0)[None]
    return pos, np.broadcast_to(q0, (num_frames, 2, 4)).copy()


def test_a_far_target_is_reached_by_stepping():
    pos, quat = _far_reach()
    planted = plan_wrist_trajectory(pos, quat, 30.0)
    assert planted.report.pos_err[-1].max() > 0.2 and not planted.footsteps  # out of reach today (33 cm)
    res = plan_wrist_trajectory(pos, quat, 30.0, stepping=True)
    rep = res.report
    assert rep.pos_err[-30:].max() < 0.02  # reached once the steps are done (measured 1.6 mm)
    assert not rep.qp_failed.any() and rep.com_margin.min() > 0.0
    steps = res.footsteps
    assert len(steps) >= 2 and [s.side for s in steps[1:]] == [1 - s.side for s in steps[:-1]]
    assert max(s.length for s in steps) <= stepping.stepping_config().max_step_m + 1e-9
    assert res.motion.meta["footsteps"] == [s.to_json() for s in steps]
    feet_pos, feet_quat = body_poses(res.motion, c.FOOT_BODIES)
    ankle_z = feet_pos[0, 0, 2]
    assert stepping.stance_slide(feet_pos, steps, 30.0).max() < 1e-3  # no sliding of a stance foot
    # The support moved toward the targets; the feet end flat on the ground.
    assert feet_pos[-1, :, 0].mean() - feet_pos[0, :, 0].mean() > 0.3
    np.testing.assert_allclose(feet_pos[-1, :, 2], ankle_z, atol=1e-3)
    np.testing.assert_allclose(rot.quat_rotate(feet_quat[-1], np.array([0.0, 0, 1.0]))[:, 2], 1.0, atol=1e-4)


def test_reachable_targets_take_no_steps():
    pos, quat = _far_reach(x=0.4, num_frames=60, ramp=40)
    res = plan_wrist_trajectory(pos, quat, 30.0, stepping=True)
    assert res.footsteps == () and "footsteps" not in res.motion.meta and res.report.ok


def test_targets_behind_turn_the_robot():
    feet, _ = stepping.stand_feet()
    pos = np.tile(np.array([[-0.5, 0.6, 1.0], [-0.5, 0.2, 1.0]]), (300, 1, 1))
    steps = stepping.plan_footsteps(pos, 30.0, feet, stepping.stepping_config())
    final_yaw = {s.side: s.end[2] for s in steps}
    assert len(final_yaw) == 2 and all(math.degrees(y) > 90 for y in final_yaw.values())  # facing back-left
    assert all(abs(s.turn) <= math.radians(45) + 1e-9 for s in steps)


def test_out_of_reach_frames_by_distance_either_wrist_and_heading():
    """All frames at once (`stepping.out_of_reach_frames`): the midpoint farther than the reach, either wrist farther
    than a hand's reach from its own shoulder's ground point (0.10 m to its side of the support centre), or a
    midpoint more than `min_turn_distance_m` away off the heading by more than the waist's twist reaches
    (`twist_reach_rad`, 100 deg: beyond the arms' own 60 deg, `heading_tol_rad`)."""
    cfg = stepping.stepping_config()
    centre = np.array([0.0, 0.0, 0.0])
    xy = np.array([
        [[0.3, 0.1], [0.3, -0.1]],  # ahead, in reach
        [[0.6, 0.1], [0.6, -0.1]],  # the midpoint too far
        [[0.3, 0.7], [0.3, -0.1]],  # the left wrist too far (0.67 m from its shoulder)
        [[0.3, 0.6], [0.3, -0.1]],  # one hand out to its side: 0.67 m from the centre, 0.58 m from its shoulder
        [[0.3, 0.1], [0.3, 0.45]],  # the right wrist across the body: 0.54 m from the centre, 0.63 from its shoulder
        [[-0.3, 0.1], [-0.3, -0.1]],  # behind: off the heading
        [[0.1, 0.15], [0.1, 0.05]],  # 45 deg off but within min_turn_distance_m
        [[0.25, 0.35], [0.15, 0.25]],  # 56 deg off, 0.36 m: within the arms' tolerance
        [[0.15, 0.4], [0.05, 0.3]],  # 74 deg off, 0.36 m: a twisted torso reaches it (60 deg did not)
        [[-0.07, 0.4], [-0.17, 0.3]],  # 110 deg off, 0.36 m: turned
    ])
    np.testing.assert_array_equal(stepping.out_of_reach_frames(xy, centre, cfg),
                                  [False, True, True, False, True, True, False, False, False, True])
    turned = np.array([0.0, 0.0, -math.pi / 2])  # facing -y: the 74-deg frame is now 164 deg off
    assert stepping.out_of_reach_frames(xy[8:9], turned, cfg)[0]
    # Facing +y the left shoulder is 0.10 m toward -x: a left wrist 0.54 m from it reaches, 0.61 m does not.
    facing_y = np.array([0.0, 0.0, math.pi / 2])
    np.testing.assert_array_equal(stepping.out_of_reach_frames(
        np.array([[[-0.6, 0.2], [0.1, 0.2]], [[-0.68, 0.2], [0.1, 0.2]]]), facing_y, cfg), [False, True])
