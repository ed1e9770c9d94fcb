"""Hand-trajectory files (`wbm.motion.hand_traj`): CSV and npz read back what was written, irregular times
resample exactly where the motion is linear, untracked samples become unknown frames, the robot is placed
from the hands, and every bad input is one message naming the file, the column and the expectation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.math import quat_angle_between, quat_mul
from wbm.motion.hand_traj import (
    HandTrajFormatError,
    HandTrajectory,
    dex3_joint_ranges,
    fill_unknown_targets,
    load_hand_traj,
    plan_input_kind,
    resample_hand_trajectory,
    robot_frame_at,
    robot_frame_from_hand_targets,
    save_hand_traj_csv,
    save_hand_traj_npz,
    standing_wrist_standoff,
    targets_to_plan,
)
from wbm.motion.plan import HUMAN_TO_G1_WRIST_QUAT


def yaw_quat(yaw):
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)


def linear_traj(time, hand=True) -> HandTrajectory:
    """Wrists moving linearly in time (0.2 m/s along x) and turning at 0.5 rad/s about z: linear and slerp
    interpolation reproduce them exactly at any time."""
    time = np.asarray(time, dtype=np.float64)
    pos = np.zeros((len(time), 2, 3))
    pos[:, 0] = [0.3, 0.2, 0.9]
    pos[:, 1] = [0.3, -0.2, 0.9]
    pos[..., 0] += 0.2 * time[:, None]
    quat = np.repeat(yaw_quat(0.5 * time)[:, None], 2, 1)
    lo, hi = dex3_joint_ranges()
    joints = np.tile(0.3 * lo + 0.7 * hi, (len(time), 1))
    return HandTrajectory(time, pos, quat, joints if hand else None)


def csv_text(header, rows, comments=()):
    return "".join(f"# {line}\n" for line in comments) + ",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows)


LEFT = ["left_wrist_x", "left_wrist_y", "left_wrist_z", "left_wrist_qw", "left_wrist_qx", "left_wrist_qy", "left_wrist_qz"]
RIGHT = [n.replace("left", "right") for n in LEFT]


def good_rows(n=12, fps=30.0):
    return [[k / fps, 0.3, 0.2, 0.9, 1, 0, 0, 0, 0.3, -0.2, 0.9, 1, 0, 0, 0] for k in range(n)]


def test_csv_and_npz_read_back_what_was_written_both_hands_and_fingers(tmp_path):
    traj = linear_traj(np.arange(40) / 30.0)
    for path, save in ((tmp_path / "t.csv", save_hand_traj_csv), (tmp_path / "t.npz", save_hand_traj_npz)):
        save(path, traj)
        back = load_hand_traj(path)
        np.testing.assert_allclose(back.time, traj.time, atol=5e-7)
        np.testing.assert_allclose(back.wrist_pos, traj.wrist_pos, atol=5e-7)
        np.testing.assert_allclose(back.wrist_quat, traj.wrist_quat, atol=2e-6)
        np.testing.assert_allclose(back.hand_joint_pos, traj.hand_joint_pos, atol=5e-7)
        assert back.known.all() and back.wrist_frame == "g1"
        assert plan_input_kind(path) == "hand_traj"


def test_one_hand_and_untracked_rows_are_unknown_frames(tmp_path):
    rows = good_rows(31)
    for r in rows[10:15]:
        r[8:15] = [""] * 7  # right hand lost on samples 10-14
    path = tmp_path / "gap.csv"
    path.write_text(csv_text(["time"] + LEFT + RIGHT, rows))
    traj = load_hand_traj(path)
    assert traj.known[:, 0].all() and not traj.known[10:15, 1].any() and traj.known[:10, 1].all()
    targets = resample_hand_trajectory(traj, 30.0)
    # on the same grid: exactly the untracked samples are unknown
    np.testing.assert_array_equal(targets.known, traj.known)
    assert np.isnan(targets.pos[10:15, 1]).all() and np.isfinite(targets.pos[targets.known[:, 1], 1]).all()
    # at 60 fps the grid points between a tracked and an untracked sample are unknown too
    t60 = resample_hand_trajectory(traj, 60.0)
    assert t60.num_frames == 61 and not t60.known[19:30, 1].any() and t60.known[18, 1] and t60.known[30, 1]

    left_only = tmp_path / "left.csv"
    left_only.write_text(csv_text(["time"] + LEFT, [r[:8] for r in good_rows(12)]))
    traj = load_hand_traj(left_only)
    assert traj.known[:, 0].all() and not traj.known[:, 1].any() and traj.hand_joint_pos is None


def test_irregular_times_resample_exactly_where_the_motion_is_linear():
    rng = np.random.default_rng(0)
    time = np.sort(np.r_[0.0, rng.uniform(0.0, 2.0, 23), 2.0])
    time = np.unique(time)
    traj = linear_traj(time)
    targets = resample_hand_trajectory(traj, 30.0)
    assert targets.num_frames == 61 and targets.known.all() and targets.time_start == 0.0
    t = np.arange(61) / 30.0
    ref = linear_traj(t)
    np.testing.assert_allclose(targets.pos, ref.wrist_pos, atol=1e-9)
    assert np.asarray(quat_angle_between(targets.quat, ref.wrist_quat)).max() < 1e-6
    # finger joints are linear in time too (constant here) and carried
    np.testing.assert_allclose(targets.hand_joint_pos, ref.hand_joint_pos, atol=1e-9)
    # a start time other than 0 shifts the grid, not the content
    shifted = resample_hand_trajectory(HandTrajectory(time + 5.0, traj.wrist_pos, traj.wrist_quat), 30.0)
    assert shifted.time_start == 5.0 and np.allclose(shifted.pos, targets.pos, atol=1e-9)


def test_mano_wrists_turn_into_the_g1_frame(tmp_path):
    traj = linear_traj(np.arange(20) / 30.0, hand=False)
    path = tmp_path / "mano.csv"
    save_hand_traj_csv(path, HandTrajectory(traj.time, traj.wrist_pos, traj.wrist_quat, None, "mano"))
    assert path.read_text().splitlines()[1] == "# wrist_frame: mano"
    back = load_hand_traj(path)
    assert back.wrist_frame == "mano"
    targets = resample_hand_trajectory(back, 30.0)
    expected = quat_mul(traj.wrist_quat, HUMAN_TO_G1_WRIST_QUAT)
    assert np.asarray(quat_angle_between(targets.quat, expected)).max() < 1e-5
    np.testing.assert_allclose(targets.pos, traj.wrist_pos, atol=1e-6)


def test_the_robot_is_placed_behind_the_first_wrists_facing_away_from_the_body():
    # the standing G1's wrists, turned by yaw 2.0 and moved: the placement recovers that frame
    from wbm.motion.kinematics import stand_target_poses

    p_r, q_r = stand_target_poses()
    yaw, origin = 2.0, np.array([1.5, -0.7, 0.0])
    q_frame = yaw_quat(yaw)
    from wbm.math import quat_rotate

    pos_w = origin + np.asarray(quat_rotate(q_frame, p_r))
    quat_w = np.asarray(quat_mul(np.broadcast_to(q_frame, (2, 4)), q_r))
    traj = HandTrajectory(np.arange(10) / 30.0, np.repeat(pos_w[None], 10, 0), np.repeat(quat_w[None], 10, 0))
    targets = resample_hand_trajectory(traj, 30.0)
    rp, rq = robot_frame_from_hand_targets(targets)
    np.testing.assert_allclose(rp, origin, atol=1e-5)  # the standing wrists sit 5 um off the pelvis's midline
    assert abs(float(quat_angle_between(rq, q_frame))) < 1e-6
    assert standing_wrist_standoff() == pytest.approx(0.0973, abs=5e-4)  # measured on every library clip's first frame
    # one hand: facing from its fingers (x axis); explicit standoff
    one = HandTrajectory(traj.time, np.where(np.arange(2)[None, :, None] == 0, traj.wrist_pos, np.nan),
                         np.where(np.arange(2)[None, :, None] == 0, traj.wrist_quat, np.nan))
    rp1, rq1 = robot_frame_from_hand_targets(resample_hand_trajectory(one, 30.0), standoff=0.3)
    fingers = np.asarray(quat_rotate(quat_w[0], np.array([1.0, 0, 0])))[:2]
    assert abs(math.atan2(fingers[1], fingers[0]) - 2 * math.atan2(rq1[3], rq1[0])) < 1e-6
    np.testing.assert_allclose(np.linalg.norm(pos_w[0, :2] - rp1[:2]), 0.3, atol=1e-9)
    # explicit frame
    rp2, rq2 = robot_frame_at(0.5, 0.25, math.pi / 2)
    np.testing.assert_allclose(rp2, [0.5, 0.25, 0.0])
    np.testing.assert_allclose(rq2, yaw_quat(math.pi / 2), atol=1e-12)


def test_targets_to_plan_places_a_csv_as_asked(tmp_path):
    path = tmp_path / "t.csv"
    save_hand_traj_csv(path, linear_traj(np.arange(30) / 30.0, hand=False))
    targets, rp, rq, settings = targets_to_plan(path, "hand_traj", robot_frame=(1.0, 2.0, 0.5))
    np.testing.assert_allclose(rp, [1.0, 2.0, 0.0])
    assert settings["placement"] == {"robot_frame": [1.0, 2.0, 0.5]} and settings["input"] == "hand_traj"
    base, _, _, settings = targets_to_plan(path, "hand_traj", standoff=0.25)
    assert settings["placement"] == {"standoff": 0.25}
    # --scale: about the floor under the first wrists' midpoint (0.3, 0, 0); --wrist-frame overrides the file's
    small, _, _, settings = targets_to_plan(path, "hand_traj", scale=0.5, wrist_frame="mano")
    anchor = np.array([0.3, 0.0, 0.0])
    np.testing.assert_allclose(small.pos, anchor + 0.5 * (base.pos - anchor), atol=1e-9)
    assert settings["scale"] == 0.5 and settings["wrist_frame"] == "mano"
    assert np.asarray(quat_angle_between(small.quat, quat_mul(base.quat, HUMAN_TO_G1_WRIST_QUAT))).max() < 1e-6


def test_fill_unknown_targets_interpolates_holds_and_rests():
    pos = np.zeros((6, 2, 3))
    pos[:, 0, 0] = np.arange(6)
    quat = np.tile(np.array([1.0, 0, 0, 0]), (6, 2, 1))
    known = np.ones((6, 2), bool)
    known[[0, 2, 3, 5], 0] = False  # left: known on 1 and 4
    known[:, 1] = False  # right: never
    rest_p, rest_q = np.array([[0, 0, 0], [9.0, 9, 9]]), np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    p, q = fill_unknown_targets(np.where(known[..., None], pos, 0.0), quat, known, rest_p, rest_q)
    np.testing.assert_allclose(p[:, 0, 0], [1, 1, 2, 3, 4, 4])
    np.testing.assert_allclose(p[:, 1], np.tile([9.0, 9, 9], (6, 1)))
    np.testing.assert_allclose(q[:, 1], np.tile([0, 1.0, 0, 0], (6, 1)))


# ---------------------------------------------------------------------------
# Bad input: one message naming the file, the column and the expectation


def _bad(tmp_path, header, rows, comments=()):
    path = tmp_path / "bad.csv"
    path.write_text(csv_text(header, rows, comments))
    return path


BAD_CSV = {
    "unknown column": (lambda: (["time"] + LEFT + ["left_wrist_w"], [r[:8] + [0] for r in good_rows()]),
                       r"unknown column 'left_wrist_w'.*expected time, left_wrist_/right_wrist_"),
    "missing column": (lambda: (["time"] + LEFT[:6], [r[:7] for r in good_rows()]),
                       r"left_wrist_qz missing; the left wrist has .*expected all 7 together"),
    "no time": (lambda: (LEFT + RIGHT, [r[1:] for r in good_rows()]), r"column 'time' is missing .*expected time in s"),
    "duplicate": (lambda: (["time"] + LEFT + ["left_wrist_x"], [r[:8] + [0.3] for r in good_rows()]),
                  r"column 'left_wrist_x' appears 2 times"),
    "finger group": (lambda: (["time"] + LEFT + ["left_hand_thumb_0_joint"], [r[:8] + [0.0] for r in good_rows()]),
                     r"left_hand_thumb_1_joint, .* missing; the left fingers .*expected all 7 together"),
    "time backwards": (lambda: (["time"] + LEFT, [[0.1 if k == 5 else r[0]] + r[1:8] for k, r in enumerate(good_rows())]),
                       r"time goes from 0.1333.* to 0.1 s at line 7, expected strictly increasing"),
    "repeated time": (lambda: (["time"] + LEFT, [r[:8] for r in good_rows()[:3]] + [r[:8] for r in good_rows()[2:12]]),
                      r"time goes from 0.0666667 to 0.0666667 s at line 5"),
    "non-unit quaternion": (lambda: (["time"] + LEFT, [r[:4] + [0.7, 0, 0, 0] for r in good_rows()]),
                            r"left_wrist_qw, left_wrist_qx, left_wrist_qy, left_wrist_qz on line 2 has norm 0.7, expected a unit quaternion wxyz"),
    "millimetres": (lambda: (["time"] + RIGHT, [[r[0], 300, -200, 900] + r[11:15] for r in good_rows()]),
                    r"right_wrist_z is 900 on line 2, which looks like millimetres or centimetres; expected metres"),
    "too few rows": (lambda: (["time"] + LEFT, [r[:8] for r in good_rows(1)]), r"time has 1 data rows, expected at least 2"),
    "too short": (lambda: (["time"] + LEFT, [r[:8] for r in good_rows(3)]),
                  r"time spans 0.0667 s \(3 frames at 30 fps\), expected at least 0.233 s \(8 frames\)"),
    "not a number": (lambda: (["time"] + LEFT, [r[:7] + ["one"] for r in good_rows()]),
                     r"left_wrist_qz is 'one' on line 2, expected a number"),
    "half a pose": (lambda: (["time"] + LEFT, [r[:4] + ([""] * 4 if k == 4 else r[4:8]) for k, r in enumerate(good_rows())]),
                    r"left_wrist_qw, left_wrist_qx, left_wrist_qy, left_wrist_qz is NaN on line 6 but the left wrist's other values are not"),
    "no hand tracked": (lambda: (["time"] + LEFT, [[r[0]] + [""] * 7 for r in good_rows()]), r"none of the data rows tracks either hand"),
    "finger out of range": (lambda: (["time"] + LEFT + list(c.HAND_JOINTS_LEFT), [r[:8] + [3.0] * 7 for r in good_rows()]),
                            r"left_hand_thumb_0_joint is 3 rad on line 2, expected the Dex3 joint range"),
    "short row": (lambda: (["time"] + LEFT, [r[:8] for r in good_rows()[:-1]] + [good_rows()[-1][:5]]),
                  r"line 13 has 5 cells, expected 8"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_each_bad_csv_is_one_message_naming_file_column_and_expectation(tmp_path, case):
    make, pattern = BAD_CSV[case]
    header, rows = make()
    path = _bad(tmp_path, header, rows)
    with pytest.raises(HandTrajFormatError, match=pattern) as e:
        load_hand_traj(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg


def test_a_bad_wrist_frame_line_and_bad_npz_fields_are_named(tmp_path):
    path = _bad(tmp_path, ["time"] + LEFT, [r[:8] for r in good_rows()], comments=("wrist_frame: human",))
    with pytest.raises(HandTrajFormatError, match=r"'# wrist_frame: human', expected one of \('g1', 'mano'\)"):
        load_hand_traj(path)
    path = _bad(tmp_path, ["time"] + LEFT, [r[:8] for r in good_rows()], comments=("wbm.hand_traj v2 (newer)",))
    with pytest.raises(HandTrajFormatError, match=r"'# wbm.hand_traj v2 \(newer\)' declares version '2', expected 1"):
        load_hand_traj(path)
    traj = linear_traj(np.arange(12) / 30.0)
    npz = tmp_path / "t.npz"
    save_hand_traj_npz(npz, traj)
    arrays = dict(np.load(npz))
    for field, value, pattern in (
        ("version", np.asarray(2), r"version is 2, expected 1"),
        ("wrist_quat", traj.wrist_quat[:, :1], r"wrist_pos / wrist_quat have shapes \(12, 2, 3\) / \(12, 1, 4\), expected"),
        ("time", traj.time[::-1].copy(), r"time goes from 0.366667 to 0.333333 s at sample 1"),
        ("wrist_frame", np.asarray("opencv"), r"wrist_frame is 'opencv', expected one of"),
    ):
        np.savez(npz, **{**arrays, field: value})
        with pytest.raises(HandTrajFormatError, match=pattern) as e:
            load_hand_traj(npz)
        assert str(e.value).startswith(f"{npz}: ")
    np.savez(npz, **{k: v for k, v in arrays.items() if k != "wrist_pos"})
    with pytest.raises(HandTrajFormatError, match=r"field 'wrist_pos' is missing"):
        load_hand_traj(npz)


def test_plan_input_kind_tells_the_files_apart(tmp_path):
    lafan = tmp_path / "clip.csv"
    lafan.write_text("0,0,0.79,0,0,0,1" + ",0" * 29 + "\n")
    assert plan_input_kind(lafan) == "motion"
    with pytest.raises(HandTrajFormatError, match=r"no such file \(expected a demo .*a hand trajectory"):
        plan_input_kind(tmp_path / "missing.npz")
    ref = tmp_path / "r.npz"
    np.savez(ref, format=np.asarray("wbm.hand_ref"))
    with pytest.raises(HandTrajFormatError, match=r"this is a hand reference \(format wbm.hand_ref\), not a demo"):
        plan_input_kind(ref)


def test_wbm_plan_of_a_bad_trajectory_is_one_line_and_writes_nothing(tmp_path, capsys):
    from wbm.cli import main

    path = _bad(tmp_path, ["time"] + LEFT, [[0.1 if k == 5 else r[0]] + r[1:8] for k, r in enumerate(good_rows())])
    for extra in ([], ["--planner", "ik"]):
        with pytest.raises(SystemExit) as e:
            main(["plan", str(path), "--out", str(tmp_path / "out.plan.npz")] + extra)
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and err[0].startswith(f"wbm plan: {path}: time goes from")
    demo = tmp_path.parent / "unused"
    good = tmp_path / "good.csv"
    good.write_text(csv_text(["time"] + LEFT, [r[:8] for r in good_rows()]))
    with pytest.raises(SystemExit):
        main(["plan", str(good), "--hand-ref", str(demo), "--out", str(tmp_path / "out.plan.npz")])
    assert "--hand-ref goes with a demo" in capsys.readouterr().err
    from pathlib import Path

    box = Path(__file__).resolve().parents[2] / "data" / "demos" / "box_lift.npz"
    with pytest.raises(SystemExit):
        main(["plan", str(box), "--robot-frame", "0", "0", "0", "--out", str(tmp_path / "out.plan.npz")])
    assert "--robot-frame places a hand trajectory or a G1 clip" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "good.csv"]


def test_plan_files_keep_target_known(tmp_path):
    from wbm.motion.format import standing_motion
    from wbm.motion.plan import Plan, PlanFormatError, load_plan, save_plan

    T = 5
    known = np.ones((T, 2), bool)
    known[1:3, 0] = False
    plan = Plan(standing_motion(T), np.zeros((T, 2, 3)), np.tile([1.0, 0, 0, 0], (T, 2, 1)), c.WRIST_BODIES,
                np.zeros(3), np.array([1.0, 0, 0, 0]), "ik", {}, np.zeros((T, 2)), np.zeros((T, 2)), np.zeros(T, bool),
                target_known=known)
    save_plan(tmp_path / "p.npz", plan)
    np.testing.assert_array_equal(load_plan(tmp_path / "p.npz").target_known, known)
    save_plan(tmp_path / "all.npz", dataclasses.replace(plan, target_known=None))
    assert load_plan(tmp_path / "all.npz").target_known is None
    arrays = dict(np.load(tmp_path / "p.npz"))
    np.savez(tmp_path / "bad.npz", **{**arrays, "target_known": known[:, :1]})
    with pytest.raises(PlanFormatError, match=r"bad.npz: target_known has shape \(5, 1\).*expected \(5, 2\) bool"):
        load_plan(tmp_path / "bad.npz")


def test_wbm_view_of_a_hand_trajectory_says_to_plan_it(tmp_path):
    from wbm.viewer.scene_graph import ViewerInputError, build_scene_graph

    traj = linear_traj(np.arange(12) / 30.0)
    for path, save in ((tmp_path / "t.csv", save_hand_traj_csv), (tmp_path / "t.npz", save_hand_traj_npz)):
        save(path, traj)
        with pytest.raises(ViewerInputError, match=rf"{path}: a hand trajectory has no robot to show; plan it \(`wbm plan {path}`\)"):
            build_scene_graph([path])
