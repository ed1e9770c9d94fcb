"""`wbm plan DEMO --planner ik` and `wbm data motions` end to end on small inputs."""

import math
import pathlib

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.cli import main
from wbm import math as rot
from wbm.motion.plan import load_plan
from wbm.math import min_jerk

SHIPPED_INPAINT = pathlib.Path(__file__).resolve().parents[2] / "data" / "checkpoints" / "inpaint"


def _write_demo(path, num_frames=40):
    from wbm.demo.format import Demo, save_demo
    from wbm.geometry.spec import ObjectSpec, PartSpec

    rest = np.array([[0.2, 0.2, 0.9], [0.2, -0.2, 0.9]])
    grasp = np.array([[0.42, 0.16, 0.85], [0.42, -0.16, 0.85]])
    s = min_jerk(np.arange(num_frames) / (num_frames - 10))
    wrist_pos = rest[None] + s[:, None, None] * (grasp - rest)[None]
    q = np.stack([rot.quat_from_rotvec(np.array([-math.pi / 2, 0, 0])), rot.quat_from_rotvec(np.array([math.pi / 2, 0, 0]))])
    cup = ObjectSpec("cup", (PartSpec("cup", "cylinder", (0.04, 0.05), 0.2),))
    K, C = 1, 2
    normal = np.zeros((num_frames, 2, K, C, 3))
    normal[..., 2] = -1.0
    demo = Demo(
        fps=30.0,
        wrist_pos=wrist_pos,
        wrist_quat=np.tile(q, (num_frames, 1, 1)),
        keypoints=np.repeat(wrist_pos[:, :, None], 21, axis=2) + 0.01 * np.arange(21)[None, None, :, None],
        object_pos=np.tile([[[0.5, 0.0, 0.85]]], (num_frames, 1, 1)),
        object_quat=np.tile([[[1.0, 0.0, 0.0, 0.0]]], (num_frames, 1, 1)),
        objects=(cup,),
        contact_pos=np.zeros((num_frames, 2, K, C, 3)),
        contact_normal=normal,
        contact_mask=np.arange(num_frames)[:, None, None, None] >= np.full((1, 2, K, C), num_frames - 10),
        source="test",
        dataset="tiny",
        license="CC0",
    )
    save_demo(demo, path)
    return demo


def _write_dex3_ref(path, demo, closure):
    from wbm.demo.retarget import HandRef, save_hand_ref

    T = demo.num_frames
    joint_pos = np.zeros((T, 2, 7))
    joint_pos[:, 0, 6] = -closure  # left index_1 (closes toward -)
    joint_pos[:, 1, 6] = closure
    tips = np.zeros((T, 2, 3, 3))
    ref = HandRef(
        robot="dex3",
        fps=demo.fps,
        joint_names=(c.HAND_JOINTS_LEFT, c.HAND_JOINTS_RIGHT),
        wrist_pos=demo.wrist_pos + np.array([0.01, 0.0, 0.0]),
        wrist_quat=rot.quat_mul(demo.wrist_quat, np.array([[math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0], [math.cos(math.pi / 4), -math.sin(math.pi / 4), 0, 0]])),
        joint_pos=joint_pos,
        fingertip_pos=tips,
        fingertip_target=tips,
        wrist_target_pos=demo.wrist_pos,
        wrist_target_quat=demo.wrist_quat,
        iterations=np.ones((T, 2), np.int32),
        wrist_push=np.zeros((T, 2, 3)),
        scale=1.0,
        canon_in_base=np.tile(np.eye(3), (2, 1, 1)),
        demo=str(path),
    )
    save_hand_ref(ref, path.with_name(f"{path.stem}.dex3_ref.npz"))


def test_wbm_plan_with_and_without_a_dex3_reference(tmp_path, monkeypatch):
    demo_path = tmp_path / "cup.npz"
    demo = _write_demo(demo_path)
    monkeypatch.chdir(tmp_path)
    main(["plan", str(demo_path), "--planner", "ik"])
    default_out = tmp_path / "runs" / "plans" / "cup.plan.npz"  # default outputs go under runs/
    plan = load_plan(default_out)
    assert default_out.stat().st_mode & 0o777 == 0o666 & ~_umask()  # not mkstemp's 0600
    assert plan.hand_reference == "open" and plan.planner == "ik"
    assert not plan.unreachable.any() and plan.wrist_pos_err.max() < 0.01
    assert plan.demo_path == str(demo_path) and plan.motion.num_frames == demo.num_frames

    _write_dex3_ref(demo_path, demo, closure=0.7)
    main(["plan", str(demo_path), "--planner", "ik", "--out", str(tmp_path / "with_ref.npz"), "--iterations", "3"])
    plan = load_plan(tmp_path / "with_ref.npz")
    assert plan.hand_reference == "dex3_ref" and plan.planner_settings["iterations"] == 3
    k_left = c.HAND_JOINTS.index("left_hand_index_1_joint")
    k_right = c.HAND_JOINTS.index("right_hand_index_1_joint")
    np.testing.assert_allclose(plan.motion.hand_joint_pos[:, k_left], -0.7, atol=1e-6)
    np.testing.assert_allclose(plan.motion.hand_joint_pos[:, k_right], 0.7, atol=1e-6)
    # The retargeted wrists (1 cm ahead of the human's) are the ones tracked.
    from wbm.motion.plan import world_to_robot

    p_r, _ = world_to_robot(demo.wrist_pos + np.array([0.01, 0, 0]), demo.wrist_quat, plan.world_from_robot_pos, plan.world_from_robot_quat)
    np.testing.assert_allclose(plan.target_pos, p_r, atol=1e-6)


def test_wbm_plan_strict_refuses_unreachable_demos(tmp_path, monkeypatch):
    demo_path = tmp_path / "far.npz"
    _write_demo(demo_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit):
        main(["plan", str(demo_path), "--standoff", "1.5", "--strict", "--checkpoint", str(SHIPPED_INPAINT)])  # objects 1.5 m away
    assert not (tmp_path / "far.plan.npz").exists() and not (tmp_path / "runs").exists()


def test_wbm_data_motions(tmp_path):
    main(["data", "motions", "--out", str(tmp_path / "lib"), "--num-clips", "1", "--num-table-clips", "1", "--num-coverage-clips", "1", "--seed", "4", "--workers", "1"])
    assert (tmp_path / "lib" / "index.json").is_file()
    assert (tmp_path / "lib" / "0000_reach.npz").is_file()
    assert (tmp_path / "lib" / "0001_table_lift.npz").is_file()  # table-top clips are numbered on
    assert (tmp_path / "lib" / "0002_arms_spread.npz").is_file()  # then the coverage clips


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask
