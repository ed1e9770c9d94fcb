"""Small files of every format the viewer shows, written by the format modules' own savers."""

from __future__ import annotations

import math
import pathlib

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.demo.format import Demo, save_demo
from wbm.geometry.spec import ObjectSpec, PartSpec
from wbm.motion.format import Motion, save_motion
from wbm.motion.plan import Plan, save_plan
from wbm.sim.rollout import Rollout, save_rollout

BOX_HALF = (0.05, 0.04, 0.03)
TABLE_HEIGHT = 0.75


def yaw_quat(yaw) -> np.ndarray:
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)


def wave_motion(num_frames: int = 30, fps: float = 30.0) -> Motion:
    """The standing G1 raising its right arm forward and its left arm sideways."""
    u = np.sin(np.pi * np.arange(num_frames) / max(num_frames - 1, 1))
    joints = np.tile([c.STAND_JOINT_POS.get(j, 0.0) for j in c.BODY_JOINTS], (num_frames, 1))
    joints[:, c.BODY_JOINTS.index("right_shoulder_pitch_joint")] = 0.2 - 1.5 * u
    joints[:, c.BODY_JOINTS.index("left_shoulder_roll_joint")] = 0.2 + 1.2 * u
    return Motion(
        fps=fps,
        root_pos=np.tile(c.STAND_ROOT_POS, (num_frames, 1)),
        root_quat=np.tile(c.STAND_ROOT_QUAT, (num_frames, 1)),
        joint_pos=joints,
        meta={"name": "wave"},
    )


def write_motion(path: pathlib.Path, num_frames: int = 30, fps: float = 30.0) -> pathlib.Path:
    return save_motion(path, wave_motion(num_frames, fps))


def box_demo(num_frames: int = 8) -> Demo:
    """A box on a table, lifted and turned about z; the left hand touches its +y face
    (2 slots), the right hand its -y face (1 slot) from frame 2 on."""
    T = num_frames
    box = ObjectSpec("box", (PartSpec("body", "box", BOX_HALF, 0.3, rgba=(0.8, 0.5, 0.2, 1.0)),))
    pos = np.zeros((T, 1, 3))
    pos[:, 0] = [0.5, 0.0, TABLE_HEIGHT + BOX_HALF[2]]
    pos[:, 0, 2] += 0.02 * np.arange(T)
    quat = yaw_quat(0.2 * np.arange(T))[:, None]  # (T, 1, 4)
    C = 2
    mask = np.zeros((T, 2, 1, C), bool)
    mask[2:, 0, 0, :] = True
    mask[2:, 1, 0, 0] = True
    cpos = np.zeros((T, 2, 1, C, 3))
    cnormal = np.zeros((T, 2, 1, C, 3))
    cpos[:, 0, 0, :, 1] = BOX_HALF[1]  # +y face
    cpos[:, 0, 0, 0, 0], cpos[:, 0, 0, 1, 0] = 0.02, -0.02
    cnormal[:, 0, 0, :, 1] = -1.0  # into the box
    cpos[:, 1, 0, :, 1] = -BOX_HALF[1]
    cnormal[:, 1, 0, :, 1] = 1.0
    wrist_pos = np.stack([pos[:, 0] + [0.0, 0.15, 0.05], pos[:, 0] + [0.0, -0.15, 0.05]], axis=1)
    wrist_quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 2, 1))
    fingers = np.linspace(0.0, 0.1, 21)[:, None] * np.array([1.0, 0.0, -0.2])  # (21, 3) a straight hand
    keypoints = wrist_pos[:, :, None, :] + fingers
    return Demo(
        fps=30.0,
        wrist_pos=wrist_pos,
        wrist_quat=wrist_quat,
        keypoints=keypoints,
        object_pos=pos,
        object_quat=quat,
        objects=(box,),
        contact_pos=cpos,
        contact_normal=cnormal,
        contact_mask=mask,
        source="tests/viewer",
        dataset="test",
        license="Apache-2.0",
        metadata={"table_height": TABLE_HEIGHT, "task": "box_test"},
    )


def write_demo(path: pathlib.Path, num_frames: int = 8) -> pathlib.Path:
    save_demo(box_demo(num_frames), path)
    return path


