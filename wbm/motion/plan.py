"""Plans: G1 whole-body motions planned from a demonstration's wrist trajectories.

`plan.npz` (format `"wbm.plan"`, version 1) holds every `motion.npz` field
(`wbm.motion.format`) plus:

| field | shape | meaning |
|---|---|---|
| `target_pos`, `target_quat` | (T, 2, 3), (T, 2, 4) | the wrist targets it was planned from, robot frame, wxyz |
| `target_frames` | (2,) str | G1 frames that track them (`*_wrist_yaw_link`) |
| `world_from_robot_pos`, `world_from_robot_quat` | (3,), (4,) | pose of the robot frame in the demo's world |
| `planner` | () str | `"ik"` (the inpainting planner will add its name) |
| `planner_settings_json` | () str | the planner's config as JSON |
| `wrist_pos_err`, `wrist_rot_err` | (T, 2) | per-frame tracking error of the targets, m and rad |
| `unreachable` | (T,) bool | frames the planner reported as unreachable |
| `target_known` (optional) | (T, 2) bool | targets that were given (a hand trajectory's untracked frames are not; there the targets hold the planned wrists and the errors are 0); absent = all given |
| `hand_reference` | () str | `"dex3_ref"` (retargeted Dex3 joints and wrists), `"given"` (a hand trajectory's finger joints) or `"open"` |
| `demo_path`, `demo_sha256` | () str | the file it was planned from (a demo, a hand trajectory or a G1 motion) |

Frames. The plan's motion lives in the **robot frame**: the standing G1's pelvis
above the origin, facing +x, z up, floor at z = 0. `robot_frame_from_demo`
places that frame in the demo's world: the robot faces the objects along the
horizontal direction from the first-frame wrist midpoint (a proxy for where the
person stood) to the objects' first-frame centroid, with its pelvis `standoff`
metres before that centroid; heights are unchanged (the demo's floor is z = 0).

Human -> G1 wrist. The demo's wrist frame has x from the wrist to the middle
MCP and the palm facing -z (y toward the thumb on the right hand, away from it
on the left). The G1 `*_wrist_yaw_link` has x along the fingers and the palm
(the side the Dex3 fingers close toward) facing -y on the left hand and +y on the
right. So `q_g1 = q_human * Rx(+90 deg)` (left) and `q_human * Rx(-90 deg)`
(right), and the G1 wrist origin is put at the human wrist (both sit at the
wrist joint). When the demo has a Dex3 retargeting beside it, its wrist poses
(the same `*_wrist_yaw_link` frame, with the same orientation offset, but
scaled to the Dex3 hand size about the palm centre) are tracked instead, so the
fingers' solution and the body plan agree on where the hand is.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import pathlib
from typing import Any

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.fileio import atomic_savez, read_npz_of_format
from wbm.motion.format import (
    MOTION_VERSION,
    Motion,
    MotionFormatError,
    motion_from_npz_arrays,
    validate_motion,
)
from wbm.math import quat_angle_between, quat_conj, quat_mul, quat_rotate, quat_rotate_inv, quat_yaw
from wbm.motion.ik import WholeBodyIK, ik_config as default_ik_config
from wbm.motion.kinematics import body_poses, stand_target_poses

PLAN_FORMAT = "wbm.plan"
PLAN_VERSION = MOTION_VERSION  # one version number for the shared fields
PLANNERS = ("ik",)
DEFAULT_STANDOFF = 0.35  # m from the pelvis to the objects' centroid (G1 arm ~0.4 m from the shoulder)

# Human (demo) wrist frame -> G1 wrist_yaw_link frame, per hand (left, right), wxyz.
HUMAN_TO_G1_WRIST_QUAT = np.array(
    [
        [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0],  # Rx(+90 deg)
        [math.cos(math.pi / 4), -math.sin(math.pi / 4), 0.0, 0.0],  # Rx(-90 deg)
    ]
)


class PlanFormatError(MotionFormatError):
    """A plan file that does not follow the plan format."""


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """A planned G1 motion with what it was planned from.

    Attributes:
        motion: the whole-body motion, robot frame (T frames).
        target_pos: (T, 2, 3) wrist targets, robot frame.
        target_quat: (T, 2, 4) wxyz.
        target_frames: the two G1 frames that track them.
        world_from_robot_pos: (3,) robot frame origin in the demo's world.
        world_from_robot_quat: (4,) its orientation (a yaw), wxyz.
        planner: planner name (`PLANNERS`).
        planner_settings: JSON-serializable planner config.
        wrist_pos_err: (T, 2) m.
        wrist_rot_err: (T, 2) rad.
        unreachable: (T,) bool.
        hand_reference: "dex3_ref", "given" or "open".
        demo_path: the file it was planned from.
        demo_sha256: hex SHA-256 of that file's bytes.
        target_known: (T, 2) bool, the targets that were given; None = all.
    """

    motion: Motion
    target_pos: np.ndarray
    target_quat: np.ndarray
    target_frames: tuple[str, str]
    world_from_robot_pos: np.ndarray
    world_from_robot_quat: np.ndarray
    planner: str
    planner_settings: dict[str, Any]
    wrist_pos_err: np.ndarray
    wrist_rot_err: np.ndarray
    unreachable: np.ndarray
    hand_reference: str = "open"
    demo_path: str = ""
    demo_sha256: str = ""
    target_known: np.ndarray | None = None


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------
# Frames


def human_wrist_to_g1_wrist(wrist_pos: np.ndarray, wrist_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Human wrist poses `(T, 2, 3)`, `(T, 2, 4)` -> G1 `*_wrist_yaw_link` targets (same shapes)."""
    return np.asarray(wrist_pos, dtype=np.float64).copy(), quat_mul(np.asarray(wrist_quat, dtype=np.float64), HUMAN_TO_G1_WRIST_QUAT)


