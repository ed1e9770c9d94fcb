"""The jnp wrist controller equals the numpy reference of robots.sharpa.wrist_control."""

from __future__ import annotations

import functools

import jax
import mujoco
import numpy as np
import pytest

from robots.sharpa import constants as sc
from robots.sharpa import model as sm
from robots.sharpa import wrist_control as wc
from wbm.math import quat_normalize
from wbm.sim.scene import SceneSpec, compile_scene
from wbm.sim.wrist import build_wrist_layout, wrist_ctrl, wrist_wrench


def test_wrench_matches_numpy_reference_including_clamps():
    model = sm.build_bimanual_spec().compile()
    gains = wc.wrist_gains()
    inertia = wc.wrist_inertia(model, "left")
    rng = np.random.default_rng(0)
    n = 64
    pos = rng.normal(size=(n, 3)) * 0.1
    quat = np.asarray(quat_normalize(rng.normal(size=(n, 4))))
    tquat = np.asarray(quat_normalize(quat + 0.2 * rng.normal(size=(n, 4))))
    lin, ang = rng.normal(size=(n, 3)) * 0.3, rng.normal(size=(n, 3))
    tpos = pos + rng.normal(size=(n, 3)) * 0.02
    ref = wc.wrist_wrench_np(pos, quat, lin, ang, tpos, tquat, inertia, gains)
    out = jax.jit(functools.partial(wrist_wrench, gains))(
        inertia.mass, inertia.com_b, inertia.inertia_b, pos, quat, lin, ang, tpos, tquat
    )
    np.testing.assert_allclose(np.asarray(out), ref, rtol=2e-4, atol=2e-4)
    assert np.any(np.abs(ref) == gains.force_limit)  # the clamp is exercised
    assert np.any(np.abs(ref) < 0.5 * gains.force_limit)  # and so is the unclamped law


def test_wrist_ctrl_holds_the_hands_in_mujoco_c():
    model = compile_scene(SceneSpec(robot="sharpa_bimanual"))
    layout = build_wrist_layout(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    target_pos = np.stack([data.qpos[sm.wrist_qpos_slice(model, s)][:3] for s in sc.SIDES]) + [[0.03, 0, 0], [0, 0.02, 0.01]]
    target_quat = np.stack([data.qpos[sm.wrist_qpos_slice(model, s)][3:] for s in sc.SIDES])
    f = jax.jit(functools.partial(wrist_ctrl, layout))
    for _ in range(50):  # 0.5 s at 10 ms
        data.ctrl[:] = np.asarray(f(data.qpos, data.qvel, data.ctrl, target_pos, target_quat))
        mujoco.mj_step(model, data)
    got = np.stack([data.qpos[sm.wrist_qpos_slice(model, s)][:3] for s in sc.SIDES])
    np.testing.assert_allclose(got, target_pos, atol=1e-3)  # kp 25/s: the error shrinks by 0.75 a step


def _curl_fingers(model, data, fraction: float) -> None:
    """Every finger joint (both hands) and its servo target at `fraction` of its upper limit."""
    for s in sc.SIDES:
        upper = np.array([model.jnt_range[model.joint(j).id][1] for j in sc.JOINT_NAMES[s]])
        data.qpos[sm.joint_qpos_ids(model, sc.JOINT_NAMES[s])] = fraction * upper
        data.ctrl[sm.actuator_ids(model, sc.FINGER_ACTUATORS[s])] = fraction * upper


def test_hand_inertia_at_the_pose_matches_the_numpy_reference():
    from wbm.sim.wrist import hand_inertia

    model = compile_scene(SceneSpec(robot="sharpa_bimanual"))
    layout = build_wrist_layout(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(3)
    for s in sc.SIDES:
        r = np.array([model.jnt_range[model.joint(j).id] for j in sc.JOINT_NAMES[s]])
        data.qpos[sm.joint_qpos_ids(model, sc.JOINT_NAMES[s])] = rng.uniform(r[:, 0], r[:, 1])
    left = sm.wrist_qpos_slice(model, "left")
    data.qpos[left.start + 3 : left.start + 7] = quat_normalize(rng.normal(size=4))  # a turned palm: results are in the palm frame
    mujoco.mj_kinematics(model, data)
    mass, com_b, inertia_b = jax.jit(functools.partial(hand_inertia, layout))(data.xpos, data.xquat)
    for i, s in enumerate(sc.SIDES):
        ref = wc.wrist_inertia(model, s, data.qpos)
        assert float(mass[i]) == pytest.approx(ref.mass, rel=1e-6)
        np.testing.assert_allclose(np.asarray(com_b[i]), ref.com_b, atol=1e-6)
        np.testing.assert_allclose(np.asarray(inertia_b[i]), ref.inertia_b, atol=1e-7)
        assert np.abs(ref.inertia_b - wc.wrist_inertia(model, s).inertia_b).max() > 1e-4  # not the open hand's


def _hold_curled_hands(pose_inertia: bool, steps: int) -> tuple[float, int]:
    """(largest wrist angular velocity rad/s, MuJoCo's bad-qacc warnings) of curled hands held still."""
    model = compile_scene(SceneSpec(robot="sharpa_bimanual"))
    layout = build_wrist_layout(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    _curl_fingers(model, data, 1.0)
    mujoco.mj_forward(model, data)
    target_pos = np.stack([data.qpos[sm.wrist_qpos_slice(model, s)][:3] for s in sc.SIDES])
    target_quat = np.stack([data.qpos[sm.wrist_qpos_slice(model, s)][3:] for s in sc.SIDES])
    f = jax.jit(functools.partial(wrist_ctrl, layout))
    w_max = 0.0
    for _ in range(steps):
        poses = (data.xpos, data.xquat) if pose_inertia else ()
        data.ctrl[:] = np.asarray(f(data.qpos, data.qvel, data.ctrl, target_pos, target_quat, *poses))
        mujoco.mj_step(model, data)
        w_max = max(w_max, max(float(np.abs(data.qvel[sm.wrist_dof_slice(model, s)][3:]).max()) for s in sc.SIDES))
    return w_max, data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number


def test_a_curled_hand_holds_still_with_the_inertia_of_its_pose():
    """The one-step law is stable only while (assumed / actual inertia) < 2: 2.57 for a fist on the open
    hand's inertia (wbm.sim.wrist's docstring), <= 1.1 at the pose itself."""
    w_max, bad = _hold_curled_hands(pose_inertia=True, steps=150)  # 1.5 s
    assert bad == 0 and w_max < 0.1  # measured 0.013 rad/s
    w_max, bad = _hold_curled_hands(pose_inertia=False, steps=60)  # the open hand's inertia: diverges within 0.6 s
    assert bad > 0 or w_max > 100.0  # measured 9,700 rad/s at 0.4 s, then a non-finite state
