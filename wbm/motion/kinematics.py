"""Velocities and forward kinematics of G1 motions: the tracker's reference.

Frames and conventions (used by every field below):

* `_w`: the motion's world frame (z-up, floor at z = 0); `_b`: the pelvis frame.
* Root = the `pelvis` body (the free joint's child).
* Body poses are the body frames of the compiled MuJoCo model (`xpos`, `xquat`
  of `robots.g1_dex3.model`), i.e. the URDF link frames, not the COM frames.
* Body linear velocity = velocity of the body frame origin, in world axes;
  body angular velocity in world axes. Both equal
  `mj_objectVelocity(mjOBJ_XBODY, ..., flg_local=0)`; they are not the COM
  velocity (`mjOBJ_BODY`, IsaacLab's `body_com_lin_vel_w`).
* Velocities come from central finite differences of the motion's
  configuration (one-sided at the ends), then pass through the model's
  Jacobians, so body velocities are exactly `J(q_t) qdot_t`.

The root angular velocity uses the quaternion logarithm rather than differences
of quaternion components: with `q_{t+1} = exp(w dt) q_t` (world-frame w),
`w_t = log(q_{t+1} q_{t-1}^*) / (2 dt)`, which is exact for constant w.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Sequence

import numpy as np

from robots.g1_dex3 import constants as c
from robots.g1_dex3.model import compile_model, qpos_indices, qvel_indices
from wbm.math import quat_conj, quat_mul, quat_rotate_inv, quat_to_rotvec
from wbm.motion.format import Motion, resample_motion, standing_motion


@functools.lru_cache(maxsize=1)
def g1_mj_model():
    """The compiled MuJoCo G1 (`"mjx"` variant: no meshes), cached per process."""
    return compile_model("mjx")


def finite_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of `x (T, ...)`: central differences inside, one-sided at the ends; zeros for T = 1."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, axis=0)


def root_angular_velocity_w(root_quat: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity `(T, 3)` of wxyz orientations `root_quat (T, 4)`.

    Central `log(q_{t+1} q_{t-1}^*) / (2 dt)` inside, one-step differences at the ends.
    """
    q = np.asarray(root_quat, dtype=np.float64)
    num_frames = q.shape[0]
    if num_frames < 2:
        return np.zeros((num_frames, 3))
    omega = np.empty((num_frames, 3))
    omega[0] = np.asarray(quat_to_rotvec(quat_mul(q[1], quat_conj(q[0])))) / dt
    omega[-1] = np.asarray(quat_to_rotvec(quat_mul(q[-1], quat_conj(q[-2])))) / dt
    if num_frames > 2:
        omega[1:-1] = np.asarray(quat_to_rotvec(quat_mul(q[2:], quat_conj(q[:-2])))) / (2.0 * dt)
    return omega


@dataclasses.dataclass(frozen=True, eq=False)
class MotionReference:
    """Everything a tracker reads from a motion, time-major, float64.

    Attributes:
        fps: frames per second.
        body_names: (B,) bodies of `body_*`, in this order.
        root_pos_w: (T, 3) pelvis position.
        root_quat_w: (T, 4) pelvis orientation, wxyz.
        root_lin_vel_w: (T, 3) pelvis origin velocity, world axes.
        root_ang_vel_w: (T, 3) pelvis angular velocity, world axes.
        root_ang_vel_b: (T, 3) the same in the pelvis frame (MuJoCo's free-joint qvel[3:6]).
        joint_pos: (T, 29) body joints, rad (`constants.BODY_JOINTS`).
        joint_vel: (T, 29) rad/s.
        hand_joint_pos: (T, 14) Dex3 joints (the standing pose's when the motion has none).
        hand_joint_vel: (T, 14).
        body_pos_w: (T, B, 3) body frame origins.
        body_quat_w: (T, B, 4) body frame orientations, wxyz.
        body_lin_vel_w: (T, B, 3) body frame origin velocities, world axes.
        body_ang_vel_w: (T, B, 3) body angular velocities, world axes.
        com_pos_w: (T, 3) whole-robot centre of mass.
    """

    fps: float
    body_names: tuple[str, ...]
    root_pos_w: np.ndarray
    root_quat_w: np.ndarray
    root_lin_vel_w: np.ndarray
    root_ang_vel_w: np.ndarray
    root_ang_vel_b: np.ndarray
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    hand_joint_pos: np.ndarray
    hand_joint_vel: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    body_lin_vel_w: np.ndarray
    body_ang_vel_w: np.ndarray
    com_pos_w: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.root_pos_w.shape[0])


