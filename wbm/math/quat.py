"""Unit quaternions in MuJoCo's **wxyz** order.

Shapes: a quaternion is `(..., 4)`, a vector `(..., 3)`, a rotation matrix
`(..., 3, 3)`; leading axes broadcast. Angles in radians. A quaternion and its
negation are the same rotation; functions that compare rotations account for it.

Every function runs in the array namespace of its inputs (`wbm.math.backend`):
jax arrays and tracers give jnp (jit/vmap/grad-safe), numpy arrays and Python
numbers give numpy. Why both: eager jnp compiles once per new shape, which
costs seconds per call on whole clips of varying length T on the CPU.
"""

from __future__ import annotations

import numpy as np

from wbm.math.backend import array_namespace

_EPS = 1e-9


def quat_identity(shape: tuple[int, ...] = ()):
    """Identity rotation `(*shape, 4)` (numpy; it mixes with either namespace)."""
    return np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), (*shape, 4))


def quat_normalize(q):
    """`(..., 4)` scaled to unit norm."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    return q / xp.maximum(xp.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def quat_canonical(q):
    """The representative with w >= 0 (for hashing and comparisons)."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    return xp.where(q[..., :1] < 0.0, -q, q)


def quat_conj(q):
    """Conjugate = inverse for a unit quaternion."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    return q * xp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_mul(q1, q2):
    """Hamilton product `q1 * q2` (apply q2 first, then q1)."""
    xp = array_namespace(q1, q2)
    q1, q2 = xp.asarray(q1), xp.asarray(q2)
    w1, x1, y1, z1 = xp.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = xp.moveaxis(q2, -1, 0)
    return xp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_rotate(q, v):
    """Rotate vectors `v (..., 3)` by unit quaternions `q (..., 4)`."""
    xp = array_namespace(q, v)
    q, v = xp.asarray(q), xp.asarray(v)
    w = q[..., :1]
    u = q[..., 1:]
    # v' = v + 2 w (u x v) + 2 u x (u x v): no quaternion products needed.
    uv = xp.cross(u, v)
    return v + 2.0 * (w * uv + xp.cross(u, uv))


def quat_rotate_inv(q, v):
    """Rotate `v` by the inverse of `q` (world -> body for a body's `quat_w`)."""
    xp = array_namespace(q, v)
    return quat_rotate(quat_conj(q), v)


def quat_from_axis_angle(axis, angle):
    """Rotation of `angle (...)` about unit-normalized `axis (..., 3)`."""
    xp = array_namespace(axis, angle)
    axis = xp.asarray(axis)
    angle = xp.asarray(angle)
    axis = axis / xp.maximum(xp.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    half = 0.5 * angle[..., None]
    return xp.concatenate([xp.cos(half), xp.sin(half) * axis], axis=-1)


def quat_from_rotvec(rotvec):
    """Exponential map: rotation vector `(..., 3)` (axis * angle) -> quaternion."""
    xp = array_namespace(rotvec)
    rotvec = xp.asarray(rotvec)
    sq = xp.sum(rotvec * rotvec, axis=-1, keepdims=True)
    # Near zero the norm's gradient is undefined: use the series of cos(a/2) and
    # sin(a/2)/a in a^2 there, so values and gradients stay finite at exactly 0.
    small = sq < 1e-12
    angle = xp.sqrt(xp.where(small, 1.0, sq))
    w = xp.where(small, 1.0 - sq / 8.0, xp.cos(0.5 * angle))
    scale = xp.where(small, 0.5 - sq / 48.0, xp.sin(0.5 * angle) / angle)
    return xp.concatenate([w, scale * rotvec], axis=-1)


def quat_to_rotvec(q):
    """Logarithm map: unit quaternion -> rotation vector `(..., 3)`, angle in [0, pi]."""
    xp = array_namespace(q)
    q = quat_canonical(xp.asarray(q))
    w = xp.clip(q[..., :1], -1.0, 1.0)
    u = q[..., 1:]
    s = xp.linalg.norm(u, axis=-1, keepdims=True)
    angle = 2.0 * xp.arctan2(s, w)
    small = s < 1e-7
    safe = xp.where(small, 1.0, s)
    scale = xp.where(small, 2.0 / xp.maximum(w, _EPS), angle / safe)
    return scale * u


def quat_angle_between(q1, q2):
    """Geodesic angle `(...)` in [0, pi] between two rotations (sign-invariant)."""
    xp = array_namespace(q1, q2)
    q1, q2 = xp.asarray(q1), xp.asarray(q2)
    dot = xp.abs(xp.sum(q1 * q2, axis=-1))
    # 2*acos(|dot|) loses precision near 0; the atan2 form does not.
    rel = quat_mul(quat_conj(q1), q2)
    return 2.0 * xp.arctan2(xp.linalg.norm(rel[..., 1:], axis=-1), xp.clip(dot, 0.0, 1.0))


def quat_to_matrix(q):
    """Unit quaternion `(..., 4)` -> rotation matrix `(..., 3, 3)` (columns = body axes in world)."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    w, x, y, z = xp.moveaxis(q, -1, 0)
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return xp.stack([xp.stack([r00, r01, r02], -1), xp.stack([r10, r11, r12], -1), xp.stack([r20, r21, r22], -1)], -2)


def matrix_to_quat(m):
    """Rotation matrix `(..., 3, 3)` -> unit quaternion `(..., 4)` with w >= 0.

    Uses the largest of the four candidate denominators for each input, so it is
    accurate for every rotation (jit-safe: all four are computed, one is chosen).
    """
    xp = array_namespace(m)
    m = xp.asarray(m)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cands = xp.stack(
        [
            xp.stack([1 + tr, m21 - m12, m02 - m20, m10 - m01], -1),
            xp.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            xp.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            xp.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # (..., 4 candidates, 4)
    diag = xp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = xp.argmax(diag, axis=-1)
    q = xp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical(quat_normalize(q))


def quat_slerp(q0, q1, t):
    """Spherical interpolation from `q0` (t=0) to `q1` (t=1) along the short arc.

    `t` broadcasts as `(...)`. Falls back to normalized lerp for nearly equal
    rotations, where slerp's division is ill-conditioned.
    """
    xp = array_namespace(q0, q1, t)
    q0, q1, t = xp.asarray(q0), xp.asarray(q1), xp.asarray(t)
    dot = xp.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = xp.where(dot < 0.0, -q1, q1)
    dot = xp.abs(dot)
    t = t[..., None]
    theta = xp.arccos(xp.clip(dot, -1.0, 1.0))
    sin_theta = xp.sin(theta)
    close = sin_theta < 1e-6
    safe = xp.where(close, 1.0, sin_theta)
    w0 = xp.where(close, 1.0 - t, xp.sin((1.0 - t) * theta) / safe)
    w1 = xp.where(close, t, xp.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


def quat_sign_continuous(q):
    """Time-major quaternions `q (T, 4)` with signs flipped so that consecutive ones have a non-negative dot
    product (the same rotations; interpolation and finite differences then take the short way)."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    negative = (xp.sum(q[1:] * q[:-1], axis=-1) < 0).astype(xp.int32)
    flip = xp.cumsum(xp.concatenate([xp.zeros(1, dtype=xp.int32), negative])) % 2 == 1
    return xp.where(flip[:, None], -q, q)


def quat_xyzw_to_wxyz(q):
    """Reorder a quaternion from (x, y, z, w) to MuJoCo's (w, x, y, z)."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    return xp.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quat_wxyz_to_xyzw(q):
    """Reorder a quaternion from (w, x, y, z) to (x, y, z, w) (scipy, pinocchio)."""
    xp = array_namespace(q)
    q = xp.asarray(q)
    return xp.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def euler_xyz_to_quat(euler):
    """Extrinsic X-Y-Z Euler angles `(..., 3)` (rotate about world x, then world y,
    then world z) -> quaternion. Equal to intrinsic z-y'-x'' with reversed angles:
    R = Rz(c) @ Ry(b) @ Rx(a).
    """
    xp = array_namespace(euler)
    euler = xp.asarray(euler)
    ex = xp.array([1.0, 0.0, 0.0])
    ey = xp.array([0.0, 1.0, 0.0])
    ez = xp.array([0.0, 0.0, 1.0])
    qx = quat_from_axis_angle(ex, euler[..., 0])
    qy = quat_from_axis_angle(ey, euler[..., 1])
    qz = quat_from_axis_angle(ez, euler[..., 2])
    return quat_mul(qz, quat_mul(qy, qx))


def quat_yaw(q):
    """Heading angle `(...)`: the yaw of the body x axis projected on the ground plane."""
    xp = array_namespace(q)
    x_w = quat_rotate(q, xp.array([1.0, 0.0, 0.0]))
    return xp.arctan2(x_w[..., 1], x_w[..., 0])


def yaw_quat(q):
    """The pure-yaw rotation `(..., 4)` with the same heading as `q` (gravity-aligned frame)."""
    xp = array_namespace(q)
    yaw = quat_yaw(q)
    return quat_from_axis_angle(xp.array([0.0, 0.0, 1.0]), yaw)
