"""benchmarks/motion_coverage.py measures what a clip does: a walk at a known speed, a joint swung at a known rate."""

import numpy as np

from benchmarks.motion_coverage import clip_kinematics, coverage_rows
from robots.g1_dex3.constants import NUM_BODY_JOINTS
from wbm.math.quat import quat_from_axis_angle
from wbm.motion.format import Motion, save_motion

FPS = 30.0


def _clip(speed=1.2, yaw_rate=0.5, joint_rate=12.0, seconds=3.0, program="walk") -> Motion:
    t = np.arange(int(seconds * FPS) + 1) / FPS
    root_pos = np.stack([speed * t, np.zeros_like(t), 0.75 + 0.05 * np.sin(t)], axis=-1)
    root_quat = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw_rate * t)
    joint_pos = np.zeros((len(t), NUM_BODY_JOINTS))
    joint_pos[:, 15] = np.sin(joint_rate * t)  # left shoulder pitch; peak rate = amplitude (1 rad) x angular frequency
    return Motion(fps=FPS, root_pos=root_pos.astype(np.float32), root_quat=np.asarray(root_quat, np.float32),
                  joint_pos=joint_pos.astype(np.float32), meta={"program": program})


def test_clip_kinematics_reads_speed_turning_and_joint_rate():
    k = clip_kinematics(_clip())
    np.testing.assert_allclose(k["root_speed"], 1.2, rtol=1e-3)
    np.testing.assert_allclose(k["yaw_rate"], 0.5, rtol=1e-3)
    # the 5-frame average (0.13 s, 1.6 rad of phase at 12 rad/s) keeps sin(0.8)/0.8 = 90 % of the peak,
    # less where the 30-fps samples miss it
    assert 9.8 < k["joint_peak"] < 11.0
    assert abs(k["height_range"] - 0.05) < 1e-4  # 0.75 + 0.05 sin t over t in [0, 3 s]: from 0.75 up to 0.80


def test_coverage_groups_by_program_and_bins_a_library(tmp_path):
    lib = tmp_path / "lib"
    lib.mkdir()
    save_motion(lib / "0000_walk.npz", _clip())
    save_motion(lib / "0001_stand.npz", _clip(speed=0.0, yaw_rate=0.0, joint_rate=1.0, program="stand"))
    programs, histograms = coverage_rows([str(lib)])
    by_program = {row[1]: row for row in programs}
    assert set(by_program) == {"walk", "stand"}
    assert by_program["walk"][7] == 1.0 and by_program["stand"][7] == 0.0  # share of frames above 1 m/s
    assert by_program["walk"][11] == 1.0 and by_program["stand"][11] == 0.0  # clips with a joint at >= 10 rad/s
    assert by_program["stand"][10] < 2.0
    (_, clips, *shares) = histograms[0]
    assert clips == 2 and np.isclose(sum(shares[:5]), 1.0) and np.isclose(sum(shares[5:]), 1.0)
    assert np.isclose(shares[0], 0.5) and np.isclose(shares[3], 0.5)  # half the frames still, half at 0.8-1.5 m/s
    assert np.isclose(shares[5], 0.5) and np.isclose(shares[8], 0.5)  # one clip under 2 rad/s, one at 10-27
