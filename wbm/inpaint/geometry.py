"""Rotation helpers in torch (rotation matrices, 6-D rotations, yaw), batched over leading dims.

The inpainting model works with rotation matrices internally (cheap to compose
and differentiate); quaternions (wxyz) appear only at the `Motion` boundary.
The 6-D rotation is the first two columns of the matrix, `[R[:, 0], R[:, 1]]`
(Zhou et al., "On the continuity of rotation representations", CVPR 2019):
continuous, and mapped back by Gram-Schmidt.
"""

from __future__ import annotations

import math

import torch


def axis_angle_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues: rotation `(..., 3, 3)` by `angle (...)` rad about unit `axis (..., 3)` (broadcast)."""
    axis, angle = torch.broadcast_tensors(axis, angle[..., None])
    angle = angle[..., 0]
    x, y, z = axis.unbind(-1)
    c, s = torch.cos(angle), torch.sin(angle)
    C = 1.0 - c
    return torch.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s,
                        y * x * C + z * s, c + y * y * C, y * z * C - x * s,
                        z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1).unflatten(-1, (3, 3))


def rotz(yaw: torch.Tensor) -> torch.Tensor:
    """Rotation `(..., 3, 3)` about +z by `yaw (...)` rad."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).unflatten(-1, (3, 3))  # one stack: these run per chunk


def yaw_of_matrix(rot: torch.Tensor) -> torch.Tensor:
    """Heading `(...)` rad: the angle of the body x axis projected on the floor."""
    return torch.atan2(rot[..., 1, 0], rot[..., 0, 0])


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles into [-pi, pi)."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def matrix_to_rot6d(rot: torch.Tensor) -> torch.Tensor:
    """`(..., 3, 3)` -> `(..., 6)`: the first two columns."""
    return torch.cat([rot[..., :, 0], rot[..., :, 1]], dim=-1)


def rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """`(..., 6)` -> orthonormal `(..., 3, 3)` by Gram-Schmidt (any 6-vector of two
    non-parallel columns maps to a rotation)."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1, eps=1e-8)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1, eps=1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """wxyz `(..., 4)` (normalized here) -> `(..., 3, 3)`."""
    q = torch.nn.functional.normalize(q, dim=-1)
    w, x, y, z = q.unbind(-1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).unflatten(-1, (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """`(..., 3, 3)` -> wxyz `(..., 4)` with w >= 0 (branch on the largest diagonal term)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.flatten(-2).unbind(-1)  # one op instead of 16 indexings
    tr = m00 + m11 + m22
    cands = torch.stack(
        [1 + tr, m21 - m12, m02 - m20, m10 - m01,
         m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20,
         m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21,
         m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1).unflatten(-1, (4, 4))  # (..., 4 candidates, 4)
    choice = torch.stack([tr, m00, m11, m22], -1).argmax(-1)  # (...)
    q = torch.take_along_dim(cands, choice[..., None, None].expand(*choice.shape, 1, 4), dim=-2)[..., 0, :]
    q = torch.nn.functional.normalize(q, dim=-1)
    return torch.where(q[..., :1] < 0, -q, q)


def slerp_matrix(r0: torch.Tensor, r1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Geodesic interpolation of rotations `(..., 3, 3)` with weight `w (...)` (0 -> r0, 1 -> r1)."""
    q0, q1 = matrix_to_quat(r0), matrix_to_quat(r1)
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    w = w[..., None]
    small = sin < 1e-6
    a = torch.where(small, 1.0 - w, torch.sin((1.0 - w) * theta) / torch.where(small, torch.ones_like(sin), sin))
    b = torch.where(small, w, torch.sin(w * theta) / torch.where(small, torch.ones_like(sin), sin))
    return quat_to_matrix(a * q0 + b * q1)
