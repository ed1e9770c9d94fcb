"""The reference of the G1 + Dex3 residual task: a demo, its plan and its Dex3 fingers on the 50 Hz control grid.

`load_g1_reference(demo, plan, control_hz)` reads

* `demo.npz`: the objects, their trajectories and the human contacts
  (`wbm.residual.reference.object_reference_fields`, with the release's basis:
  rc = 1 in the sampler);
* `plan.npz` (`wbm plan DEMO`): the whole-body motion in the robot frame and
  the pose of that frame in the demo's world (`world_from_robot_*`). The task
  runs in the **demo's world**: the plan's root is moved there
  (`wbm.motion.plan.robot_to_world`), so the objects and the table stay where
  the demo has them and the robot stands where the planner put it;
* `<demo>.dex3_ref.npz` (`wbm data retarget DEMO --robot dex3`): the 14 Dex3
  joints, the finger reference.

Everything is resampled to `control_hz` (linear / slerp; the plan's motion
through `wbm.motion.kinematics.reference_from_motion`, which also gives the
joint velocities and the anchor and wrist poses by forward kinematics).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.residual.reference import ObjectReference, ReferenceError, object_reference_fields

REFERENCE_BODIES = (c.ANCHOR_BODY,) + c.WRIST_BODIES  # anchor, then the two end effectors


@dataclasses.dataclass(frozen=True, eq=False)
class G1Reference(ObjectReference):
    """A demo, its plan (in the demo's world) and its Dex3 fingers on the control grid (numpy, T frames).

    Attributes:
      plan_path: the plan file.
      root_pos_w, root_quat_w: `(T, 3)`, `(T, 4)` pelvis pose.
      joint_pos, joint_vel: `(T, 29)` body joints (`constants.BODY_JOINTS`), rad and rad/s.
      hand_joint_pos: `(T, 14)` Dex3 joints (`constants.HAND_JOINTS`), from the Dex3 retargeting.
      anchor_pos_w, anchor_quat_w: `(T, 3)`, `(T, 4)` the torso anchor.
      wrist_pos_w, wrist_quat_w: `(T, 2, 3)`, `(T, 2, 4)` the end effectors (`*_wrist_yaw_link`).
      world_from_robot_pos, world_from_robot_quat: `(3,)`, `(4,)` the plan's robot frame in the world.
    """

    plan_path: str
    root_pos_w: np.ndarray
    root_quat_w: np.ndarray
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    hand_joint_pos: np.ndarray
    anchor_pos_w: np.ndarray
    anchor_quat_w: np.ndarray
    wrist_pos_w: np.ndarray
    wrist_quat_w: np.ndarray
    world_from_robot_pos: np.ndarray
    world_from_robot_quat: np.ndarray


def load_g1_reference(
    demo_path: str | pathlib.Path,
    plan_path: str | pathlib.Path,
    control_hz: float,
    *,
    num_directions: int = 512,
    mu: float = 0.1,
    num_edges: int = 8,
    basis_seed: int = 0,
) -> G1Reference:
    """Read a demo, its plan and its Dex3 reference and put them on the control grid (module docstring)."""
    from wbm.demo.format import load_demo, resample_demo
    from wbm.demo.retarget import ref_path
    from wbm.math.interp import resample_linear
    from wbm.demo.retarget import load_dex3_hand_reference
    from wbm.motion.kinematics import reference_from_motion
    from wbm.motion.plan import file_sha256, load_plan, robot_to_world

    demo_path, plan_path = pathlib.Path(demo_path), pathlib.Path(plan_path)
    demo = load_demo(demo_path)
    plan = load_plan(plan_path)
    if plan.demo_sha256 and plan.demo_sha256 != file_sha256(demo_path):
        raise ReferenceError(
            f"{plan_path}: field 'demo_sha256' does not match {demo_path} (the plan was made from another demo "
            f"or another version of it: {plan.demo_path!r}); plan it again (`wbm plan {demo_path}`)"
        )
    m = plan.motion
    if m.num_frames != demo.num_frames or abs(m.fps - demo.fps) > 1e-6:
        raise ReferenceError(
            f"{plan_path}: {m.num_frames} frames at {m.fps} fps, but {demo_path} has {demo.num_frames} at {demo.fps}; "
            f"plan the demo again (`wbm plan {demo_path}`)"
        )
    rpath = ref_path(demo_path, "dex3")
    if not rpath.is_file():
        raise ReferenceError(
            f"{demo_path}: no Dex3 hand reference at {rpath}; retarget it first (`wbm data retarget {demo_path} --robot dex3`)"
        )
    hand, _ = load_dex3_hand_reference(rpath, demo.num_frames)  # (T_demo, 14), HAND_JOINTS order
    root_pos_w, root_quat_w = robot_to_world(m.root_pos, m.root_quat, plan.world_from_robot_pos, plan.world_from_robot_quat)
    motion_w = dataclasses.replace(
        m, root_pos=np.asarray(root_pos_w, np.float64), root_quat=np.asarray(root_quat_w, np.float64), hand_joint_pos=hand
    )
    mref = reference_from_motion(motion_w, REFERENCE_BODIES, fps=None if abs(m.fps - control_hz) < 1e-9 else control_hz)
    d = resample_demo(demo, control_hz)
    T = d.num_frames
    if T < 3:
        raise ReferenceError(f"{demo_path}: {demo.duration:.2f} s gives {T} frames at {control_hz} Hz; expected at least 3")
    if mref.joint_pos.shape[0] != T:
        raise ReferenceError(f"{plan_path}: resampled to {mref.joint_pos.shape[0]} frames, the demo to {T}")
    hand_r = resample_linear(np.asarray(hand, np.float64), demo.fps, control_hz)
    objects = object_reference_fields(
        d, control_hz, num_directions=num_directions, mu=mu, num_edges=num_edges, basis_seed=basis_seed
    )
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return G1Reference(
        demo_path=str(demo_path),
        **objects,
        plan_path=str(plan_path),
        root_pos_w=f32(mref.root_pos_w),
        root_quat_w=f32(mref.root_quat_w),
        joint_pos=f32(mref.joint_pos),
        joint_vel=f32(mref.joint_vel),
        hand_joint_pos=f32(hand_r),
        anchor_pos_w=f32(mref.body_pos_w[:, 0]),
        anchor_quat_w=f32(mref.body_quat_w[:, 0]),
        wrist_pos_w=f32(mref.body_pos_w[:, 1:3]),
        wrist_quat_w=f32(mref.body_quat_w[:, 1:3]),
        world_from_robot_pos=f32(plan.world_from_robot_pos),
        world_from_robot_quat=f32(plan.world_from_robot_quat),
    )
