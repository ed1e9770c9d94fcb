"""Tracking kernels: hand-computed values, invariances, numpy inputs."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbm import math as wm
from wbm.rewards import tracking as T

Z = np.array([0.0, 0.0, 1.0])
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _rot(axis, angle):
    return np.asarray(wm.quat_from_axis_angle(np.asarray(axis, float), angle))


def test_object_kernels_hand_computed():
    assert float(T.object_pos_exp(np.array([0.1, 0, 0]), np.zeros(3), 0.1)) == pytest.approx(math.exp(-1))
    q = _rot(Z, math.pi / 2)
    assert float(T.rot_error(q, IDENTITY)) == pytest.approx(math.pi / 2, abs=1e-6)
    assert float(T.object_rot_exp(q, IDENTITY, math.pi / 2)) == pytest.approx(math.exp(-1), rel=1e-5)
    assert float(T.object_rot_exp(-q, q, 0.1)) == pytest.approx(1.0)  # q and -q are one rotation
    both = float(T.object_pose_exp(np.array([0.1, 0, 0]), q, np.zeros(3), IDENTITY, 0.1, math.pi / 2))
    assert both == pytest.approx(math.exp(-2), rel=1e-5)
    # Per part: (K, 3) -> (K,)
    assert T.object_pos_exp(np.zeros((4, 3)), np.ones((4, 3)), 1.0).shape == (4,)
    assert float(T.pos_error(np.array([3.0, 4, 0]), np.zeros(3))) == pytest.approx(5.0)


def test_relative_pose_is_gated_and_invariant_to_a_common_motion():
    rng = np.random.default_rng(0)
    p_ref = rng.normal(size=(3, 3))
    q_ref = np.asarray(wm.quat_normalize(rng.normal(size=(3, 4))))
    # Move all objects together by one rigid transform: the relative poses
    # are unchanged, so the term reads 1 while each object's pose term does not.
    q_g, t_g = _rot([1, 2, 3], 0.7), np.array([0.3, -0.2, 0.5])
    p = np.asarray(wm.quat_rotate(q_g, p_ref)) + t_g
    q = np.asarray(wm.quat_mul(q_g, q_ref))
    mask = np.zeros((3, 3), bool)
    mask[0, 1] = mask[1, 0] = True
    assert float(T.relative_pose_exp(p, q, p_ref, q_ref, mask, 0.05, 0.2)) == pytest.approx(1.0, abs=1e-5)
    assert float(T.object_pos_exp(p, p_ref, 0.05).max()) < 0.5
    # Displace object 1 by 5 cm in object 0's frame: pairs (0,1) and (1,0) both see it.
    p2 = p.copy()
    p2[1] += np.asarray(wm.quat_rotate(q[0], np.array([0.05, 0, 0])))
    val = float(T.relative_pose_exp(p2, q, p_ref, q_ref, mask, 0.05, 0.2))
    assert val == pytest.approx(math.exp(-1), rel=1e-4)
    # Object 2 is not in the mask: moving it changes nothing.
    p3 = p.copy()
    p3[2] += 1.0
    assert float(T.relative_pose_exp(p3, q, p_ref, q_ref, mask, 0.05, 0.2)) == pytest.approx(1.0, abs=1e-5)
    # The diagonal is ignored, and no interaction means the term is off.
    assert float(T.relative_pose_exp(p2, q, p_ref, q_ref, np.eye(3, dtype=bool), 0.05, 0.2)) == 0.0
    with pytest.raises(ValueError, match="interaction_mask"):
        T.relative_pose_exp(p, q, p_ref, q_ref, np.ones((2, 2), bool), 0.05, 0.2)


def test_imitation_kernels_hand_computed():
    q = np.array([0.1, -0.1, 0.0, 0.0])
    # mean of squares = 0.005; sigma = 0.1 -> exp(-0.5)
    assert float(T.joint_pos_exp(q, np.zeros(4), 0.1)) == pytest.approx(math.exp(-0.5), rel=1e-5)
    wp = np.array([[0.1, 0, 0], [0.0, 0, 0]])
    assert float(T.wrist_pos_exp(wp, np.zeros((2, 3)), 0.1)) == pytest.approx(math.exp(-0.5), rel=1e-5)
    wq = np.stack([_rot(Z, 0.2), IDENTITY])
    assert float(T.wrist_rot_exp(wq, np.stack([IDENTITY, IDENTITY]), 0.2)) == pytest.approx(math.exp(-0.5), rel=1e-4)


def test_beyondmimic_terms_and_defaults():
    assert float(T.anchor_pos_exp(np.array([0.3, 0, 0]), np.zeros(3))) == pytest.approx(math.exp(-1))  # sigma 0.3
    assert float(T.anchor_ori_exp(_rot(Z, 0.4), IDENTITY)) == pytest.approx(math.exp(-1), rel=1e-4)  # sigma 0.4
    bp = np.zeros((3, 3))
    bp[0] = [0.3, 0, 0]
    assert float(T.body_pos_exp(bp, np.zeros((3, 3)))) == pytest.approx(math.exp(-1 / 3), rel=1e-5)
    bq = np.stack([_rot(Z, 0.4), IDENTITY, IDENTITY])
    assert float(T.body_ori_exp(bq, np.tile(IDENTITY, (3, 1)))) == pytest.approx(math.exp(-1 / 3), rel=1e-4)
    v = np.zeros((2, 3))
    v[0] = [1.0, 0, 0]
    assert float(T.body_lin_vel_exp(v, np.zeros((2, 3)))) == pytest.approx(math.exp(-0.5), rel=1e-5)  # sigma 1
    w = np.zeros((2, 3))
    w[1] = [0, 0, 3.14]
    assert float(T.body_ang_vel_exp(w, np.zeros((2, 3)))) == pytest.approx(math.exp(-0.5), rel=1e-5)  # sigma 3.14


def test_relative_body_targets_follow_the_robot_anchor_in_xy_and_yaw_only():
    rng = np.random.default_rng(1)
    anchor_ref_p, anchor_ref_q = np.array([0.0, 0.0, 0.8]), _rot([0.1, 0.2, 1.0], 0.3)
    body_p = anchor_ref_p + rng.normal(size=(5, 3)) * 0.3
    body_q = np.asarray(wm.quat_normalize(rng.normal(size=(5, 4))))
    # Same anchor -> the reference bodies themselves.
    p, q = T.relative_body_targets(anchor_ref_p, anchor_ref_q, anchor_ref_p, anchor_ref_q, body_p, body_q)
    np.testing.assert_allclose(p, body_p, atol=1e-6)
    np.testing.assert_allclose(T.rot_error(q, body_q), 0.0, atol=1e-3)
    # Robot anchor shifted by (1, 2, -0.3) and yawed by 90 deg, with some roll:
    # targets = the reference rigidly yawed by 90 deg about the anchor, moved to
    # the robot's x, y, keeping the reference height.
    yaw = _rot(Z, math.pi / 2)
    robot_q = np.asarray(wm.quat_mul(wm.quat_mul(yaw, anchor_ref_q), _rot([1, 0, 0], 0.2)))
    robot_p = anchor_ref_p + np.array([1.0, 2.0, -0.3])
    p, q = T.relative_body_targets(robot_p, robot_q, anchor_ref_p, anchor_ref_q, body_p, body_q)
    d = body_p - anchor_ref_p
    expected = np.stack([-d[:, 1], d[:, 0], d[:, 2]], -1) + np.array([1.0, 2.0, 0.8])
    # The roll perturbs the extracted yaw a little; allow for it.
    np.testing.assert_allclose(p, expected, atol=0.05)
    assert np.allclose(p[:, 2] - 0.8, d[:, 2], atol=1e-6)  # height is the reference's, exactly
    # With a pure yaw offset the result is exact.
    robot_q = np.asarray(wm.quat_mul(yaw, anchor_ref_q))
    p, q = T.relative_body_targets(robot_p, robot_q, anchor_ref_p, anchor_ref_q, body_p, body_q)
    np.testing.assert_allclose(p, expected, atol=1e-5)
    np.testing.assert_allclose(T.rot_error(q, wm.quat_mul(yaw, body_q)), 0.0, atol=1e-3)


def test_penalties_hand_computed():
    assert float(T.action_rate_l2(np.array([1.0, 2.0]), np.array([0.5, 0.0]))) == pytest.approx(4.25)
    assert float(T.action_l2(np.array([1.0, -2.0]))) == pytest.approx(5.0)
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    assert float(T.joint_limit_l1(np.array([1.5, -0.25]), lo, hi)) == pytest.approx(0.75)
    assert float(T.joint_limit_l1(np.array([0.5, 1.0]), lo, hi)) == 0.0
    slo, shi = T.soft_joint_limits(lo, hi, 0.9)
    np.testing.assert_allclose(slo, [-0.9, 0.1], atol=1e-6)
    np.testing.assert_allclose(shi, [0.9, 1.9], atol=1e-6)
    assert float(T.joint_limit_l1(np.array([0.95, 1.0]), slo, shi)) == pytest.approx(0.05)


def test_kernels_batch_jit_vmap_and_have_finite_gradients():
    rng = np.random.default_rng(2)
    q = np.asarray(wm.quat_normalize(rng.normal(size=(6, 5, 4))))
    p = rng.normal(size=(6, 5, 3))
    f = lambda p, q: T.body_pos_exp(p, p * 0.9) * T.body_ori_exp(q, q[::-1])  # noqa: E731
    batched = np.asarray(f(p, q))
    assert batched.shape == (6,)
    np.testing.assert_allclose(jax.jit(f)(p, q), batched, rtol=1e-5)
    np.testing.assert_allclose(jax.vmap(f)(jnp.asarray(p), jnp.asarray(q)), [f(p[i], q[i]) for i in range(6)], rtol=1e-5)
    # Zero error: the rotation error's gradient must not be NaN at the optimum.
    g = jax.grad(lambda q: T.body_ori_exp(q, jnp.asarray(q[0])).sum())(jnp.asarray(q[0]))
    assert np.isfinite(g).all()
    g = jax.grad(lambda x: T.anchor_pos_exp(x, jnp.zeros(3)))(jnp.zeros(3))
    assert np.isfinite(g).all()


def test_object_keypoint_laplace_hand_computed():
    pos = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 1.0]], np.float32)  # K = 2 parts
    quat = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], np.float32)
    np.testing.assert_allclose(np.asarray(T.object_keypoint_laplace(pos, quat, pos, quat)), [1.0, 1.0], atol=1e-6)
    # A 3 cm shift moves every keypoint 3 cm: exp(-0.03 / 0.1).
    shifted = pos + np.array([0.0, 0.03, 0.0], np.float32)
    np.testing.assert_allclose(np.asarray(T.object_keypoint_laplace(shifted, quat, pos, quat)), math.exp(-0.3), rtol=1e-5)
    # A turn of a about z moves the four x/y keypoints (1 m out) by 2 sin(a/2), the two z keypoints not at all.
    a = 0.2
    turned = np.asarray(wm.quat_mul(np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)], np.float32), quat))
    d = 4.0 / 6.0 * 2.0 * math.sin(a / 2)
    np.testing.assert_allclose(np.asarray(T.object_keypoint_laplace(pos, turned, pos, quat)), math.exp(-d / 0.1), rtol=1e-4)
    np.testing.assert_allclose(
        np.asarray(T.object_keypoint_laplace(pos, turned, pos, quat, offset=0.5, scale=0.2)), math.exp(-0.5 * d / 0.2), rtol=1e-4
    )
