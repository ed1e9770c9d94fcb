"""Differentiable forward kinematics of the G1 body in torch, read from the MuJoCo model.

The kinematic tree (parent, fixed offset pose, hinge axis and anchor of every
body) is read from `robots.g1_dex3.model.compile_model("mjx")`, the same model
the simulator and the motion metrics use, so body frames here are MuJoCo's
`xpos` / `xmat` (the URDF link frames). Only the body joints are modelled: the
Dex3 finger links are left out (nothing the planner needs sits below them),
the fixed palm links are kept.

MuJoCo's composition rule, per body b with parent p (`mj_kinematics`):

    R_b = R_p R(body_quat_b),  x_b = x_p + R_p body_pos_b          (fixed part)
    for a hinge with axis a and anchor c (both in b's frame), angle q:
    R_b <- R_b Rot(a, q),  x_b <- (x_b + R_b_old c) - R_b c        (rotate about the anchor)

`tests/inpaint/test_fk.py` checks this against `mj_kinematics` on random poses.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import torch

from robots.g1_dex3 import constants as c
from robots.g1_dex3.model import compile_model
from wbm.inpaint.geometry import axis_angle_matrix


@dataclasses.dataclass(frozen=True, eq=False)
class KinematicTree:
    """The G1 body tree in topological order (index 0 = the pelvis, the root).

    Attributes:
        body_names: (B,) MuJoCo body names.
        parent: (B,) index of the parent in this tree, -1 for the root.
        offset_pos: (B, 3) body origin in the parent frame (MuJoCo `body_pos`).
        offset_rot: (B, 3, 3) body orientation in the parent frame (`body_quat`).
        joint_index: (B,) index of the body's hinge in `constants.BODY_JOINTS`, -1 when fixed.
        joint_axis: (B, 3) hinge axis in the body frame (zeros when fixed).
        joint_anchor: (B, 3) hinge anchor in the body frame.
    """

    body_names: tuple[str, ...]
    parent: np.ndarray
    offset_pos: np.ndarray
    offset_rot: np.ndarray
    joint_index: np.ndarray
    joint_axis: np.ndarray
    joint_anchor: np.ndarray

    def index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} is not a body of the G1 kinematic tree; bodies: {self.body_names}") from None

    def subtree(self, bodies: tuple[str, ...]) -> "KinematicTree":
        """The tree of the root-to-body paths of `bodies` only (each path parents first, shared bodies once): its
        FK gives those bodies exactly as the whole tree's (the same operations), for a fraction of the work."""
        keep: list[int] = [0]
        for name in bodies:
            path, k = [], self.index(name)
            while k > 0:
                path.append(k)
                k = int(self.parent[k])
            keep += [k for k in path[::-1] if k not in keep]
        sub = np.array(keep)
        return KinematicTree(
            body_names=tuple(self.body_names[k] for k in keep),
            parent=np.array([-1] + [keep.index(int(self.parent[k])) for k in keep[1:]]),
            offset_pos=self.offset_pos[sub], offset_rot=self.offset_rot[sub], joint_index=self.joint_index[sub],
            joint_axis=self.joint_axis[sub], joint_anchor=self.joint_anchor[sub])


def kinematic_tree_from_model(model, fixed_bodies: tuple[str, ...] = c.PALM_BODIES) -> KinematicTree:
    """Read the body tree of a compiled G1 `MjModel`: every body moved by a body
    joint, plus the jointless `fixed_bodies` (the palms); the Dex3 finger links,
    sensors and decoration links are left out."""
    import mujoco

    joint_names = {model.joint(j).name: j for j in range(model.njnt)}
    missing = [j for j in c.BODY_JOINTS if j not in joint_names]
    if missing:
        raise ValueError(f"the MuJoCo model lacks the G1 body joints {missing}")
    root = model.body(c.ROOT_BODY).id
    hand_jnt = {joint_names[j] for j in c.HAND_JOINTS if j in joint_names}
    order: list[int] = []
    excluded: set[int] = set()
    for b in range(1, model.nbody):  # MuJoCo numbers bodies parents-first
        parent = int(model.body_parentid[b])
        jnts = range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b])
        jointless_leaf = model.body_jntnum[b] == 0 and model.body(b).name not in fixed_bodies
        if b != root and (parent in excluded or parent not in order or jointless_leaf or any(j in hand_jnt for j in jnts)):
            excluded.add(b)
            continue
        if b == root:
            order.append(b)
            continue
        if model.body_jntnum[b] > 1:
            raise ValueError(f"body {model.body(b).name} has {model.body_jntnum[b]} joints; the torch FK models one hinge per body")
        order.append(b)
    index = np.full(len(order), -1, dtype=np.int64)
    axis = np.zeros((len(order), 3))
    anchor = np.zeros((len(order), 3))
    parent = np.full(len(order), -1, dtype=np.int64)
    pos = np.zeros((len(order), 3))
    local = np.tile(np.eye(3), (len(order), 1, 1))
    for k, b in enumerate(order):
        if b == root:
            continue  # the free joint: the root pose is an input
        parent[k] = order.index(int(model.body_parentid[b]))
        pos[k] = model.body_pos[b]
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, model.body_quat[b])
        local[k] = mat.reshape(3, 3)
        if model.body_jntnum[b] == 1:
            j = int(model.body_jntadr[b])
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ValueError(f"joint {model.joint(j).name} is not a hinge")
            index[k] = c.BODY_JOINTS.index(model.joint(j).name)
            axis[k] = model.jnt_axis[j]
            anchor[k] = model.jnt_pos[j]
    return KinematicTree(
        body_names=tuple(model.body(b).name for b in order),
        parent=parent,
        offset_pos=pos,
        offset_rot=local,
        joint_index=index,
        joint_axis=axis,
        joint_anchor=anchor,
    )