def _hand_joint_pos(motion: Motion) -> np.ndarray:
    if motion.hand_joint_pos is not None:
        return np.asarray(motion.hand_joint_pos, dtype=np.float64)
    stand = np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.HAND_JOINTS])
    return np.broadcast_to(stand, (motion.num_frames, c.NUM_HAND_JOINTS)).copy()


def motion_qpos(motion: Motion, model=None) -> np.ndarray:
    """MuJoCo qpos `(T, nq)` of the G1 model for every frame of `motion`."""
    model = g1_mj_model() if model is None else model
    num_frames = motion.num_frames
    free = model.jnt_qposadr[model.joint(c.FREE_JOINT).id]
    qpos = np.tile(model.qpos0, (num_frames, 1))
    qpos[:, free : free + 3] = motion.root_pos
    qpos[:, free + 3 : free + 7] = motion.root_quat
    qpos[:, qpos_indices(model)] = np.concatenate([motion.joint_pos, _hand_joint_pos(motion)], axis=1)
    return qpos


def _body_ids(model, body_names: Sequence[str]) -> np.ndarray:
    names = _model_body_names(model)
    missing = [n for n in body_names if n not in names]
    if missing:
        raise KeyError(f"{missing} are not bodies of the G1 model; bodies: {names}")
    return np.array([names.index(n) for n in body_names], dtype=np.int64)


def _model_body_names(model) -> tuple[str, ...]:
    return tuple(model.body(i).name for i in range(model.nbody))


def _forward(
    model, qpos: np.ndarray, qvel: np.ndarray | None, body_ids: np.ndarray, site_ids: np.ndarray | None = None,
    com: bool = True,
) -> dict[str, np.ndarray]:
    """MuJoCo C kinematics per frame. qpos (T, nq), qvel (T, nv) or None.

    Returns pos (T, B, 3), quat (T, B, 4), com (T, 3) (unless `com` is False: no `mj_comPos`, ~2.7 of the
    ~20 us a frame costs), and with qvel lin_vel, ang_vel (T, B, 3); with site_ids site_pos (T, S, 3).
    """
    import mujoco

    data = mujoco.MjData(model)
    num_frames, num_bodies = qpos.shape[0], len(body_ids)
    root = model.body(c.ROOT_BODY).id
    com = com or qvel is not None  # the velocities need mj_comPos
    out = {
        "pos": np.empty((num_frames, num_bodies, 3)),
        "quat": np.empty((num_frames, num_bodies, 4)),
    }
    com_out = np.empty((num_frames, 3)) if com else None
    if com:
        out["com"] = com_out
    if site_ids is not None:
        out["site_pos"] = np.empty((num_frames, len(site_ids), 3))
    if qvel is not None:
        cvel = np.empty((num_frames, num_bodies, 6))
        ref = np.empty((num_frames, num_bodies, 3))
        tree_root = model.body_rootid[body_ids]
    # MjData's arrays fetched once (each attribute access builds a new numpy view) and copied whole per frame, the
    # bodies picked after the loop: one gather instead of one per frame.
    data_qpos, xpos, xquat, subtree_com, site_xpos = data.qpos, data.xpos, data.xquat, data.subtree_com, data.site_xpos
    all_pos, all_quat = np.empty((num_frames,) + xpos.shape), np.empty((num_frames,) + xquat.shape)
    for t in range(num_frames):
        data_qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        all_pos[t], all_quat[t] = xpos, xquat
        if com:
            mujoco.mj_comPos(model, data)
            com_out[t] = subtree_com[root]
        if site_ids is not None:
            out["site_pos"][t] = site_xpos[site_ids]
        if qvel is not None:
            data.qvel[:] = qvel[t]
            mujoco.mj_comVel(model, data)
            cvel[t] = data.cvel[body_ids]
            ref[t] = data.subtree_com[tree_root]
    out["pos"], out["quat"] = all_pos[:, body_ids], all_quat[:, body_ids]
    if qvel is not None:
        # cvel is the spatial velocity [w; v] at the tree's subtree COM, world
        # axes; move its linear part to the body origin: v_o = v_c + w x (x_o - x_c).
        ang = cvel[..., :3]
        out["ang_vel"] = ang
        out["lin_vel"] = cvel[..., 3:] + np.cross(ang, out["pos"] - ref)
    return out


