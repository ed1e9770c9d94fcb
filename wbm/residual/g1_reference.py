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
  joints, the finger reference;
* optionally a **tracker command** (`G1ResidualConfig.tracker_command`): a
  plan-format file of the same plan, same frames and root, whose body joints
  the frozen tracker is fed instead of the plan's (`wbm.residual.shaping`
  writes one). Its anchor pose is the forward kinematics of its joints on the
  plan's root, which is what the tracker observes of it.

Everything is resampled to `control_hz` (linear / slerp; the plan's motion
through `wbm.motion.kinematics.reference_from_motion`, which also gives the
joint velocities and the anchor and wrist poses by forward kinematics).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.demo.format import load_demo, resample_demo
from wbm.demo.retarget import load_dex3_hand_reference, ref_path
from wbm.math.interp import resample_linear
from wbm.motion.format import Motion
from wbm.motion.kinematics import g1_mj_model, reference_from_motion
from wbm.motion.plan import file_sha256, load_plan, robot_to_world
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
      command_path: the tracker command file, or None (the tracker is fed the plan).
      command_joint_pos: `(T, 29)` the body joints the tracker is fed, or None (the plan's `joint_pos`).
      command_anchor_pos_w, command_anchor_quat_w: `(T, 3)`, `(T, 4)` their anchor on the plan's root, or None.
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
    command_path: str | None = None
    command_joint_pos: np.ndarray | None = None
    command_anchor_pos_w: np.ndarray | None = None
    command_anchor_quat_w: np.ndarray | None = None

    def tracker_command(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the tracker is fed: body joints `(T, 29)`, anchor position `(T, 3)` and orientation `(T, 4)`
        (the command's, or the plan's when there is none)."""
        if self.command_joint_pos is None:
            return self.joint_pos, self.anchor_pos_w, self.anchor_quat_w
        return self.command_joint_pos, self.command_anchor_pos_w, self.command_anchor_quat_w


ROOT_POS_TOL = 1e-4  # m: a command's pelvis vs the plan's (both stored as float32)
ROOT_QUAT_TOL = 1e-5  # 1 - |<q_command, q_plan>|
JOINT_RANGE_TOL = 0.02  # rad a command joint may pass its range by (the plans' own IK leaves ~1e-3)


def check_tracker_command(command, plan, command_path, plan_path) -> None:
    """Raise `ReferenceError` (naming the command file, the field and the expectation) unless `command` (a
    `wbm.motion.plan.Plan`) is a tracker command of `plan`: the same frames, rate, robot frame, pelvis and demo,
    body joints inside the G1's ranges, and, when its meta names the plan's hash (`tracker_command.plan_sha256`,
    written by `wbm.residual.shaping`), made from this very plan file."""
    where = str(command_path)
    m, p = command.motion, plan.motion
    if m.num_frames != p.num_frames or abs(m.fps - p.fps) > 1e-9:
        raise ReferenceError(
            f"{where}: {m.num_frames} frames at {m.fps:g} fps, expected the plan's {p.num_frames} at {p.fps:g} ({plan_path})"
        )
    for field in ("world_from_robot_pos", "world_from_robot_quat"):
        if not np.allclose(getattr(command, field), getattr(plan, field), atol=1e-6):
            raise ReferenceError(f"{where}: {field} {np.round(getattr(command, field), 4).tolist()} differs from the plan's "
                                 f"{np.round(getattr(plan, field), 4).tolist()} ({plan_path}); expected the plan's robot frame")
    dp = np.linalg.norm(m.root_pos - p.root_pos, axis=-1)
    if dp.max() > ROOT_POS_TOL:
        f = int(np.argmax(dp))
        raise ReferenceError(f"{where}: root_pos is {1e3 * dp[f]:.1f} mm from the plan's at frame {f}; expected the plan's "
                             f"pelvis (a tracker command changes the body joints only)")
    dq = 1.0 - np.abs(np.sum(m.root_quat * p.root_quat, axis=-1))
    if dq.max() > ROOT_QUAT_TOL:
        f = int(np.argmax(dq))
        raise ReferenceError(f"{where}: root_quat differs from the plan's at frame {f}; expected the plan's pelvis "
                             f"(a tracker command changes the body joints only)")
    if command.demo_sha256 and plan.demo_sha256 and command.demo_sha256 != plan.demo_sha256:
        raise ReferenceError(f"{where}: field 'demo_sha256' differs from the plan's ({plan_path}): made for another demo")
    made_from = dict(m.meta).get("tracker_command", {}).get("plan_sha256")
    if made_from and made_from != file_sha256(plan_path):
        raise ReferenceError(f"{where}: meta tracker_command.plan_sha256 does not match {plan_path} (shaped for another "
                             f"version of the plan); shape it again (`python benchmarks/g1_shaping.py --plan {plan_path}`)")
    model = g1_mj_model()
    ranges = np.array([model.joint(j).range for j in c.BODY_JOINTS])  # (29, 2)
    past = np.maximum(ranges[:, 0] - m.joint_pos, 0.0) + np.maximum(m.joint_pos - ranges[:, 1], 0.0)  # (T, 29)
    if past.max() > JOINT_RANGE_TOL:
        f, j = np.unravel_index(int(np.argmax(past)), past.shape)
        raise ReferenceError(f"{where}: joint_pos of {c.BODY_JOINTS[j]} is {m.joint_pos[f, j]:.3f} rad at frame {f}, "
                             f"outside its range [{ranges[j, 0]:.3f}, {ranges[j, 1]:.3f}]")


def load_g1_reference(
    demo_path: str | pathlib.Path,
    plan_path: str | pathlib.Path,
    control_hz: float,
    *,
    num_directions: int = 512,
    mu: float = 0.1,
    num_edges: int = 8,
    basis_seed: int = 0,
    tracker_command: str | pathlib.Path | None = None,
    command=None,
) -> G1Reference:
    """Read a demo, its plan and its Dex3 reference and put them on the control grid (module docstring).

    `tracker_command`: a tracker command file of the plan (checked by `check_tracker_command`); or `command`, one in
    memory (a `wbm.motion.plan.Plan`, e.g. an iteration of `wbm.residual.shaping`)."""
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
    reference = G1Reference(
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
    if tracker_command is not None and command is None:
        from wbm.motion.format import MotionFormatError

        try:
            command = load_plan(tracker_command)
        except MotionFormatError as e:
            raise ReferenceError(f"tracker command: {e}") from None
    return reference if command is None else with_tracker_command(reference, plan, plan_path, command, tracker_command)


def with_tracker_command(reference: G1Reference, plan, plan_path, command, command_path=None) -> G1Reference:
    """`reference` (of `plan`) with the tracker command `command` (a `wbm.motion.plan.Plan`, checked by
    `check_tracker_command`): its body joints on the control grid and their anchor on the plan's pelvis."""
    check_tracker_command(command, plan, command_path or "<tracker command>", plan_path)
    p, m = plan.motion, command.motion
    root_pos_w, root_quat_w = robot_to_world(p.root_pos, p.root_quat, plan.world_from_robot_pos, plan.world_from_robot_quat)
    motion_w = Motion(fps=p.fps, root_pos=np.asarray(root_pos_w, np.float64), root_quat=np.asarray(root_quat_w, np.float64),
                      joint_pos=np.asarray(m.joint_pos, np.float64))
    cmd = reference_from_motion(motion_w, (c.ANCHOR_BODY,), fps=None if abs(p.fps - reference.fps) < 1e-9 else reference.fps)
    if cmd.joint_pos.shape != reference.joint_pos.shape:
        raise ReferenceError(f"{command_path}: resampled to {cmd.joint_pos.shape[0]} frames, the plan to {reference.num_frames}")
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return dataclasses.replace(
        reference,
        command_path=None if command_path is None else str(command_path),
        command_joint_pos=f32(cmd.joint_pos),
        command_anchor_pos_w=f32(cmd.body_pos_w[:, 0]),
        command_anchor_quat_w=f32(cmd.body_quat_w[:, 0]),
    )
