"""LAFAN1-G1 and BONES-SEED G1 CSV loaders on files written in the exact public layouts."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robots.g1_dex3 import constants as c
from wbm.motion.format import MotionFormatError, save_motion, standing_motion
from wbm.motion.loaders import (
    BONES_ROOT_COLUMNS,
    is_held_out,
    load_bones_seed_csv,
    load_lafan1_csv,
    load_motion_any,
    load_motion_library,
)

STAND = np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.BODY_JOINTS])


def _write_lafan(path, rows):
    path.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    return path


def _lafan_rows(num_frames=4):
    rows = []
    for t in range(num_frames):
        yaw = 0.1 * t
        q_xyzw = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
        rows.append([0.01 * t, 0.0, 0.78, *q_xyzw, *(STAND + 0.01 * t)])
    return rows


def test_lafan1_units_and_quaternion_order(tmp_path):
    m = load_lafan1_csv(_write_lafan(tmp_path / "walk1_subject1.csv", _lafan_rows()))
    assert m.fps == 30.0 and m.num_frames == 4
    np.testing.assert_allclose(m.root_pos[:, 0], [0.0, 0.01, 0.02, 0.03], atol=1e-6)
    # xyzw (0, 0, sin, cos) -> wxyz (cos, 0, 0, sin)
    yaw = 0.1 * np.arange(4)
    np.testing.assert_allclose(m.root_quat, np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], 1), atol=1e-6)
    np.testing.assert_allclose(m.joint_pos[2], STAND + 0.02, atol=1e-6)
    assert m.meta["name"] == "walk1_subject1"


def test_lafan1_known_pose_through_forward_kinematics(tmp_path):
    """A row holding the standing keyframe gives the standing wrist poses."""
    from wbm.motion.kinematics import body_poses

    rows = [[*c.STAND_ROOT_POS, 0.0, 0.0, 0.0, 1.0, *STAND]]
    m = load_lafan1_csv(_write_lafan(tmp_path / "a.csv", rows))
    pos, _ = body_poses(m, c.FOOT_BODIES)
    pos_ref, _ = body_poses(standing_motion(1), c.FOOT_BODIES)
    np.testing.assert_allclose(pos, pos_ref, atol=1e-5)


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda r: [row[:-1] for row in r], ["35 columns", "expected 36"]),
        (lambda r: r[:2] + [r[2][:-1]] + r[3:], ["line 3", "35 columns"]),
        (lambda r: [r[0], [*r[1][:10], float("nan"), *r[1][11:]], *r[2:]], ["NaN", "line 2, column 11"]),  # both 1-based
        (lambda r: [[*row[:7], *np.degrees(row[7:])] for row in r], ["degrees", "radians"]),
        (lambda r: [[*row[:3], 0.0, 0.0, 0.0, 2.0, *row[7:]] for row in r], ["quaternion", "xyzw", "norm 2.0000"]),
        (lambda r: [[row[0], row[1], 78.0, *row[3:]] for row in r], ["centimetres"]),
    ],
)
def test_lafan1_malformed(tmp_path, mutate, words):
    path = _write_lafan(tmp_path / "bad.csv", mutate(_lafan_rows()))
    with pytest.raises(MotionFormatError) as err:
        load_lafan1_csv(path)
    msg = str(err.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, msg


def _bones_csv(path, euler_deg, trans_cm, joints_deg, columns=None, extra=None):
    """A BONES-SEED file: Frame, root_translateX/Y/Z (cm), root_rotateX/Y/Z (deg), <joint>_dof (deg)."""
    columns = columns or [j + "_dof" for j in c.BODY_JOINTS]
    header = list(BONES_ROOT_COLUMNS) + columns + ([extra[0]] if extra else [])
    lines = [",".join(header)]
    by_name = dict(zip([j + "_dof" for j in c.BODY_JOINTS], range(29)))
    for t in range(len(euler_deg)):
        vals = [t, *trans_cm[t], *euler_deg[t]]
        for col in columns:
            base = col if col in by_name else col.replace("_dof", "_joint_dof")
            vals.append(joints_deg[t][by_name[base]])
        if extra:
            vals.append(extra[1])
        lines.append(",".join(f"{v:.10g}" for v in vals))
    path.write_text("\n".join(lines) + "\n")
    return path


def _bones_default(n=3):
    joints = np.tile(np.degrees(STAND), (n, 1))
    joints[:, 3] = [10.0, 20.0, 30.0][:n]  # left knee in degrees
    return np.zeros((n, 3)), np.tile([1.0, -2.0, 79.0], (n, 1)), joints


def test_bones_seed_units_and_extrinsic_xyz_euler(tmp_path):
    euler, trans, joints = _bones_default()
    euler[1] = [90.0, 0.0, 90.0]  # rotate about world x, then about world z
    euler[2] = [30.0, -45.0, 120.0]
    m = load_bones_seed_csv(_bones_csv(tmp_path / "clip.csv", euler, trans, joints))
    assert m.fps == 120.0
    np.testing.assert_allclose(m.root_pos[0], [0.01, -0.02, 0.79], atol=1e-9)  # cm -> m
    np.testing.assert_allclose(m.joint_pos[:, 3], np.radians([10.0, 20.0, 30.0]), atol=1e-9)  # deg -> rad
    np.testing.assert_allclose(m.root_quat[0], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    # Extrinsic X then Z: R = Rz(90) Rx(90) maps body y to world z (intrinsic would give -x).
    R = Rotation.from_quat(m.root_quat[1][[1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-9)
    ref = Rotation.from_euler("z", 120, degrees=True) * Rotation.from_euler("y", -45, degrees=True) * Rotation.from_euler("x", 30, degrees=True)
    np.testing.assert_allclose(Rotation.from_quat(m.root_quat[2][[1, 2, 3, 0]]).as_matrix(), ref.as_matrix(), atol=1e-9)


def test_bones_seed_columns_matched_by_name_and_suffix_variants(tmp_path):
    euler, trans, joints = _bones_default()
    cols = [j + "_dof" for j in c.BODY_JOINTS][::-1]  # reversed order
    cols = [col.replace("_joint_dof", "_dof") if i % 2 else col for i, col in enumerate(cols)]  # drop "_joint" on half
    m = load_bones_seed_csv(_bones_csv(tmp_path / "c.csv", euler, trans, joints, columns=cols, extra=("head_yaw_joint_dof", 5.0)))
    np.testing.assert_allclose(m.joint_pos, np.radians(joints), atol=1e-9)
    assert m.meta["ignored_columns"] == ["head_yaw_joint_dof"]


@pytest.mark.parametrize(
    "kind, words",
    [
        ("missing_root", ["root_rotateY"]),
        ("missing_joint", ["left_knee_joint_dof"]),
        ("nan", ["NaN", "line 3"]),
        ("radians", ["radians", "degrees"]),
        ("metres", ["metres", "root_translateZ"]),
        ("ragged", ["line 2", "columns"]),
        ("frames", ["Frame jumps"]),
    ],
)
def test_bones_seed_malformed(tmp_path, kind, words):
    euler, trans, joints = _bones_default()
    path = tmp_path / "bad.csv"
    if kind == "missing_joint":
        cols = [j + "_dof" for j in c.BODY_JOINTS if j != "left_knee_joint"]
        _bones_csv(path, euler, trans, joints, columns=cols)
    else:
        _bones_csv(path, euler, trans, np.radians(joints) if kind == "radians" else joints)
        lines = path.read_text().splitlines()
        if kind == "missing_root":
            lines[0] = lines[0].replace("root_rotateY", "root_rotY")
        elif kind == "nan":
            cells = lines[2].split(",")
            cells[12] = "nan"
            lines[2] = ",".join(cells)
        elif kind == "metres":
            lines[1:] = [",".join([*ln.split(",")[:3], "0.79", *ln.split(",")[4:]]) for ln in lines[1:]]
        elif kind == "ragged":
            lines[1] = lines[1].rsplit(",", 1)[0]
        elif kind == "frames":
            lines[3] = "5" + lines[3][1:]
        path.write_text("\n".join(lines) + "\n")
    with pytest.raises(MotionFormatError) as err:
        load_bones_seed_csv(path)
    msg = str(err.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, msg


def test_lafan_loader_refuses_a_bones_file(tmp_path):
    path = _bones_csv(tmp_path / "b.csv", *_bones_default())
    with pytest.raises(MotionFormatError, match="BONES-SEED"):
        load_lafan1_csv(path)
    assert load_motion_any(path).meta["layout"] == "bones_seed_g1_csv"


def test_library_from_a_directory_of_mixed_files(tmp_path):
    (tmp_path / "lafan").mkdir()
    _write_lafan(tmp_path / "lafan" / "dance.csv", _lafan_rows(7))
    _bones_csv(tmp_path / "seed.csv", *_bones_default())
    save_motion(tmp_path / "stand.npz", standing_motion(12))
    lib = load_motion_library(tmp_path, fps=30.0)
    assert lib.names == ("lafan/dance", "seed", "stand")
    assert all(m.fps == 30.0 for m in lib.clips)
    assert lib.get("seed").num_frames == 1  # 3 frames at 120 fps span 1/60 s -> 1 frame at 30 fps
    assert lib.num_frames == 7 + 1 + 12
    assert len(lib.train()) + len(lib.test()) == 3


def test_held_out_split_is_deterministic_and_near_the_fraction():
    names = [f"clip_{i:04d}" for i in range(2000)]
    held = [is_held_out(n, 0.1) for n in names]
    assert held == [is_held_out(n, 0.1) for n in names]
    assert 0.08 < np.mean(held) < 0.12
    assert not any(is_held_out(n, 0.0) for n in names[:50])


def test_library_errors_name_the_bad_file(tmp_path):
    save_motion(tmp_path / "good.npz", standing_motion(3))
    (tmp_path / "broken.csv").write_text("1,2,3\n")
    with pytest.raises(MotionFormatError, match="broken.csv"):
        load_motion_library(tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionFormatError, match="no motion files"):
        load_motion_library(tmp_path / "empty")


def test_a_file_cut_inside_its_last_number_is_refused(tmp_path):
    """`-0.303772` cut to `-0.30` at the end of a file without a final newline would load silently."""
    text = _write_lafan(tmp_path / "whole.csv", _lafan_rows()).read_text()
    assert load_lafan1_csv(tmp_path / "whole.csv").num_frames == 4
    cut = tmp_path / "cut.csv"
    cut.write_text(text.rstrip("\n")[:-4])  # the last value loses 4 of its 6 decimals
    with pytest.raises(MotionFormatError, match=r"cut.csv: line 4, column 36 reads .* 2 decimals where every other row prints 6.*cut short"):
        load_lafan1_csv(cut)
    cut.write_text(text.rstrip("\n").rsplit(",", 3)[0])  # cut inside the row: 33 columns
    with pytest.raises(MotionFormatError, match=r"line 4 has 33 columns, expected 36.*cut short"):
        load_lafan1_csv(cut)
    whole_no_newline = tmp_path / "no_newline.csv"
    whole_no_newline.write_text(text.rstrip("\n"))  # whole, just no final newline: still loads
    np.testing.assert_allclose(load_lafan1_csv(whole_no_newline).joint_pos, load_lafan1_csv(tmp_path / "whole.csv").joint_pos)