def body_poses(motion: Motion, body_names: Sequence[str], model=None) -> tuple[np.ndarray, np.ndarray]:
    """World poses of `body_names` on every frame: pos (T, B, 3), quat (T, B, 4) wxyz."""
    model = g1_mj_model() if model is None else model
    out = _forward(model, motion_qpos(motion, model), None, _body_ids(model, body_names), com=False)
    return out["pos"], out["quat"]


def site_positions(motion: Motion, site_names: Sequence[str], model=None) -> np.ndarray:
    """World positions `(T, S, 3)` of MuJoCo sites (`constants.SITE_FRAMES`) on every frame."""
    model = g1_mj_model() if model is None else model
    ids = np.array([model.site(n).id for n in site_names], dtype=np.int64)
    return _forward(model, motion_qpos(motion, model), None, np.array([0]), ids, com=False)["site_pos"]


def com_positions(motion: Motion, model=None) -> np.ndarray:
    """Whole-robot centre of mass `(T, 3)` in the world frame."""
    model = g1_mj_model() if model is None else model
    return _forward(model, motion_qpos(motion, model), None, np.array([0]))["com"]


def reference_from_motion(
    motion: Motion,
    body_names: Sequence[str] = (c.ROOT_BODY, c.ANCHOR_BODY) + c.FOOT_BODIES + c.WRIST_BODIES,
    fps: float | None = None,
    model=None,
) -> MotionReference:
    """Resample (optional) and compute every reference field of `motion`; see `MotionReference`.

    Args:
        motion: the motion.
        body_names: bodies of the G1 MuJoCo model to report (any of `model.body(i).name`).
        fps: resample to this rate first (slerp for the root orientation), e.g. the tracker's 50 Hz.
        model: a compiled G1 MjModel; defaults to `robots.g1_dex3.model.compile_model("mjx")`.
    """
    if fps is not None:
        motion = resample_motion(motion, fps)
    model = g1_mj_model() if model is None else model
    dt = motion.dt
    root_pos = np.asarray(motion.root_pos, dtype=np.float64)
    root_quat = np.asarray(motion.root_quat, dtype=np.float64)
    joint_pos = np.asarray(motion.joint_pos, dtype=np.float64)
    hand_pos = _hand_joint_pos(motion)
    lin_vel_w = finite_difference(root_pos, dt)
    ang_vel_w = root_angular_velocity_w(root_quat, dt)
    ang_vel_b = np.asarray(quat_rotate_inv(root_quat, ang_vel_w))
    joint_vel = finite_difference(joint_pos, dt)
    hand_vel = finite_difference(hand_pos, dt)

    qpos = motion_qpos(motion, model)
    qvel = np.zeros((motion.num_frames, model.nv))
    free = model.jnt_dofadr[model.joint(c.FREE_JOINT).id]
    qvel[:, free : free + 3] = lin_vel_w  # MuJoCo free joint: linear velocity in world axes,
    qvel[:, free + 3 : free + 6] = ang_vel_b  # angular velocity in the body frame
    qvel[:, qvel_indices(model)] = np.concatenate([joint_vel, hand_vel], axis=1)
    body_names = tuple(body_names)
    out = _forward(model, qpos, qvel, _body_ids(model, body_names))
    return MotionReference(
        fps=float(motion.fps),
        body_names=body_names,
        root_pos_w=root_pos,
        root_quat_w=root_quat,
        root_lin_vel_w=lin_vel_w,
        root_ang_vel_w=ang_vel_w,
        root_ang_vel_b=ang_vel_b,
        joint_pos=joint_pos,
        joint_vel=joint_vel,
        hand_joint_pos=hand_pos,
        hand_joint_vel=hand_vel,
        body_pos_w=out["pos"],
        body_quat_w=out["quat"],
        body_lin_vel_w=out["lin_vel"],
        body_ang_vel_w=out["ang_vel"],
        com_pos_w=out["com"],
    )