def robot_frame_from_demo(
    wrist_pos_w: np.ndarray, object_pos_w: np.ndarray, standoff: float = DEFAULT_STANDOFF
) -> tuple[np.ndarray, np.ndarray]:
    """World pose of the robot frame (see the module docstring): pos (3,) on the floor, yaw quat (4,).

    Args:
        wrist_pos_w: (T, 2, 3) human wrists, world.
        object_pos_w: (T, K, 3) object parts, world (K may be 0: then the wrists'
            mean position over the demo stands in for the objects).
        standoff: m between the pelvis and the objects' centroid, horizontally.
    """
    wrist_pos_w = np.asarray(wrist_pos_w, dtype=np.float64)
    object_pos_w = np.asarray(object_pos_w, dtype=np.float64)
    target = object_pos_w[0].mean(axis=0) if object_pos_w.shape[1] > 0 else wrist_pos_w.reshape(-1, 3).mean(axis=0)
    start = wrist_pos_w[0].mean(axis=0)
    heading = (target - start)[:2]
    if np.linalg.norm(heading) < 0.05:  # objects right at the hands: no direction to read
        heading = np.array([1.0, 0.0])
    heading = heading / np.linalg.norm(heading)
    yaw = math.atan2(heading[1], heading[0])
    pos = np.array([target[0] - standoff * heading[0], target[1] - standoff * heading[1], 0.0])
    quat = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return pos, quat


