"""Synthetic motion library: smooth, deterministic programs; the generator's files and index."""

import json
import math

import numpy as np
import pytest

from wbm import math as rot
from wbm.motion.loaders import load_motion_library
from wbm.math import min_jerk
from wbm.motion.synth import (
    ALL_PROGRAMS,
    DURATION_LIMITS_S,
    FAST_PROGRAMS,
    MAX_DURATION,
    MIN_DURATION,
    g1_wrist_quat,
    generate_library,
    make_program,
    synth_config,
)


@pytest.mark.parametrize("program", ALL_PROGRAMS)
def test_programs_are_smooth_bounded_and_deterministic(program):
    a = make_program(program, np.random.default_rng([5, 1]))
    b = make_program(program, np.random.default_rng([5, 1]))
    np.testing.assert_array_equal(a.target_pos, b.target_pos)
    lo, hi = DURATION_LIMITS_S.get(program, (MIN_DURATION, MAX_DURATION))
    assert lo - 1e-9 <= (len(a.target_pos) - 1) / a.fps <= hi + 1e-9
    assert a.target_pos.shape == (len(a.target_pos), 2, 3) and a.hand_joint_pos.shape == (len(a.target_pos), 14)
    np.testing.assert_allclose(np.linalg.norm(a.target_quat, axis=-1), 1.0, atol=1e-12)
    # Starts at rest: the first frames do not move (the tracker starts standing still).
    np.testing.assert_allclose(a.target_pos[1], a.target_pos[0], atol=1e-12)
    # Smooth: bounded wrist speed and no orientation jumps between frames (the fast-limb programs: min-jerk peaks
    # of their fastest pace, 4.5 m/s and 18 rad/s mean, x 1.875).
    fast = program in FAST_PROGRAMS
    speed = np.linalg.norm(np.diff(a.target_pos, axis=0), axis=-1) * a.fps
    assert speed.max() < (8.5 if fast else 1.5)  # m/s
    step = rot.quat_angle_between(a.target_quat[1:], a.target_quat[:-1])
    assert step.max() < (33.8 / a.fps if fast else math.radians(10))
    assert not np.array_equal(make_program(program, np.random.default_rng([5, 2])).target_pos, a.target_pos)


def test_min_jerk_profile():
    u = np.linspace(0, 1, 101)
    s = min_jerk(u)
    assert s[0] == 0.0 and s[-1] == 1.0 and s[50] == pytest.approx(0.5)
    ds = np.gradient(s, u)
    assert abs(ds[0]) < 1e-3 and abs(ds[-1]) < 1e-3 and ds.max() == pytest.approx(1.875, rel=1e-3)


def test_g1_wrist_quat_axes():
    q = g1_wrist_quat([0, 0, 1.0], [1.0, 0, 0], side=1)  # right hand: fingers up, palm forward
    np.testing.assert_allclose(rot.quat_rotate(q, [1.0, 0, 0]), [0, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(rot.quat_rotate(q, [0, 1.0, 0]), [1.0, 0, 0], atol=1e-12)  # +y = palm normal (right)
    q = g1_wrist_quat([0, 0, 1.0], [1.0, 0, 0], side=0)
    np.testing.assert_allclose(rot.quat_rotate(q, [0, -1.0, 0]), [1.0, 0, 0], atol=1e-12)  # -y = palm normal (left)


def test_generate_library_writes_clips_and_index(tmp_path):
    cfg = synth_config(
        num_clips=2, seed=3, programs=("reach", "wave"), num_table_clips=1, table_programs=("table_pick_place",),
        num_coverage_clips=1, coverage_programs=("turn",),
    )
    index = generate_library(tmp_path, cfg, workers=1)
    on_disk = json.loads((tmp_path / "index.json").read_text())
    assert on_disk == index
    assert index["format"] == "wbm.motion_library" and index["num_clips"] == 4
    assert [e["program"] for e in index["clips"]] == ["reach", "wave", "table_pick_place", "turn"]
    for e in index["clips"]:
        assert e["wrist_pos_err_max_m"] < 0.01 and e["wrist_rot_err_max_rad"] < math.radians(5)
        assert e["com_margin_min_m"] > 0.0
    lib = load_motion_library(tmp_path)
    assert lib.names == ("0000_reach", "0001_wave", "0002_table_pick_place", "0003_turn")
    steps = lib.clips[3].meta["footsteps"]  # a stepping clip lists its footsteps
    assert len(steps) == index["clips"][3]["num_footsteps"] and {s["side"] for s in steps} == {"left", "right"}
    assert lib.clips[1].meta["program"] == "wave" and lib.clips[1].hand_joint_pos is not None
    assert sum(e["num_frames"] for e in index["clips"]) == lib.num_frames
    # Same seed, same clip.
    again = generate_library(
        tmp_path / "again", synth_config(num_clips=1, seed=3, programs=("reach",), num_table_clips=0, num_coverage_clips=0), workers=1
    )
    assert again["clips"][0]["num_frames"] == index["clips"][0]["num_frames"]
    np.testing.assert_array_equal(load_motion_library(tmp_path / "again").clips[0].joint_pos, lib.clips[0].joint_pos)