def stand_target_poses(target_frames: Sequence[str] = c.WRIST_BODIES) -> tuple[np.ndarray, np.ndarray]:
    """Poses of bodies `target_frames` at the standing keyframe: pos (2, 3), quat (2, 4) wxyz (robot frame).

    MuJoCo FK (no placo): the planners' rest targets, also needed where placo is
    not installed (the GPU machine).
    """
    pos, quat = body_poses(standing_motion(1), target_frames)
    return pos[0], quat[0]


UPPER_BODY_JOINTS = tuple(
    j for j in c.BODY_JOINTS
    if j.startswith(("waist_", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"))
)
"""The joints above the pelvis: no foot contact force acts on them, so inverse dynamics without contacts is exact."""


def upper_body_effort(motion: Motion, model=None) -> np.ndarray:
    """`(T, len(UPPER_BODY_JOINTS))` the torque each waist and arm joint needs to play `motion`, as a fraction of
    its actuator limit (`jnt_actfrcrange`, the URDF efforts: shoulders and elbows 25 N m, wrist pitch/yaw 5).

    MuJoCo inverse dynamics (`mj_inverse`: inertia, Coriolis, gravity) with the floating base moving as the clip
    says; velocities and accelerations by central differences (`finite_difference`). The constraints are
    switched off: a foot's contact Jacobian has no column for a joint above the pelvis, so these rows do not
    depend on the contact forces (the legs' torques do; they are not estimated here), and a joint held at its
    limit is held by its actuator (with limits on, a float32 clip a hair past a limit read 5.3 x where its
    float64 original read 0.11).
    """
    import mujoco

    model = g1_mj_model() if model is None else model
    ref = reference_from_motion(motion, (c.ROOT_BODY,), model=model)
    qpos = motion_qpos(motion, model)
    qvel = np.zeros((motion.num_frames, model.nv))
    free = model.jnt_dofadr[model.joint(c.FREE_JOINT).id]
    qvel[:, free : free + 3] = ref.root_lin_vel_w
    qvel[:, free + 3 : free + 6] = ref.root_ang_vel_b
    qvel[:, qvel_indices(model)] = np.concatenate([ref.joint_vel, ref.hand_joint_vel], axis=1)
    qacc = finite_difference(qvel, motion.dt)
    dofs = np.array([model.jnt_dofadr[model.joint(j).id] for j in UPPER_BODY_JOINTS])
    limit = np.array([model.jnt_actfrcrange[model.joint(j).id, 1] for j in UPPER_BODY_JOINTS])
    saved = model.opt.disableflags
    model.opt.disableflags = saved | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    data = mujoco.MjData(model)
    out = np.empty((motion.num_frames, len(dofs)))
    try:
        for t in range(motion.num_frames):
            data.qpos[:], data.qvel[:], data.qacc[:] = qpos[t], qvel[t], qacc[t]
            mujoco.mj_inverse(model, data)
            out[t] = np.abs(data.qfrc_inverse[dofs]) / limit
    finally:
        model.opt.disableflags = saved
    return out
