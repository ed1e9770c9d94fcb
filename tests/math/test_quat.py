"""Quaternion and SE(3) kernels against scipy and against their own axioms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wbm import math as wm


def _random_quats(n, seed=0):
    return wm.quat_xyzw_to_wxyz(Rotation.random(n, random_state=seed).as_quat())


def test_mul_and_rotate_match_scipy():
    rng = np.random.default_rng(0)
    q1, q2 = np.asarray(_random_quats(50, 1)), np.asarray(_random_quats(50, 2))
    v = rng.normal(size=(50, 3))
    r1 = Rotation.from_quat(np.asarray(wm.quat_wxyz_to_xyzw(q1)))
    r2 = Rotation.from_quat(np.asarray(wm.quat_wxyz_to_xyzw(q2)))
    np.testing.assert_allclose(wm.quat_rotate(q1, v), r1.apply(v), atol=1e-5)
    np.testing.assert_allclose(wm.quat_rotate_inv(q1, v), r1.inv().apply(v), atol=1e-5)
    prod = np.asarray(wm.quat_wxyz_to_xyzw(wm.quat_mul(q1, q2)))
    np.testing.assert_allclose(Rotation.from_quat(prod).as_matrix(), (r1 * r2).as_matrix(), atol=1e-5)
    np.testing.assert_allclose(wm.quat_to_matrix(q1), r1.as_matrix(), atol=1e-5)


def test_matrix_round_trip_including_near_180_degrees():
    q = np.asarray(_random_quats(200, 3))
    flips = np.asarray(wm.quat_from_axis_angle(np.array([[0.3, -0.5, 0.8]] * 3), np.array([np.pi, np.pi - 1e-4, 1e-6])))
    q = np.concatenate([q, flips])
    back = wm.matrix_to_quat(wm.quat_to_matrix(q))
    np.testing.assert_allclose(wm.quat_angle_between(q, back), 0.0, atol=2e-3)


def test_rotvec_exp_log_round_trip_and_small_angle_gradient():
    rng = np.random.default_rng(4)
    axis = rng.normal(size=(100, 3))
    rv = axis / np.linalg.norm(axis, axis=-1, keepdims=True) * rng.uniform(0, 3.1, size=(100, 1))  # angle < pi
    np.testing.assert_allclose(wm.quat_to_rotvec(wm.quat_from_rotvec(rv)), rv, atol=1e-4)
    ref = Rotation.from_rotvec(rv).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(wm.quat_wxyz_to_xyzw(wm.quat_from_rotvec(rv))) * ref, -1)), 1.0, atol=1e-5)
    g = jax.grad(lambda x: wm.quat_from_rotvec(x).sum())(jnp.zeros(3))
    assert np.all(np.isfinite(g))


def test_angle_between_is_sign_invariant_and_geodesic():
    q = _random_quats(20, 5)
    axis = np.array([0.0, 0.0, 1.0])
    dq = wm.quat_from_axis_angle(axis, 0.7)
    np.testing.assert_allclose(wm.quat_angle_between(q, -q), 0.0, atol=1e-3)
    np.testing.assert_allclose(wm.quat_angle_between(q, wm.quat_mul(q, dq)), 0.7, atol=1e-5)


def test_slerp_endpoints_midpoint_and_short_arc():
    q0 = wm.quat_identity()
    q1 = wm.quat_from_axis_angle(np.array([1.0, 0, 0]), 1.2)
    np.testing.assert_allclose(wm.quat_slerp(q0, q1, 0.0), q0, atol=1e-6)
    np.testing.assert_allclose(wm.quat_slerp(q0, q1, 1.0), q1, atol=1e-6)
    np.testing.assert_allclose(wm.quat_angle_between(q0, wm.quat_slerp(q0, q1, 0.5)), 0.6, atol=1e-5)
    # -q1 is the same rotation: slerp must take the short way, not the 2pi-1.2 arc.
    np.testing.assert_allclose(wm.quat_angle_between(q0, wm.quat_slerp(q0, -q1, 0.5)), 0.6, atol=1e-5)


def test_euler_xyz_is_extrinsic_xyz():
    rng = np.random.default_rng(6)
    e = rng.uniform(-np.pi, np.pi, size=(30, 3))
    ref = Rotation.from_euler("xyz", e).as_matrix()  # scipy lowercase = extrinsic
    np.testing.assert_allclose(wm.quat_to_matrix(wm.euler_xyz_to_quat(e)), ref, atol=1e-5)


def test_yaw_quat_keeps_heading_and_is_gravity_aligned():
    q = _random_quats(20, 7)
    yq = wm.yaw_quat(q)
    np.testing.assert_allclose(wm.quat_yaw(yq), wm.quat_yaw(q), atol=1e-5)
    np.testing.assert_allclose(wm.quat_rotate(yq, np.array([0.0, 0, 1])), np.tile([0.0, 0, 1], (20, 1)), atol=1e-5)


def test_se3_inverse_compose_and_relative():
    rng = np.random.default_rng(8)
    pa, qa = rng.normal(size=(10, 3)), _random_quats(10, 9)
    pb, qb = rng.normal(size=(10, 3)), _random_quats(10, 10)
    x = rng.normal(size=(10, 3))
    pi, qi = wm.pose_inverse(pa, qa)
    pc, qc = wm.pose_compose(pa, qa, pi, qi)
    np.testing.assert_allclose(pc, 0.0, atol=1e-5)
    np.testing.assert_allclose(wm.quat_angle_between(qc, wm.quat_identity()), 0.0, atol=1e-3)
    prel, qrel = wm.pose_relative(pa, qa, pb, qb)
    pab, qab = wm.pose_compose(pa, qa, prel, qrel)
    np.testing.assert_allclose(pab, pb, atol=1e-5)
    np.testing.assert_allclose(wm.transform_point_inv(pa, qa, wm.transform_point(pa, qa, x)), x, atol=1e-5)


def test_resampling_linear_and_slerp():
    t = np.arange(31) / 30.0
    x = np.stack([t, 2 * t], -1)
    y = wm.resample_linear(x, 30.0, 60.0)
    assert y.shape == (61, 2)
    np.testing.assert_allclose(y[:, 0], np.arange(61) / 60.0, atol=1e-6)
    angles = t * 1.5
    q = np.asarray(wm.quat_from_axis_angle(np.array([0.0, 0, 1]), angles))
    q2 = wm.resample_quat(q, 30.0, 120.0)
    assert q2.shape == (121, 4)
    np.testing.assert_allclose(wm.quat_yaw(q2), np.arange(121) / 120.0 * 1.5, atol=1e-5)


@pytest.mark.parametrize("fn", [wm.quat_rotate, wm.quat_mul])
def test_jit_equals_eager(fn):
    q = _random_quats(8, 11)
    other = np.random.default_rng(1).normal(size=(8, 3)) if fn is wm.quat_rotate else _random_quats(8, 12)
    np.testing.assert_allclose(jax.jit(fn)(q, other), fn(q, other), atol=1e-6)


def test_numpy_in_numpy_out_and_jax_in_jax_out():
    q = np.asarray(_random_quats(4, 13))
    v = np.ones((4, 3))
    out_np = wm.quat_rotate(q, v)
    assert type(out_np) is np.ndarray and out_np.dtype == np.float64
    out_jax = wm.quat_rotate(jnp.asarray(q), v)
    assert isinstance(out_jax, jax.Array)
    np.testing.assert_allclose(out_np, out_jax, atol=1e-5)
    for fn, args in [
        (wm.matrix_to_quat, (wm.quat_to_matrix(q),)),
        (wm.quat_slerp, (q, q[::-1], np.full(4, 0.3))),
        (wm.quat_to_rotvec, (q,)),
        (wm.euler_xyz_to_quat, (v,)),
        (wm.quat_angle_between, (q, q[::-1])),
    ]:
        a = fn(*args)
        b = fn(*[jnp.asarray(x) for x in args])
        assert type(a) is np.ndarray
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_quat_sign_continuous_flips_to_the_short_way():
    """Hand case: q, -q (a sign flip of the same rotation), then a small turn from -q: the second and third come back
    positive; rotations unchanged."""
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q2 = np.array([np.cos(0.05), 0.0, 0.0, np.sin(0.05)])
    q = np.stack([q0, -q0, -q2])
    out = wm.quat_sign_continuous(q)
    np.testing.assert_array_equal(out, np.stack([q0, q0, q2]))
    np.testing.assert_allclose(np.asarray(wm.quat_angle_between(out, q)), 0.0, atol=1e-7)
