"""`wbm eval plan --motions`: a user's folder of clips, each window moved into the planner's robot frame."""

import json
import math
import shutil

import numpy as np
import pytest
from inpaint_data import MOTIONS

from wbm.cli import main
from wbm.math import quat_mul, quat_rotate
from wbm.motion.format import load_motion

YAW = 1.1  # rad: the moved copy of the clip stands elsewhere in its world, turned
SHIFT = np.array([3.2, -1.7, 0.0])  # m
WINDOW = 60  # frames: 0000_reach (131 frames) gives windows of 60, 60 and 11


def _write_lafan1_csv(path, motion, yaw=0.0, shift=np.zeros(3)):
    """`motion` as a LAFAN1 G1 CSV (root xyz, quat xyzw, 29 joints), its root turned by `yaw` about z and shifted."""
    qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    pos = quat_rotate(qz, motion.root_pos) + shift
    quat = quat_mul(qz, motion.root_quat)  # wxyz
    rows = np.concatenate([pos, quat[:, 1:], quat[:, :1], motion.joint_pos], axis=1)
    path.write_text("\n".join(",".join(f"{v:.9f}" for v in r) for r in rows) + "\n")
    return path


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("my_clips")
    reach = load_motion(MOTIONS / "0000_reach.npz")
    _write_lafan1_csv(folder / "reach.csv", reach)
    _write_lafan1_csv(folder / "reach_moved.csv", reach, YAW, SHIFT)
    shutil.copy(MOTIONS / "0001_lift.npz", folder / "lift.npz")  # a motion.npz (with Dex3 hand joints)
    return folder


@pytest.fixture(scope="module")
def evaluated(user_folder):
    import torch

    from wbm.inpaint.evaluate import evaluate_planners

    torch.set_num_threads(1)
    return evaluate_planners([user_folder], ("ik", "inpaint"), keyframe_every=0, window_frames=WINDOW)


def test_a_user_folder_is_evaluated_whole(user_folder, evaluated):
    from wbm.motion.loaders import is_held_out

    results, windows = evaluated
    names = [w.name for w in windows]
    assert sorted(set(names)) == ["lift", "reach", "reach_moved"]
    assert not any(is_held_out(n, 0.1) for n in set(names))  # none of them is in the held-out split: all kept
    lift = load_motion(MOTIONS / "0001_lift.npz")
    assert sum(w.num_frames for w in windows) == 2 * 131 + lift.num_frames
    assert [(w.start, w.stop) for w in windows if w.name == "reach"] == [(0, 60), (60, 120), (120, 131)]
    assert [r.name for r in results] == ["reference", "ik", "inpaint", "inpaint (raw)", "inpaint (arms)"]
    for r in results:
        assert len(r.per_window) == len(windows) and np.isfinite(list(r.metrics.values())).all()
    ref = results[0].metrics
    assert ref["wrist_pos_err_max_m"] == 0.0 and ref["mpjpe_global_m"] == 0.0 and ref["joint_err_arms_rad"] == 0.0


def test_a_translated_and_yawed_clip_gives_the_same_errors(evaluated):
    results, windows = evaluated
    orig = [k for k, w in enumerate(windows) if w.name == "reach"]
    moved = [k for k, w in enumerate(windows) if w.name == "reach_moved"]
    for a, b in zip(orig, moved):
        wa, wb = windows[a], windows[b]
        np.testing.assert_allclose(wa.target_pos, wb.target_pos, atol=1e-6)  # the same targets in the robot frame
        np.testing.assert_allclose(wb.world_from_robot_pos[:2], quat_rotate(
            np.array([math.cos(YAW / 2), 0, 0, math.sin(YAW / 2)]), wa.world_from_robot_pos)[:2] + SHIFT[:2], atol=1e-6)
    # The second window's frame is the clip's own pelvis at frame 60 (on the floor), not the clip's start.
    reach = load_motion(MOTIONS / "0000_reach.npz")
    np.testing.assert_allclose(windows[orig[1]].world_from_robot_pos, [*reach.root_pos[60, :2], 0.0], atol=1e-6)
    for r in results[1:]:
        for a, b in zip(orig, moved):
            for key in ("wrist_pos_err_mean_m", "wrist_pos_err_max_m", "wrist_rot_err_mean_rad", "mpjpe_global_m"):
                assert r.per_window[b][key] == pytest.approx(r.per_window[a][key], abs=1e-4), (r.name, key, a)
        if r.name in ("ik", "inpaint"):  # the planners that reach their targets (the raw network is ~3-10 cm off)
            assert max(r.per_window[k]["wrist_pos_err_mean_m"] for k in orig + moved) < 0.03, r.name


def test_held_out_filters_a_user_folder_only_when_asked(user_folder):
    from wbm.inpaint.evaluate import evaluation_clips

    names, _ = evaluation_clips([user_folder])
    assert names == ["lift", "reach", "reach_moved"]
    with pytest.raises(ValueError, match="no held-out clips.*leave out --held-out"):
        evaluation_clips([user_folder], held_out=True)


def test_wbm_eval_plan_motions_writes_markdown_tables(user_folder, tmp_path, capsys):
    out = tmp_path / "results.md"
    main(["eval", "plan", "--motions", str(user_folder / "reach_moved.csv"), str(user_folder / "lift.npz"),
          "--planners", "ik", "--keyframe-every", "0", "--window-s", "3", "--out", str(out)])
    text = out.read_text()
    printed = capsys.readouterr().out.splitlines()
    ik_rows = [line for line in text.splitlines() if line.startswith("| ik |")]
    assert len(ik_rows) == 2 and all(row in printed for row in ik_rows)  # accuracy and quality tables, whole rows
    for title in ("MPJPE root-rel (cm)", "legs err (deg)", "joint-velocity-limit violations", "ground penetration max"):
        assert title in text
    raw = json.loads(out.with_suffix(".json").read_text())
    assert raw["clips"] == ["reach_moved", "lift"]
    assert [w["stop"] - w["start"] for w in raw["windows"] if w["clip"] == "reach_moved"] == [90, 41]


def test_a_foot_resting_2_cm_up_and_sliding_counts_as_slide():
    """A user's clip stands with its soles ~2 cm up: its feet are in contact, so their drift is foot slide."""
    import dataclasses

    from wbm.inpaint.evaluate import evaluation_windows, score_window
    from wbm.motion.format import standing_motion

    s = standing_motion(11)
    root = s.root_pos.copy()
    root[:, 2] += 0.02
    root[:, 0] += 0.01 * np.arange(11)  # 1 cm per frame
    clip = dataclasses.replace(s, root_pos=root)
    (window,) = evaluation_windows(["stand"], [clip], 300)
    m = score_window(window.reference, window)
    assert m["foot_slide_mean_cm_per_frame"] == pytest.approx(1.0, abs=1e-9)
    assert m["foot_contact_frac"] == 1.0 and m["com_outside_frac"] == 0.0
    assert m["wrist_pos_err_max_m"] == 0.0 and m["mpjpe_global_m"] == 0.0
