"""Rewards and terminations of the tracking task, on MuJoCo C states (no MJX compile).

On the reference every kernel is 1 and every penalty 0; shifted or rotated
copies of the reference pose fall off exactly as the kernels say.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from tracker_helpers import c_view, info_at
from wbm.math import quat_from_axis_angle, quat_mul, quat_rotate
from wbm.tracker.config import RewardOptions, TerminationOptions
from wbm.rewards.tracking import com_over_feet_exp, flat_foot_slip_l2, planted_foot_pos_exp
from wbm.tracker.terms import KERNELS, TERMINATIONS, tracking_terminations

FRAME = 40  # inside the squat-reach clip (clip 1), the reference moving
W = RewardOptions()


def _evaluate(env, qpos, qvel, action=None, prev_action=None, clip=1, frame=FRAME):
    info = info_at(env, clip, frame, prev_action=prev_action)
    action = jnp.zeros(29) if action is None else jnp.asarray(action, jnp.float32)
    ev = env.evaluate(c_view(env, qpos, qvel), info, action, None)
    raw = {k: float(ev.terms[k]) / (getattr(W, f"{k}_weight") * env.ctrl_dt) for k in ev.terms}
    return ev, raw


def _ref(env, clip=1, frame=FRAME):
    return env.reference_qpos(clip)[frame].copy(), env.reference_qvel(clip)[frame].copy()


def test_every_kernel_is_one_and_every_penalty_zero_on_the_reference(eval_env):
    q, v = _ref(eval_env)
    ev, raw = _evaluate(eval_env, q, v)
    for k in KERNELS:
        assert raw[k] == pytest.approx(1.0, abs=2e-5), k
    assert raw["action_rate"] == 0.0 and raw["joint_limit"] == 0.0
    assert raw["foot_slip"] == pytest.approx(0.0, abs=1e-3)  # the plan's planted feet barely move
    # reward = dt x sum of the kernel weights (anchor 0.5 + fine anchor 0.5 + close anchor 0.5 + 0.5 + fine body 0.5 +
    # close wrists 0.5 + 4 x 1.0 + planted feet 0.5 + centre of mass over the feet 0.5) x 1
    assert float(ev.reward) == pytest.approx(eval_env.ctrl_dt * 8.0, rel=1e-4)
    assert not bool(ev.terminated) and not bool(ev.truncated)
    assert float(ev.metrics["mpjpe_global_mm"]) < 0.01 and float(ev.metrics["mpjpe_local_mm"]) < 0.01
    assert float(ev.metrics["wrist_err_global_mm"]) < 0.01


def test_a_raised_robot_loses_the_anchor_and_body_position_terms_as_exp(eval_env):
    q, v = _ref(eval_env)
    q[2] += 0.1  # the whole robot 10 cm up: every body 0.1 m off in z, orientations untouched
    ev, raw = _evaluate(eval_env, q, v)
    assert float(ev.metrics["wrist_err_global_mm"]) == pytest.approx(100.0, rel=1e-4)  # both wrists 0.1 m up
    expected = math.exp(-(0.1**2) / 0.3**2)  # sigma 0.3 m for both
    assert raw["anchor_pos"] == pytest.approx(expected, rel=1e-4)
    assert raw["body_pos"] == pytest.approx(expected, rel=1e-4)
    # the narrow anchor kernel (sigma 0.1 m) is at 1/e at this offset: it is the one that asks for 10 cm
    assert raw["anchor_pos_fine"] == pytest.approx(math.exp(-1.0), rel=1e-4)
    assert raw["anchor_pos_close"] == pytest.approx(math.exp(-4.0), rel=1e-4)  # sigma 0.05 m: 10 cm is two sigmas
    assert raw["body_pos_fine"] == pytest.approx(math.exp(-1.0), rel=1e-4)  # likewise for the posture (0.1 m)
    assert raw["wrist_pos_close"] == pytest.approx(math.exp(-4.0), rel=1e-4)  # and the wrists alone (0.05 m)
    # the feet's xy unmoved; the centre of mass keeps its place over them
    for k in ("anchor_ori", "body_ori", "body_lin_vel", "body_ang_vel", "planted_foot", "com_over_feet"):
        assert raw[k] == pytest.approx(1.0, abs=2e-5), k


def test_a_yawed_robot_loses_only_the_global_anchor_terms(eval_env):
    q, v = _ref(eval_env)
    theta = 0.3
    env = eval_env
    yaw = np.asarray(quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), theta))
    q[3:7] = np.asarray(quat_mul(yaw, q[3:7]))
    v[0:3] = 0.0  # world-frame velocities would turn with the robot; compare positions only
    _, raw = _evaluate(env, q, v)
    # The anchor swings about the pelvis: |dp| = 2 |r_xy| sin(theta / 2), r = anchor - pelvis.
    ref_q, _ = _ref(env)
    view = c_view(env, ref_q)
    r = np.asarray(view.xpos[env.tracked_ids[env.anchor_index]] - view.xpos[env.tracked_ids[env.root_index]])
    dp = 2.0 * np.linalg.norm(r[:2]) * math.sin(theta / 2)
    assert raw["anchor_pos"] == pytest.approx(math.exp(-(dp**2) / 0.3**2), rel=1e-4)
    assert raw["anchor_pos_fine"] == pytest.approx(math.exp(-(dp**2) / 0.1**2), rel=1e-4)
    assert raw["anchor_pos_close"] == pytest.approx(math.exp(-(dp**2) / 0.05**2), rel=1e-4)
    assert raw["anchor_ori"] == pytest.approx(math.exp(-(theta**2) / 0.4**2), rel=1e-4)
    # The body targets are re-anchored on the robot's anchor (x, y, yaw): posture is unchanged.
    assert raw["body_pos"] == pytest.approx(1.0, abs=2e-5)
    assert raw["body_pos_fine"] == pytest.approx(1.0, abs=2e-5)
    assert raw["wrist_pos_close"] == pytest.approx(1.0, abs=2e-5)
    assert raw["body_ori"] == pytest.approx(1.0, abs=2e-5)


def test_the_planted_foot_kernel_counts_only_the_feet_the_reference_plants():
    feet = jnp.asarray([[0.05, 0.1, 0.03], [0.0, -0.1, 0.03]])
    ref = jnp.asarray([[0.0, 0.1, 0.05], [0.0, -0.1, 0.03]])  # the left foot 5 cm off in x (and 2 cm in z: not counted)
    still, swinging = jnp.zeros((2, 3)), jnp.asarray([[0.5, 0.0, 0.2], [0.05, 0.0, 0.0]])
    expected = 0.5 * (math.exp(-1.0) + 1.0)  # the left foot at 1/e, the right on its reference
    assert float(planted_foot_pos_exp(feet, ref, still, 0.05, 0.1)) == pytest.approx(expected, rel=1e-6)
    # The reference's left foot is swinging (0.5 m/s): its offset is the swing's, not a step away from a planted foot.
    assert float(planted_foot_pos_exp(feet, ref, swinging, 0.05, 0.1)) == pytest.approx(1.0, rel=1e-6)


def test_a_robot_that_stepped_away_loses_the_planted_foot_kernel(eval_env):
    env = eval_env
    q, v = _ref(env)
    q[0] += 0.05  # the whole robot 5 cm forward: both feet off the reference's planted ones
    _, raw = _evaluate(env, q, v)
    ref_feet_vel = np.asarray(env.ref["body_lin_vel_w"][info_at(env, 1, FRAME).task.frame, env.foot_index])
    ref_speed = np.linalg.norm(ref_feet_vel[:, :2], axis=-1)
    planted = ref_speed < W.planted_foot_speed
    assert planted.any()  # the squat-reach plan keeps its feet on the floor
    assert raw["planted_foot"] == pytest.approx(np.mean(np.where(planted, math.exp(-1.0), 1.0)), rel=1e-4)


def test_the_com_kernel_scores_the_lean_over_the_feet_not_where_the_robot_stands():
    feet = jnp.asarray([[0.0, 0.1, 0.03], [0.0, -0.1, 0.03]])
    ref_com = jnp.asarray([0.06, 0.0, 0.7])  # the reference leans 6 cm ahead of its feet

    def kernel(com, robot_feet=feet, sigma=0.03):
        return float(com_over_feet_exp(jnp.asarray(com), robot_feet, ref_com, feet, sigma))

    away = jnp.asarray([1.0, 0.5, 0.0])
    assert kernel(ref_com + away, feet + away) == pytest.approx(1.0)  # 1 m away with the same lean: no loss
    assert kernel([0.03, 0.0, 0.5]) == pytest.approx(math.exp(-1.0), rel=1e-6)  # the COM 3 cm further back: 1/e
    # a 2 cm sideways lean is scored like a forward one; height never counts
    assert kernel([0.06, 0.02, 0.2], sigma=0.04) == pytest.approx(math.exp(-0.25), rel=1e-6)


def test_a_robot_that_bends_its_waist_loses_the_com_kernel_by_its_measured_lean(eval_env):
    import mujoco

    env = eval_env
    q, v = _ref(env)
    waist = env.mj_model.joint("waist_pitch_joint").qposadr[0]
    q[waist] += 0.3  # the torso pitched forward: the feet stay, the COM moves ahead of them
    _, raw = _evaluate(env, q, v)
    data = mujoco.MjData(env.mj_model)
    feet = [env.tracked_ids[i] for i in env.foot_index]

    def lead(qpos):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(env.mj_model, data)
        mujoco.mj_comPos(env.mj_model, data)
        return data.subtree_com[env.robot_body_id, :2] - data.xpos[feet, :2].mean(axis=0)

    moved = np.linalg.norm(lead(q) - lead(_ref(env)[0]))
    assert 0.01 < moved < 0.1  # the waist moves the COM by centimetres
    assert raw["com_over_feet"] == pytest.approx(math.exp(-(moved**2) / W.com_over_feet_sigma**2), rel=2e-3)


def test_velocity_kernels_and_penalties_by_hand(eval_env):
    env = eval_env
    q, v = _ref(env)
    v[0] += 0.5  # every body's origin 0.5 m/s faster in x (root translation), spins unchanged
    a, a_prev = np.zeros(29), np.zeros(29)
    a[3], a_prev[3] = 0.4, 0.1  # action rate (0.4 - 0.1)^2
    _, raw = _evaluate(env, q, v, action=a, prev_action=a_prev)
    assert raw["body_lin_vel"] == pytest.approx(math.exp(-(0.5**2) / 1.0**2), rel=1e-4)
    assert raw["body_ang_vel"] == pytest.approx(1.0, abs=2e-5)
    assert raw["action_rate"] == pytest.approx(0.09, rel=1e-5)
    q, v = _ref(env)
    j = 3  # left knee past its soft upper limit by 0.05 rad
    q[env.body_qadr[j]] = env.soft_upper[j] + 0.05
    _, raw = _evaluate(env, q, v)
    assert raw["joint_limit"] == pytest.approx(0.05, rel=1e-4)


def test_foot_slip_counts_only_feet_standing_flat(eval_env):
    env = eval_env
    q, v = _ref(env)
    v[0] += 0.3  # the whole robot sliding at 0.3 m/s in x, both feet on the floor
    _, raw = _evaluate(env, q, v)
    assert raw["foot_slip"] == pytest.approx(2 * 0.3**2, rel=0.05)
    q[2] += 0.05  # the same slide 5 cm above the floor: no foot is planted
    _, raw = _evaluate(env, q, v)
    assert raw["foot_slip"] == 0.0


def test_a_heel_rising_about_the_toes_is_not_a_slip():
    # One foot: sole spheres (radius 1 cm) at heel x = -0.05 and toe x = 0.125, 2.54 cm below the frame origin.
    soles = jnp.asarray(
        [[[-0.05, 0.026, -0.0254], [-0.05, -0.026, -0.0254], [0.125, 0.026, -0.0254], [0.125, -0.026, -0.0254]]]
    )
    radius = jnp.full((1, 4), 0.01)
    rest = jnp.asarray([[0.0, 0.0, 0.0354]])  # every sphere touching the floor
    vel = jnp.asarray([[0.4, -0.3, 0.1]])
    flat = jnp.asarray([[1.0, 0.0, 0.0, 0.0]])
    assert float(flat_foot_slip_l2(rest, flat, vel, soles, radius, 0.01)) == pytest.approx(0.25, rel=1e-6)  # |v_xy|^2
    # Pitched 20 degrees toes-down about the toe spheres: the heel is ~6 cm up, the frame origin moves, no penalty.
    pitch = quat_from_axis_angle(jnp.asarray([0.0, 1.0, 0.0]), math.radians(20.0))
    toe = jnp.asarray([0.125, 0.0, -0.0254])
    origin = rest[0] + toe - quat_rotate(pitch, toe)  # keeps the toe spheres where they were
    assert float(flat_foot_slip_l2(origin[None], pitch[None], vel, soles, radius, 0.01)) == 0.0


def test_terminations_fire_at_their_thresholds():
    cfg = TerminationOptions()
    up = jnp.asarray([1.0, 0.0, 0.0, 0.0])
    p0 = jnp.asarray([0.3, -0.2, 1.0])
    ee_ref = jnp.asarray([0.05, 0.05, 1.0, 1.0])

    def flags(dz=0.0, pitch=0.0, yaw=0.0, ee_dz=0.0, dxy=(0.0, 0.0)):
        q = quat_mul(quat_from_axis_angle(jnp.asarray([0.0, 0.0, 1.0]), yaw), quat_from_axis_angle(jnp.asarray([0.0, 1.0, 0.0]), pitch))
        out = tracking_terminations(cfg, p0 + jnp.asarray([*dxy, dz]), q, p0, up, ee_ref.at[2].add(ee_dz), ee_ref)
        return {k: bool(v) for k, v in out.items()}

    assert flags() == dict.fromkeys(TERMINATIONS, False)
    # The anchor's horizontal drift: 0.5 m in any direction; height is anchor_z's alone.
    assert not flags(dxy=(0.3, 0.39))["anchor_xy"] and flags(dxy=(0.3, 0.41))["anchor_xy"] and flags(dxy=(-0.51, 0.0))["anchor_xy"]
    assert not flags(dz=0.24, dxy=(0.0, 0.49))["anchor_xy"]
    assert not flags(dz=0.24)["anchor_z"] and flags(dz=0.26)["anchor_z"] and flags(dz=-0.26)["anchor_z"]
    # Gravity in the anchor frame: g_z = -cos(pitch), so |g_z - g_z,ref| = 1 - cos(pitch) > 0.8.
    critical = math.acos(1.0 - 0.8)
    assert not flags(pitch=critical - 0.02)["anchor_ori"] and flags(pitch=critical + 0.02)["anchor_ori"]
    assert not flags(yaw=3.0)["anchor_ori"]  # heading never terminates
    assert not flags(ee_dz=0.24)["end_effector_z"] and flags(ee_dz=-0.26)["end_effector_z"]


def test_the_clip_end_truncates_and_a_fall_terminates(eval_env):
    env = eval_env
    last = int(env.table.clip_length[1]) - 1
    q, v = env.reference_qpos(1)[last], env.reference_qvel(1)[last]
    ev, _ = _evaluate(env, q, v, frame=last)
    assert bool(ev.truncated) and not bool(ev.terminated)
    q2 = q.copy()
    q2[2] -= 0.3  # sunk by 30 cm: the anchor and every end effector are too low
    ev, _ = _evaluate(env, q2, v, frame=last - 10)
    assert bool(ev.terminated) and not bool(ev.truncated)
    assert float(ev.metrics["termination/anchor_z"]) == 1.0 and float(ev.metrics["termination/end_effector_z"]) == 1.0
    assert float(ev.metrics["sampling/failed"]) == 1.0
