"""Rotations (wxyz quaternions), rigid transforms and resampling.

Every function broadcasts over leading axes and runs in the namespace of its
inputs: jax in, jax out (jit/vmap-safe); numpy in, numpy out (fast eager calls).
"""

from wbm.math.quat import (
    euler_xyz_to_quat,
    matrix_to_quat,
    quat_angle_between,
    quat_canonical,
    quat_sign_continuous,
    quat_conj,
    quat_from_axis_angle,
    quat_from_rotvec,
    quat_identity,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_rotate_inv,
    quat_slerp,
    quat_to_matrix,
    quat_to_rotvec,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    quat_yaw,
    yaw_quat,
)
from wbm.math.se3 import pose_compose, pose_inverse, pose_relative, transform_point, transform_point_inv
from wbm.math.interp import min_jerk, min_jerk_segments, resample_linear, resample_quat

__all__ = [
    "min_jerk",
    "min_jerk_segments",
    "euler_xyz_to_quat",
    "matrix_to_quat",
    "quat_angle_between",
    "quat_canonical",
    "quat_sign_continuous",
    "quat_conj",
    "quat_from_axis_angle",
    "quat_from_rotvec",
    "quat_identity",
    "quat_mul",
    "quat_normalize",
    "quat_rotate",
    "quat_rotate_inv",
    "quat_slerp",
    "quat_to_matrix",
    "quat_to_rotvec",
    "quat_wxyz_to_xyzw",
    "quat_xyzw_to_wxyz",
    "quat_yaw",
    "yaw_quat",
    "pose_compose",
    "pose_inverse",
    "pose_relative",
    "transform_point",
    "transform_point_inv",
    "resample_linear",
    "resample_quat",
]
