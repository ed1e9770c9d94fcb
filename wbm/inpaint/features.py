"""Motion features of the inpainting model: `Motion` <-> per-frame vectors.

Frames. The **heading frame** of frame t sits on the floor below the pelvis,
(x_t, y_t, 0), rotated by the pelvis heading (yaw) psi_t about z. A **chunk
frame** is the heading frame of one chosen frame (the last context frame of a
generation chunk): root trajectories and the root module's wrist inputs are
expressed in it.

Per-frame feature vector (`FEATURE_GROUPS`, in this order, F = 109):

| group | size | meaning |
|---|---|---|
| `root_vel_h` | 2 | pelvis horizontal velocity, heading frame of t, forward difference (m/s) |
| `yaw_rate` | 1 | wrap(psi_{t+1} - psi_t) / dt (rad/s) |
| `root_height` | 1 | pelvis z (m) |
| `root_tilt` | 6 | pelvis orientation in the heading frame, 6-D (roll/pitch part) |
| `joint_pos` | 29 | body joints (rad), `constants.BODY_JOINTS` |
| `joint_vel` | 29 | central differences (rad/s) |
| `body_pos_h` | 27 | `KEY_BODIES` origins in the heading frame (m) |
| `wrist_rot_h` | 12 | `*_wrist_yaw_link` orientations in the heading frame, 6-D, left then right |
| `foot_contact` | 2 | 1 when a foot's lowest sole point is below `contact_height` and it moves slower than `contact_speed` |

The last frame repeats the previous frame's forward differences, so
`features_to_motion` integrates the root back exactly (`root_vel_h`, `yaw_rate`
from a start pose) and the round trip is exact up to float error.

Conditions (what a planner is given): per (frame, wrist) the wrist pose as
`COND_DIM = 9` numbers, position (3) and 6-D orientation (6), either in each
frame's own heading frame (`wrist_conditions`, the pose module's input) or in a
chunk frame (the root module's input).

Root trajectory in a chunk frame: `(T, 5)` = x, y, z, cos(psi - psi0), sin(psi - psi0).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
import torch

from robots.g1_dex3 import constants as c
from wbm.inpaint.fk import TorchFK
from wbm.inpaint.geometry import (
    matrix_to_quat,
    matrix_to_rot6d,
    quat_to_matrix,
    rot6d_to_matrix,
    rotz,
    wrap_angle,
    yaw_of_matrix,
)
from wbm.math import quat_sign_continuous
from wbm.motion.format import Motion, resample_motion
from wbm.motion.support import foot_sole_points_local

KEY_BODIES: tuple[str, ...] = (
    c.ANCHOR_BODY,
    "left_elbow_link",
    "right_elbow_link",
    *c.WRIST_BODIES,
    "left_knee_link",
    "right_knee_link",
    *c.FOOT_BODIES,
)
FEATURE_GROUPS: tuple[tuple[str, int], ...] = (
    ("root_vel_h", 2),
    ("yaw_rate", 1),
    ("root_height", 1),
    ("root_tilt", 6),
    ("joint_pos", c.NUM_BODY_JOINTS),
    ("joint_vel", c.NUM_BODY_JOINTS),
    ("body_pos_h", 3 * len(KEY_BODIES)),
    ("wrist_rot_h", 12),
    ("foot_contact", 2),
)
FEATURE_DIM = sum(n for _, n in FEATURE_GROUPS)
COND_DIM = 9  # wrist position (3) + 6-D orientation (6)
ROOT_DIM = 5  # x, y, z, cos dpsi, sin dpsi (chunk frame)
WRIST_KEY_INDEX = (KEY_BODIES.index(c.WRIST_BODIES[0]), KEY_BODIES.index(c.WRIST_BODIES[1]))
FOOT_KEY_INDEX = (KEY_BODIES.index(c.FOOT_BODIES[0]), KEY_BODIES.index(c.FOOT_BODIES[1]))

CONTACT_HEIGHT = 0.02  # m: lowest sole point below this -> foot may be in contact
CONTACT_SPEED = 0.3  # m/s: ... and moving slower than this horizontally


def feature_slice(group: str) -> slice:
    """Columns of `group` in the feature vector."""
    start = 0
    for name, size in FEATURE_GROUPS:
        if name == group:
            return slice(start, start + size)
        start += size
    raise KeyError(f"unknown feature group {group!r}; groups: {[n for n, _ in FEATURE_GROUPS]}")


@dataclasses.dataclass(frozen=True, eq=False)
class ClipArrays:
    """Everything training needs from one clip, time-major (float32 numpy).

    Attributes:
        name: clip name.
        features: (T, F) raw (unnormalized) features.
        root_w: (T, 4) pelvis x, y, z (m) and heading psi (rad, unwrapped), world.
        wrist_pos_w: (T, 2, 3) `*_wrist_yaw_link` origins, world.
        wrist_rot_w: (T, 2, 3, 3) their orientations, world.
    """

    name: str
    features: np.ndarray
    root_w: np.ndarray
    wrist_pos_w: np.ndarray
    wrist_rot_w: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.features.shape[0])


def _sole_points_local() -> torch.Tensor:
    """(2, 4, 3) sole points of the left and right foot in their `*_ankle_roll_link` frames."""
    left = foot_sole_points_local()
    return torch.as_tensor(np.stack([left, left * np.array([1.0, -1.0, 1.0])]), dtype=torch.float64)


def sole_heights(foot_pos: torch.Tensor, foot_rot: torch.Tensor) -> torch.Tensor:
    """Lowest sole point height `(..., 2)` of feet at `foot_pos (..., 2, 3)`, `foot_rot (..., 2, 3, 3)`."""
    local = _sole_points_local().to(foot_pos)  # (2, 4, 3)
    pts = foot_pos[..., None, :] + torch.einsum("...fij,fpj->...fpi", foot_rot, local)  # (..., 2, 4, 3)
    return pts[..., 2].min(dim=-1).values


def root_yaw_unwrapped(root_rot: torch.Tensor) -> torch.Tensor:
    """Heading `(T,)` of pelvis orientations `(T, 3, 3)`, unwrapped along time."""
    yaw = yaw_of_matrix(root_rot)
    if yaw.shape[0] < 2:
        return yaw
    step = wrap_angle(yaw[1:] - yaw[:-1])
    return torch.cat([yaw[:1], yaw[:1] + torch.cumsum(step, 0)])


def motion_to_arrays(motion: Motion, fk: TorchFK | None = None, fps: float = 30.0) -> ClipArrays:
    """Features (see the module docstring) of `motion`, resampled to `fps` first."""
    fk = TorchFK() if fk is None else fk
    motion = resample_motion(motion, fps)
    dt = 1.0 / fps
    f64 = torch.float64
    root_pos = torch.as_tensor(np.asarray(motion.root_pos), dtype=f64)  # (T, 3)
    root_rot = quat_to_matrix(torch.as_tensor(np.asarray(motion.root_quat), dtype=f64))  # (T, 3, 3)
    joint_pos = torch.as_tensor(np.asarray(motion.joint_pos), dtype=f64)  # (T, 29)
    num_frames = root_pos.shape[0]
    with torch.no_grad():
        body_pos, body_rot = fk(root_pos, root_rot, joint_pos)  # (T, B, 3), (T, B, 3, 3)
    yaw = root_yaw_unwrapped(root_rot)  # (T,)
    heading = rotz(yaw)  # (T, 3, 3)
    heading_inv = heading.transpose(-1, -2)
    origin = torch.cat([root_pos[:, :2], torch.zeros(num_frames, 1, dtype=f64)], -1)  # (T, 3)

    if num_frames >= 2:
        dpos = root_pos[1:, :2] - root_pos[:-1, :2]
        dpos = torch.cat([dpos, dpos[-1:]])  # (T, 2): forward difference, last repeated
        dyaw = yaw[1:] - yaw[:-1]
        dyaw = torch.cat([dyaw, dyaw[-1:]])
        joint_vel = torch.as_tensor(np.gradient(joint_pos.numpy(), dt, axis=0))
    else:
        dpos = torch.zeros(num_frames, 2, dtype=f64)
        dyaw = torch.zeros(num_frames, dtype=f64)
        joint_vel = torch.zeros_like(joint_pos)
    root_vel_h = (heading_inv[:, :2, :2] @ dpos[:, :, None])[..., 0] / dt  # (T, 2)
    tilt = heading_inv @ root_rot  # (T, 3, 3)

    key = [fk.tree.index(b) for b in KEY_BODIES]
    key_pos_h = torch.einsum("tij,tbj->tbi", heading_inv, body_pos[:, key] - origin[:, None])  # (T, K, 3)
    wrists = [fk.tree.index(b) for b in c.WRIST_BODIES]
    wrist_rot_h = heading_inv[:, None] @ body_rot[:, wrists]  # (T, 2, 3, 3)

    feet = [fk.tree.index(b) for b in c.FOOT_BODIES]
    foot_z = sole_heights(body_pos[:, feet], body_rot[:, feet])  # (T, 2)
    if num_frames >= 2:
        foot_speed = torch.as_tensor(np.linalg.norm(np.gradient(body_pos[:, feet, :2].numpy(), dt, axis=0), axis=-1))
    else:
        foot_speed = torch.zeros(num_frames, 2, dtype=f64)
    contact = ((foot_z < CONTACT_HEIGHT) & (foot_speed < CONTACT_SPEED)).to(f64)  # (T, 2)

    feats = torch.cat(
        [
            root_vel_h,
            (dyaw / dt)[:, None],
            root_pos[:, 2:3],
            matrix_to_rot6d(tilt),
            joint_pos,
            joint_vel,
            key_pos_h.reshape(num_frames, -1),
            matrix_to_rot6d(wrist_rot_h).reshape(num_frames, -1),
            contact,
        ],
        dim=-1,
    )
    assert feats.shape[1] == FEATURE_DIM
    return ClipArrays(
        name=str(motion.meta.get("name", "")),
        features=feats.numpy().astype(np.float32),
        root_w=torch.cat([root_pos, yaw[:, None]], -1).numpy().astype(np.float32),
        wrist_pos_w=body_pos[:, wrists].numpy().astype(np.float32),
        wrist_rot_w=body_rot[:, wrists].numpy().astype(np.float32),
    )


# ---------------------------------------------------------------------------
# Conditions and root trajectories (torch, batched)


def frame_of(root_w: torch.Tensor) -> torch.Tensor:
    """Chunk frame `(..., 3)` = (x, y, psi) of root states `(..., 4)` (x, y, z, psi)."""
    return torch.stack([root_w[..., 0], root_w[..., 1], root_w[..., 3]], -1)


def to_frame(pos_w: torch.Tensor, rot_w: torch.Tensor | None, frame: torch.Tensor):
    """World positions `(..., 3)` (and rotations `(..., 3, 3)`) into the frame
    `(..., 3)` = (x, y, psi) on the floor (broadcast over the leading dims)."""
    inv = rotz(frame[..., 2]).transpose(-1, -2)
    origin = torch.stack([frame[..., 0], frame[..., 1], torch.zeros_like(frame[..., 0])], -1)
    pos = (inv @ (pos_w - origin)[..., None])[..., 0]
    return pos, (None if rot_w is None else inv @ rot_w)


def wrist_conditions(wrist_pos_w: torch.Tensor, wrist_rot_w: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
    """Wrist conditions `(..., T, 2, 9)` of wrists `(..., T, 2, 3)`, `(..., T, 2, 3, 3)` in
    floor frames `frame (..., T, 3)` (each frame's heading frame) or `(..., 1, 3)` (one chunk frame)."""
    pos, rot = to_frame(wrist_pos_w, wrist_rot_w, frame[..., None, :])
    return torch.cat([pos, matrix_to_rot6d(rot)], -1)


def root_in_frame(root_w: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
    """Root states `(..., T, 4)` -> chunk-frame trajectory `(..., T, 5)` (frame `(..., 3)`)."""
    f = frame[..., None, :]
    pos, _ = to_frame(torch.stack([root_w[..., 0], root_w[..., 1], torch.zeros_like(root_w[..., 0])], -1), None, f)
    dpsi = root_w[..., 3] - f[..., 2]
    return torch.stack([pos[..., 0], pos[..., 1], root_w[..., 2], torch.cos(dpsi), torch.sin(dpsi)], -1)


def root_to_world(traj: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
    """Chunk-frame trajectory `(..., T, 5)` -> root states `(..., T, 4)` (x, y, z, psi)."""
    f = frame[..., None, :]
    c_, s_ = torch.cos(f[..., 2]), torch.sin(f[..., 2])
    x = f[..., 0] + c_ * traj[..., 0] - s_ * traj[..., 1]
    y = f[..., 1] + s_ * traj[..., 0] + c_ * traj[..., 1]
    psi = f[..., 2] + torch.atan2(traj[..., 4], traj[..., 3])
    return torch.stack([x, y, traj[..., 2], psi], -1)


# ---------------------------------------------------------------------------
# Normalization


@dataclasses.dataclass(frozen=True, eq=False)
class FeatureStats:
    """Mean and std (float32 tensors) of the features `(F,)`, the heading-frame
    conditions `(9,)`, the chunk-frame conditions `(9,)` and chunk-frame root
    trajectories `(5,)`, computed on the training split."""

    feat_mean: torch.Tensor
    feat_std: torch.Tensor
    cond_mean: torch.Tensor
    cond_std: torch.Tensor
    chunk_cond_mean: torch.Tensor
    chunk_cond_std: torch.Tensor
    root_mean: torch.Tensor
    root_std: torch.Tensor

    def to(self, device) -> "FeatureStats":
        return FeatureStats(**{f.name: getattr(self, f.name).to(device) for f in dataclasses.fields(self)})


# Floors of the std: a feature that barely varies in the library (e.g. a foot
# contact that is always on) must not be blown up to unit scale.
_STD_FLOOR = {"root_vel_h": 0.05, "yaw_rate": 0.1, "root_height": 0.02, "root_tilt": 0.02, "joint_pos": 0.02,
              "joint_vel": 0.1, "body_pos_h": 0.01, "wrist_rot_h": 0.02, "foot_contact": 0.5}


def compute_stats(clips: Sequence[ClipArrays], chunk_frames: int = 64, stride: int = 16) -> FeatureStats:
    """Normalization statistics over `clips` (the training split). Chunk-frame
    statistics use windows of `chunk_frames` after every `stride`-th frame (their frame =
    the frame before the window, as in generation)."""
    feats = np.concatenate([cl.features for cl in clips]).astype(np.float64)
    feat_mean, feat_std = feats.mean(0), feats.std(0)
    for name, _ in FEATURE_GROUPS:
        sl = feature_slice(name)
        feat_std[sl] = np.maximum(feat_std[sl], _STD_FLOOR[name])
    feat_mean[feature_slice("foot_contact")] = 0.5  # a binary feature: centre it, not its mean
    cond, chunk_cond, roots = [], [], []
    for cl in clips:
        root = torch.as_tensor(cl.root_w, dtype=torch.float64)
        pos = torch.as_tensor(cl.wrist_pos_w, dtype=torch.float64)
        rot = torch.as_tensor(cl.wrist_rot_w, dtype=torch.float64)
        cond.append(wrist_conditions(pos, rot, frame_of(root)).reshape(-1, COND_DIM))
        for s in range(0, max(1, cl.num_frames - chunk_frames), stride):
            fr = frame_of(root[max(s - 1, 0)])
            win = slice(s, s + chunk_frames)
            chunk_cond.append(wrist_conditions(pos[win], rot[win], fr[None]).reshape(-1, COND_DIM))
            roots.append(root_in_frame(root[win], fr))
    cond_t, chunk_t, root_t = torch.cat(cond), torch.cat(chunk_cond), torch.cat(roots)

    def ms(x: torch.Tensor, floor: float) -> tuple[torch.Tensor, torch.Tensor]:
        return x.mean(0).float(), x.std(0).clamp(min=floor).float()

    cm, cs = ms(cond_t, 0.02)
    km, ks = ms(chunk_t, 0.02)
    rm, rs = ms(root_t, 0.01)
    return FeatureStats(
        feat_mean=torch.as_tensor(feat_mean, dtype=torch.float32),
        feat_std=torch.as_tensor(feat_std, dtype=torch.float32),
        cond_mean=cm, cond_std=cs, chunk_cond_mean=km, chunk_cond_std=ks, root_mean=rm, root_std=rs,
    )


# ---------------------------------------------------------------------------
# Back to motions


def integrate_root(feats: torch.Tensor, start: torch.Tensor, dt: float) -> torch.Tensor:
    """Root states `(..., T, 4)` (x, y, z, psi) from raw features `(..., T, F)` and the
    first frame's floor pose `start (..., 3)` (x, y, psi), integrating `root_vel_h` and `yaw_rate`."""
    vel_h = feats[..., feature_slice("root_vel_h")]  # (..., T, 2)
    yaw_rate = feats[..., feature_slice("yaw_rate")][..., 0]  # (..., T)
    psi = start[..., 2:3] + torch.cat([torch.zeros_like(yaw_rate[..., :1]), torch.cumsum(yaw_rate[..., :-1] * dt, -1)], -1)
    c_, s_ = torch.cos(psi), torch.sin(psi)
    vx = c_ * vel_h[..., 0] - s_ * vel_h[..., 1]
    vy = s_ * vel_h[..., 0] + c_ * vel_h[..., 1]
    x = start[..., 0:1] + torch.cat([torch.zeros_like(vx[..., :1]), torch.cumsum(vx[..., :-1] * dt, -1)], -1)
    y = start[..., 1:2] + torch.cat([torch.zeros_like(vy[..., :1]), torch.cumsum(vy[..., :-1] * dt, -1)], -1)
    z = feats[..., feature_slice("root_height")][..., 0]
    return torch.stack([x, y, z, psi], -1)


def root_rotation(feats: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
    """Pelvis orientation `(..., T, 3, 3)` = Rz(psi) * tilt from raw features `(..., T, F)`."""
    return rotz(psi) @ rot6d_to_matrix(feats[..., feature_slice("root_tilt")])


def features_to_motion(
    feats: np.ndarray | torch.Tensor,
    fps: float,
    root_w: np.ndarray | torch.Tensor | None = None,
    start: Sequence[float] = (0.0, 0.0, 0.0),
    hand_joint_pos: np.ndarray | None = None,
    meta: dict | None = None,
) -> Motion:
    """A `Motion` from raw features `(T, F)`.

    Args:
        feats: (T, F) unnormalized features.
        fps: their frame rate.
        root_w: optional (T, 4) root states (x, y, z, psi) to use instead of integrating the
            features' root velocities (the planner passes the root module's trajectory).
        start: (x, y, psi) of the first frame when integrating.
        hand_joint_pos: optional (T, 14) Dex3 joints carried into the motion.
    """
    feats_t = torch.as_tensor(np.asarray(feats), dtype=torch.float64)
    if feats_t.ndim != 2 or feats_t.shape[1] != FEATURE_DIM:
        raise ValueError(f"features_to_motion: feats has shape {tuple(feats_t.shape)}, expected (T, {FEATURE_DIM})")
    if root_w is None:
        root = integrate_root(feats_t, torch.as_tensor(start, dtype=torch.float64), 1.0 / fps)
    else:
        root = torch.as_tensor(np.asarray(root_w), dtype=torch.float64)
    rot = root_rotation(feats_t, root[:, 3])
    quat = quat_sign_continuous(matrix_to_quat(rot).numpy())
    return Motion(
        fps=float(fps),
        root_pos=root[:, :3].numpy().copy(),
        root_quat=quat,
        joint_pos=feats_t[:, feature_slice("joint_pos")].numpy().copy(),
        hand_joint_pos=hand_joint_pos,
        meta=dict(meta or {}),
    )