@functools.lru_cache(maxsize=1)
def g1_kinematic_tree() -> KinematicTree:
    """The tree of `robots.g1_dex3.model.compile_model("mjx")`, cached per process."""
    return kinematic_tree_from_model(compile_model("mjx"))


class TorchFK(torch.nn.Module):
    """Batched, differentiable FK: root pose and 29 body joints -> body frames.

    Constant buffers (not saved with checkpoints: they come from the robot model),
    kept in float64 and cast to the joints' dtype on each call.
    """

    def __init__(self, tree: KinematicTree | None = None):
        super().__init__()
        tree = g1_kinematic_tree() if tree is None else tree
        self.tree = tree
        self.body_names = tree.body_names
        self.register_buffer("offset_pos", torch.as_tensor(tree.offset_pos, dtype=torch.float64), persistent=False)
        self.register_buffer("offset_rot", torch.as_tensor(tree.offset_rot, dtype=torch.float64), persistent=False)
        self.register_buffer("joint_axis", torch.as_tensor(tree.joint_axis, dtype=torch.float64), persistent=False)
        self.register_buffer("joint_anchor", torch.as_tensor(tree.joint_anchor, dtype=torch.float64), persistent=False)
        self._parent = [int(p) for p in tree.parent]
        self._joint = [int(j) for j in tree.joint_index]
        self._has_anchor = [bool(np.any(a != 0.0)) for a in tree.joint_anchor]

    def forward(
        self, root_pos: torch.Tensor, root_rot: torch.Tensor, joint_pos: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """root_pos (..., 3), root_rot (..., 3, 3), joint_pos (..., 29) ->
        body_pos (..., B, 3), body_rot (..., B, 3, 3) in the root's parent (world) frame."""
        dtype = joint_pos.dtype
        off_p, off_r = self.offset_pos.to(dtype), self.offset_rot.to(dtype)
        axes, anchors = self.joint_axis.to(dtype), self.joint_anchor.to(dtype)
        hinged = [b for b in range(len(self._joint)) if self._joint[b] >= 0]
        # Every hinge rotation in one batched call: (..., J, 3, 3).
        r_all = axis_angle_matrix(axes[hinged], joint_pos[..., [self._joint[b] for b in hinged]])
        slot = {b: k for k, b in enumerate(hinged)}
        pos: list[torch.Tensor] = [root_pos]
        rot: list[torch.Tensor] = [root_rot]
        for b in range(1, len(self._parent)):
            p = self._parent[b]
            r_b = rot[p] @ off_r[b]
            x_b = pos[p] + (rot[p] @ off_p[b, :, None])[..., 0]
            if b in slot:
                r_j = r_all[..., slot[b], :, :]
                if self._has_anchor[b]:
                    x_b = x_b + (r_b @ anchors[b, :, None])[..., 0]
                    r_b = r_b @ r_j
                    x_b = x_b - (r_b @ anchors[b, :, None])[..., 0]
                else:
                    r_b = r_b @ r_j
            pos.append(x_b)
            rot.append(r_b)
        return torch.stack(pos, dim=-2), torch.stack(rot, dim=-3)

    def joint_frames(
        self, body_pos: torch.Tensor, body_rot: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """World anchors `(..., B, 3)` and axes `(..., B, 3)` of each body's hinge
        (for analytic Jacobians: d x / d q_b = axis_b x (x - anchor_b))."""
        dtype = body_pos.dtype
        axes = (body_rot @ self.joint_axis.to(dtype)[:, :, None])[..., 0]
        anchors = body_pos + (body_rot @ self.joint_anchor.to(dtype)[:, :, None])[..., 0]
        return anchors, axes

    def chain(self, body: str) -> list[int]:
        """Tree indices of the hinged bodies from the root to `body` (root first)."""
        k = self.tree.index(body)
        out = []
        while k > 0:
            if self._joint[k] >= 0:
                out.append(k)
            k = self._parent[k]
        return out[::-1]

    def chain_joint_indices(self, body: str) -> list[int]:
        """`constants.BODY_JOINTS` indices of the hinges from the root to `body`."""
        return [self._joint[k] for k in self.chain(body)]