def write_plan(path: pathlib.Path, demo_path: str, num_frames: int = 8, yaw: float = math.pi / 2) -> Plan:
    """A plan of the wave motion, placed in the world at (0.1, -0.2, 0) turned by `yaw`."""
    rng = np.random.default_rng(1)
    motion = wave_motion(num_frames)
    target_quat = np.tile([1.0, 0.0, 0.0, 0.0], (num_frames, 2, 1))
    plan = Plan(
        motion=motion,
        target_pos=rng.normal(size=(num_frames, 2, 3)) * 0.1 + [0.3, 0.0, 1.0],
        target_quat=target_quat,
        target_frames=c.WRIST_BODIES,
        world_from_robot_pos=np.array([0.1, -0.2, 0.0]),
        world_from_robot_quat=yaw_quat(yaw),
        planner="ik",
        planner_settings={"test": True},
        wrist_pos_err=np.abs(rng.normal(size=(num_frames, 2))) * 1e-3,
        wrist_rot_err=np.abs(rng.normal(size=(num_frames, 2))) * 1e-2,
        unreachable=np.arange(num_frames) == 3,
        demo_path=demo_path,
    )
    save_plan(path, plan)
    return plan


def g1_rollout(episodes: int = 2, num_frames: int = 5) -> Rollout:
    """G1 rollouts of the wave motion (episode e lifts its pelvis by 0.01 e m), a box, robot contacts."""
    m = wave_motion(num_frames)
    E, T = episodes, num_frames
    base_pos = np.tile(m.root_pos[None, :, None], (E, 1, 1, 1)) + 0.01 * np.arange(E)[:, None, None, None] * [0, 0, 1]
    base_quat = np.tile(m.root_quat[None, :, None], (E, 1, 1, 1))
    joint_pos = np.tile(m.joint_pos[None], (E, 1, 1))
    box = ObjectSpec("box", (PartSpec("body", "box", BOX_HALF, 0.3),))
    obj_pos = np.tile([0.5, 0.0, TABLE_HEIGHT + BOX_HALF[2]], (E, T, 1, 1))
    obj_quat = np.tile([1.0, 0.0, 0.0, 0.0], (E, T, 1, 1))
    H, K, C = 2, 1, 3
    contact_mask = np.zeros((E, T, H, K, C), bool)
    contact_mask[:, 2:, 0, 0, :2] = True
    contact_pos = np.tile(obj_pos[:, :, None, :, None, :], (1, 1, H, 1, C, 1)) + [0.0, BOX_HALF[1], 0.0]
    contact_normal = np.zeros((E, T, H, K, C, 3))
    contact_normal[..., 1] = -1.0
    rng = np.random.default_rng(2)
    return Rollout(
        robot="g1_dex3",
        simulator="mujoco_c",
        fps=50.0,
        base_names=("pelvis",),
        base_pos=base_pos,
        base_quat=base_quat,
        joint_names=c.BODY_JOINTS,
        joint_pos=joint_pos,
        objects_json=f'[{{"name": "box", "parts": [{{"name": "body", "shape": "box", "size": {list(BOX_HALF)}, "mass": 0.3}}]}}]',
        object_pos=obj_pos,
        object_quat=obj_quat,
        ref_object_pos=obj_pos + [0.0, 0.0, 0.05],
        ref_object_quat=obj_quat,
        ref_base_pos=base_pos,
        ref_base_quat=base_quat,
        ref_joint_pos=joint_pos * 0.5,
        contact_pos_w=contact_pos,
        contact_normal_w=contact_normal,
        contact_mask=contact_mask,
        metrics={"cws_reward": rng.uniform(size=(E, T))},
        summary={"success": 1.0},
        metadata={"table_height": TABLE_HEIGHT},
    )


def sharpa_rollout(episodes: int = 1, num_frames: int = 3) -> Rollout:
    """Two Sharpa hands 0.4 m apart at (0.4, +-0.2, 1.0) m, rolled 34 deg about x, rising 5 cm a frame, fingers open;
    a table below them (hands only: no robot body, no object)."""
    from robots.sharpa import constants as sc

    E, T = episodes, num_frames
    base_pos = np.zeros((E, T, 2, 3))
    base_pos[..., 0, :] = [0.4, 0.2, 1.0]
    base_pos[..., 1, :] = [0.4, -0.2, 1.0]
    base_pos[..., 2] += 0.05 * np.arange(T)[None, :, None]
    base_quat = np.zeros((E, T, 2, 4))
    base_quat[..., :] = [math.cos(0.3), math.sin(0.3), 0.0, 0.0]
    names = sc.JOINT_NAMES["left"] + sc.JOINT_NAMES["right"]
    return Rollout("sharpa_bimanual", "mujoco_c", 20.0, (sc.PALM_BODIES["left"], sc.PALM_BODIES["right"]), base_pos, base_quat,
                   names, np.zeros((E, T, len(names))), metadata={"table_height": TABLE_HEIGHT})


def write_rollout(path: pathlib.Path, rollout: Rollout) -> pathlib.Path:
    save_rollout(rollout, path)
    return path