def robot_frame_from_motion(motion: Motion, frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """World pose of the robot frame a planner sees for a G1 motion starting at `frame`:
    pos (3,) = the pelvis's ground projection (z = 0), quat (4,) = its heading (yaw only, wxyz)."""
    root = np.asarray(motion.root_pos[frame], dtype=np.float64)
    yaw = float(quat_yaw(np.asarray(motion.root_quat[frame], dtype=np.float64)))
    return np.array([root[0], root[1], 0.0]), np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def motion_to_robot_frame(motion: Motion, robot_pos_w: np.ndarray, robot_quat_w: np.ndarray) -> Motion:
    """`motion` (world) with its root moved into the robot frame at `robot_pos_w`, `robot_quat_w`."""
    pos, quat = world_to_robot(motion.root_pos, motion.root_quat, robot_pos_w, robot_quat_w)
    return dataclasses.replace(motion, root_pos=np.asarray(pos, dtype=np.float64), root_quat=np.asarray(quat, dtype=np.float64))


def world_to_robot(pos_w: np.ndarray, quat_w: np.ndarray, robot_pos_w: np.ndarray, robot_quat_w: np.ndarray):
    """Poses `(..., 3)`, `(..., 4)` in the world -> in the robot frame."""
    return quat_rotate_inv(robot_quat_w, np.asarray(pos_w) - robot_pos_w), quat_mul(quat_conj(robot_quat_w), quat_w)


def robot_to_world(pos_r: np.ndarray, quat_r: np.ndarray, robot_pos_w: np.ndarray, robot_quat_w: np.ndarray):
    """Poses in the robot frame -> in the world."""
    return robot_pos_w + quat_rotate(robot_quat_w, pos_r), quat_mul(robot_quat_w, quat_r)


# ---------------------------------------------------------------------------
# Planning


def plan_from_wrists(
    wrist_pos_w: np.ndarray,
    wrist_quat_w: np.ndarray,
    object_pos_w: np.ndarray,
    fps: float,
    hand_joint_pos: np.ndarray | None = None,
    g1_wrist_w: tuple[np.ndarray, np.ndarray] | None = None,
    planner: str = "ik",
    ik_config=None,
    standoff: float = DEFAULT_STANDOFF,
    demo_path: str = "",
    stepping: bool = False,
    stepping_config=None,
) -> Plan:
    """Plan a G1 motion from human wrist trajectories (a demo's arrays).

    Args:
        wrist_pos_w, wrist_quat_w: (T, 2, 3), (T, 2, 4) human (MANO) wrists, world, wxyz.
        object_pos_w: (T, K, 3) object parts, world (chooses the robot frame).
        fps: frame rate of the demo.
        hand_joint_pos: (T, 14) retargeted Dex3 joints, or None for the open hand.
        g1_wrist_w: optional G1 `*_wrist_yaw_link` poses (T, 2, 3), (T, 2, 4) in the world,
            e.g. the wrists of the Dex3 retargeting (`<demo>.dex3_ref.npz`), so that the
            body plan holds the wrist where the finger solution assumed it; default:
            `human_wrist_to_g1_wrist` of the human wrists.
        planner: one of `PLANNERS`.
        ik_config: `wbm.motion.ik.IKConfig` (default `ik_config()`).
        standoff: see `robot_frame_from_demo`.
        demo_path: recorded in the plan (with its SHA-256 when the file exists).
        stepping: where the plan with planted feet leaves frames unreachable, plan footsteps toward the targets
            (`wbm.motion.stepping.plan_with_stepping`, settings `stepping_config`) and keep that plan; its
            footsteps go to the motion's meta (`footsteps`), why none were taken to `stepping_note` (the hybrid
            planner's gate: `wbm.inpaint.planner`, "Stepping").
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner {planner!r} is not one of {PLANNERS}")
    num_frames = np.asarray(wrist_pos_w).shape[0]
    hand_reference = "dex3_ref"
    if hand_joint_pos is None:
        hand_joint_pos = np.zeros((num_frames, c.NUM_HAND_JOINTS))  # the open Dex3 hand: every joint at 0
        hand_reference = "open"
    robot_pos, robot_quat = robot_frame_from_demo(wrist_pos_w, object_pos_w, standoff)
    if g1_wrist_w is None:
        g1_pos_w, g1_quat_w = human_wrist_to_g1_wrist(wrist_pos_w, wrist_quat_w)
    else:
        g1_pos_w, g1_quat_w = (np.asarray(a, dtype=np.float64) for a in g1_wrist_w)
        if g1_pos_w.shape != (num_frames, 2, 3) or g1_quat_w.shape != (num_frames, 2, 4):
            raise ValueError(f"g1_wrist_w must be ({num_frames}, 2, 3) and ({num_frames}, 2, 4), got {g1_pos_w.shape}, {g1_quat_w.shape}")
    target_pos, target_quat = world_to_robot(g1_pos_w, g1_quat_w, robot_pos, robot_quat)
    cfg = ik_config or default_ik_config()
    if tuple(cfg.target_frames) != c.WRIST_BODIES:
        raise ValueError(f"plan_from_wrists maps human wrists to {c.WRIST_BODIES}; got target_frames {cfg.target_frames}")
    meta = {"demo": demo_path, "standoff": standoff}
    result = solve_ik_plan(target_pos, target_quat, fps, hand_joint_pos, cfg, stepping, stepping_config, meta)
    settings = dict(dataclasses.asdict(cfg), standoff=standoff, stepping=stepping)
    if stepping:
        from wbm.motion.stepping import stepping_config as default_step

        settings["stepping_config"] = dataclasses.asdict(stepping_config or default_step())
    sha = file_sha256(demo_path) if demo_path and os.path.isfile(demo_path) else ""
    return Plan(
        motion=result.motion,
        target_pos=target_pos,
        target_quat=target_quat,
        target_frames=tuple(cfg.target_frames),
        world_from_robot_pos=robot_pos,
        world_from_robot_quat=robot_quat,
        planner=planner,
        planner_settings=settings,
        wrist_pos_err=result.report.pos_err,
        wrist_rot_err=result.report.rot_err,
        unreachable=result.report.unreachable | result.report.qp_failed,
        hand_reference=hand_reference,
        demo_path=demo_path,
        demo_sha256=sha,
    )


def solve_ik_plan(target_pos: np.ndarray, target_quat: np.ndarray, fps: float, hand_joint_pos: np.ndarray, cfg,
                  stepping: bool = False, stepping_config=None, meta: dict | None = None):
    """The placo IK on robot-frame wrist targets `(T, 2, 3)`, `(T, 2, 4)`; where the plan with planted feet leaves
    frames unreachable and `stepping`, the plan with footsteps (`plan_from_wrists`). -> `wbm.motion.ik.IKResult`."""
    solver = WholeBodyIK(cfg)
    result = solver.plan(target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos, meta=meta)
    if stepping and not result.report.ok:
        from wbm.motion.stepping import plan_footsteps, plan_with_stepping, stand_feet, stepping_config as default_step

        step_cfg = stepping_config or default_step()
        from wbm.motion.walking import targets_travel, walk_config

        try:
            walks = targets_travel(np.asarray(target_pos), fps, stand_feet()[0], step_cfg, walk_config())
            steps = True if walks else plan_footsteps(np.asarray(target_pos), fps, stand_feet()[0], step_cfg)
        except ValueError as e:  # the steps do not fit in the clip: the planted plan stays, with its residuals
            steps = None
            result = dataclasses.replace(result, motion=dataclasses.replace(
                result.motion, meta={**result.motion.meta, "stepping_note": f"no footsteps: {e}"}))
        if steps:
            result = plan_with_stepping(solver, target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos,
                                        config=step_cfg, meta=meta).result
    return result


def plan_wrist_targets(
    targets,
    robot_pos_w: np.ndarray,
    robot_quat_w: np.ndarray,
    planner: str = "ik",
    inpaint_planner=None,
    ik_config=None,
    stepping: bool = True,
    source_path: str = "",
    settings: dict[str, Any] | None = None,
) -> Plan:
    """Plan a G1 motion from world-frame wrist targets with some frames unknown (a hand trajectory, a clip's
    wrists); the plan is at the targets' rate.

    Args:
        targets: `wbm.motion.hand_traj.WristTargets` (G1 `*_wrist_yaw_link` poses, world, known mask).
        robot_pos_w, robot_quat_w: (3,), (4,) the robot frame in that world (`robot_frame_from_hand_targets`).
        planner: "inpaint" (then `inpaint_planner`, a `wbm.inpaint.planner.InpaintPlanner` at the targets' fps,
            plans from the known targets alone: its known mask) or "ik" (unknown targets filled by
            `fill_unknown_targets`, a hand never known held at the standing wrist).
        ik_config: `wbm.motion.ik.IKConfig` (default `ik_config()`); its unreachable thresholds judge both planners.
        stepping: plan footsteps where planted feet do not reach (either planner).
        source_path: the file planned from (stored with its SHA-256).
        settings: extra entries of the plan's `planner_settings` (placement, input kind).

    Unknown targets are stored as the planned wrists (error 0) and `target_known` marks them.
    """
    from wbm.motion.hand_traj import fill_unknown_targets  # inside: wbm.motion.hand_traj imports this module

    cfg = ik_config or default_ik_config()
    known = np.asarray(targets.known, dtype=bool)
    F = known.shape[0]
    pos_r, quat_r = world_to_robot(np.nan_to_num(targets.pos), np.where(known[..., None], targets.quat, [1.0, 0, 0, 0]),
                                   robot_pos_w, robot_quat_w)
    pos_r, quat_r = np.asarray(pos_r, dtype=np.float64), np.asarray(quat_r, dtype=np.float64)
    hand_reference = "given" if targets.hand_joint_pos is not None else "open"
    hand = targets.hand_joint_pos if targets.hand_joint_pos is not None else np.zeros((F, c.NUM_HAND_JOINTS))
    meta = {"source": source_path, "time_start": float(targets.time_start)}
    run_settings: dict[str, Any] = dict(settings or {})
    qp_failed = np.zeros(F, dtype=bool)
    if planner == "inpaint":
        if inpaint_planner is None:
            raise ValueError("plan_wrist_targets: planner 'inpaint' needs inpaint_planner")
        if abs(float(inpaint_planner.fps) - float(targets.fps)) > 1e-6:
            raise ValueError(f"plan_wrist_targets: targets at {targets.fps:g} fps, the inpainting planner plans at {inpaint_planner.fps:g}")
        motion = inpaint_planner.plan_batch(pos_r[None], quat_r[None], known[None], hand[None], meta=meta)[0]
        run_settings.update(dataclasses.asdict(inpaint_planner.config), checkpoint=str(inpaint_planner.checkpoint))
    elif planner == "ik":
        rest_pos, rest_quat = stand_target_poses(cfg.target_frames)
        fill_pos, fill_quat = fill_unknown_targets(pos_r, quat_r, known, rest_pos, rest_quat)
        result = solve_ik_plan(fill_pos, fill_quat, targets.fps, hand, cfg, stepping, None, meta)
        motion, qp_failed = result.motion, np.asarray(result.report.qp_failed, dtype=bool)
        run_settings.update(dataclasses.asdict(cfg))
    else:
        raise ValueError(f"plan_wrist_targets: planner {planner!r}, expected 'inpaint' or 'ik'")
    run_settings["stepping"] = stepping
    achieved_pos, achieved_quat = body_poses(motion, c.WRIST_BODIES)
    target_pos = np.where(known[..., None], pos_r, achieved_pos)
    target_quat = np.where(known[..., None], quat_r, achieved_quat)
    pos_err = np.where(known, np.linalg.norm(achieved_pos - target_pos, axis=-1), 0.0)
    rot_err = np.where(known, np.asarray(quat_angle_between(achieved_quat, target_quat)), 0.0)
    unreachable = ((pos_err > cfg.unreachable_pos_m) | (rot_err > cfg.unreachable_rot_rad)).any(1) | qp_failed
    sha = file_sha256(source_path) if source_path and os.path.isfile(source_path) else ""
    return Plan(
        motion=motion,
        target_pos=target_pos,
        target_quat=target_quat,
        target_frames=tuple(c.WRIST_BODIES),
        world_from_robot_pos=np.asarray(robot_pos_w, dtype=np.float64),
        world_from_robot_quat=np.asarray(robot_quat_w, dtype=np.float64),
        planner=planner,
        planner_settings=run_settings,
        wrist_pos_err=pos_err,
        wrist_rot_err=rot_err,
        unreachable=unreachable,
        hand_reference=hand_reference,
        demo_path=source_path,
        demo_sha256=sha,
        target_known=None if known.all() else known,
    )


# ---------------------------------------------------------------------------
# File


def save_plan(path: str | os.PathLike, plan: Plan) -> pathlib.Path:
    """Validate and write `plan` atomically."""
    path = pathlib.Path(path)
    where = str(path)
    validate_motion(plan.motion, where)
    num_frames = plan.motion.num_frames
    for field, shape in (
        ("target_pos", (num_frames, 2, 3)),
        ("target_quat", (num_frames, 2, 4)),
        ("wrist_pos_err", (num_frames, 2)),
        ("wrist_rot_err", (num_frames, 2)),
        ("unreachable", (num_frames,)),
        ("world_from_robot_pos", (3,)),
        ("world_from_robot_quat", (4,)),
        ("target_known", (num_frames, 2)),
    ):
        if getattr(plan, field) is None:
            continue
        arr = np.asarray(getattr(plan, field))
        if arr.shape != shape:
            raise PlanFormatError(f"{where}: {field} has shape {arr.shape}, expected {shape}")
    m = plan.motion
    arrays = {
        "format": np.asarray(PLAN_FORMAT),
        "version": np.asarray(PLAN_VERSION, dtype=np.int64),
        "fps": np.asarray(float(m.fps)),
        "root_pos": np.asarray(m.root_pos, dtype=np.float32),
        "root_quat": np.asarray(m.root_quat, dtype=np.float32),
        "joint_pos": np.asarray(m.joint_pos, dtype=np.float32),
        "joint_names": np.asarray(m.joint_names),
        "meta_json": np.asarray(json.dumps(dict(m.meta), sort_keys=True)),
        "target_pos": np.asarray(plan.target_pos, dtype=np.float32),
        "target_quat": np.asarray(plan.target_quat, dtype=np.float32),
        "target_frames": np.asarray(plan.target_frames),
        "world_from_robot_pos": np.asarray(plan.world_from_robot_pos, dtype=np.float64),
        "world_from_robot_quat": np.asarray(plan.world_from_robot_quat, dtype=np.float64),
        "planner": np.asarray(plan.planner),
        "planner_settings_json": np.asarray(json.dumps(plan.planner_settings, sort_keys=True)),
        "wrist_pos_err": np.asarray(plan.wrist_pos_err, dtype=np.float32),
        "wrist_rot_err": np.asarray(plan.wrist_rot_err, dtype=np.float32),
        "unreachable": np.asarray(plan.unreachable, dtype=bool),
        "hand_reference": np.asarray(plan.hand_reference),
        "demo_path": np.asarray(plan.demo_path),
        "demo_sha256": np.asarray(plan.demo_sha256),
    }
    if m.hand_joint_pos is not None:
        arrays["hand_joint_pos"] = np.asarray(m.hand_joint_pos, dtype=np.float32)
        arrays["hand_joint_names"] = np.asarray(m.hand_joint_names)
    if plan.target_known is not None:
        arrays["target_known"] = np.asarray(plan.target_known, dtype=bool)
    atomic_savez(path, arrays, compressed=False)
    return path


def load_plan(path: str | os.PathLike) -> Plan:
    """Read and validate a `plan.npz`.

    Raises:
        PlanFormatError / MotionFormatError: naming the file, the field and the expectation.
    """
    path = pathlib.Path(path)
    where = str(path)
    data = read_npz_of_format(path, PLAN_FORMAT, PlanFormatError)
    motion = motion_from_npz_arrays(data, where)
    num_frames = motion.num_frames
    required = {
        "target_pos": (num_frames, 2, 3),
        "target_quat": (num_frames, 2, 4),
        "target_frames": (2,),
        "world_from_robot_pos": (3,),
        "world_from_robot_quat": (4,),
        "wrist_pos_err": (num_frames, 2),
        "wrist_rot_err": (num_frames, 2),
        "unreachable": (num_frames,),
    }
    for key, shape in required.items():
        if key not in data:
            raise PlanFormatError(f"{where}: {key} is missing, expected shape {shape}")
        if data[key].shape != shape:
            raise PlanFormatError(f"{where}: {key} has shape {data[key].shape}, expected {shape}")
    for key in ("planner", "planner_settings_json", "hand_reference", "demo_path", "demo_sha256"):
        if key not in data or data[key].shape != () or data[key].dtype.kind != "U":
            raise PlanFormatError(f"{where}: {key} is missing or not a string scalar")
    target_known = None
    if "target_known" in data:
        if data["target_known"].shape != (num_frames, 2) or data["target_known"].dtype != bool:
            raise PlanFormatError(f"{where}: target_known has shape {data['target_known'].shape} and dtype "
                                  f"{data['target_known'].dtype}, expected ({num_frames}, 2) bool")
        target_known = data["target_known"]
    try:
        settings = json.loads(str(data["planner_settings_json"]))
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{where}: planner_settings_json does not parse ({exc})") from None
    return Plan(
        motion=motion,
        target_pos=data["target_pos"].astype(np.float64),
        target_quat=data["target_quat"].astype(np.float64),
        target_frames=tuple(str(s) for s in data["target_frames"]),
        world_from_robot_pos=data["world_from_robot_pos"].astype(np.float64),
        world_from_robot_quat=data["world_from_robot_quat"].astype(np.float64),
        planner=str(data["planner"]),
        planner_settings=settings,
        wrist_pos_err=data["wrist_pos_err"].astype(np.float64),
        wrist_rot_err=data["wrist_rot_err"].astype(np.float64),
        unreachable=data["unreachable"].astype(bool),
        hand_reference=str(data["hand_reference"]),
        demo_path=str(data["demo_path"]),
        demo_sha256=str(data["demo_sha256"]),
        target_known=target_known,
    )
