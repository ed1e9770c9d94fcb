"""The fast-limb programs (`wbm.motion.synth.FAST_PROGRAMS`, issue 29): numbered after the walking block, solved
within the IK's acceptance and the arms' torque limits, at the joint speeds of human motion."""

import numpy as np

from wbm.motion.kinematics import UPPER_BODY_JOINTS, upper_body_effort
from wbm.motion.loaders import load_motion_library
from wbm.motion.synth import (
    FAST_PROGRAMS,
    LOCOMOTION_PROGRAMS,
    clip_program,
    generate_library,
    num_library_clips,
    synth_config,
)

ARMS = [i for i, j in enumerate(UPPER_BODY_JOINTS) if not j.startswith("waist_")]
# URDF velocity limits (rad/s): wrist pitch and yaw 22, every other arm joint 37, waist 30-32, legs 20-32.
SLOW_WRIST = ("wrist_pitch", "wrist_yaw")


def _peak_joint_speed(motion) -> float:
    """benchmarks/motion_coverage.py's joint peak: |dq/dt| per frame, 5-frame moving average, fastest joint."""
    rate = np.abs(np.diff(motion.joint_pos, axis=0) * motion.fps)
    kernel = np.ones(5) / 5
    return float(max(np.convolve(rate[:, j], kernel, mode="valid").max() for j in range(rate.shape[1])))


def test_fast_clips_come_after_the_locomotion_block():
    cfg = synth_config(num_locomotion_clips=3, num_fast_clips=7)
    first = cfg.num_clips + cfg.num_table_clips + cfg.num_coverage_clips + 3
    assert num_library_clips(cfg) == first + 7
    assert [clip_program(first + k, cfg) for k in range(7)] == [*FAST_PROGRAMS, FAST_PROGRAMS[0]]
    assert clip_program(first - 1, cfg) == LOCOMOTION_PROGRAMS[2]  # appending renames nothing


def test_fast_clips_are_solved_within_the_arms_limits_at_human_joint_speeds(tmp_path):
    """One clip of each fast program, generated as the blocks after a library kept elsewhere (`first_clip`)."""
    cfg = synth_config(num_clips=1, programs=("reach",), num_table_clips=0, num_coverage_clips=0, num_fast_clips=len(FAST_PROGRAMS))
    index = generate_library(tmp_path, cfg, first_clip=1)
    assert index["first_clip"] == 1 and [e["program"] for e in index["clips"]] == list(FAST_PROGRAMS)
    lib = load_motion_library(tmp_path)
    assert lib.names == tuple(f"{1 + k:04d}_{p}" for k, p in enumerate(FAST_PROGRAMS))
    peaks = []
    for entry, motion in zip(index["clips"], lib.clips):
        assert entry["wrist_pos_err_max_m"] < cfg.accept_pos_m and entry["com_margin_min_m"] > 0.0
        assert entry["arm_effort_max"] <= cfg.max_arm_effort
        # the file (float32) plays within the arms' torque limits too, and within the URDF velocity limits
        assert upper_body_effort(motion)[:, ARMS].max() <= cfg.max_arm_effort * 1.05, entry["name"]
        speed = np.abs(np.diff(motion.joint_pos, axis=0)) * motion.fps
        names = motion.joint_names
        slow = [k for k, n in enumerate(names) if any(s in n for s in SLOW_WRIST)]
        assert speed[:, slow].max() <= 22.0 * 1.05 and speed.max() <= 37.0 * 1.05, entry["name"]
        peaks.append(_peak_joint_speed(motion))
    # The shipped library's fastest joint is 8.8 rad/s; these reach the real clips' 10-27 rad/s.
    assert max(peaks) >= 10.0, peaks
