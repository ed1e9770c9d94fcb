"""Coverage programs: numbered after the older blocks, feasible for the IK, stepping with
feet that land flat and stance feet that hold, and a shipped library that covers the wrist
poses the older blocks miss (T-pose, overhead, out to the side, behind, across)."""

import json
import math
import pathlib

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm import math as rot
from wbm.motion.format import load_motion
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import motion_metrics
from wbm.motion.synth import (
    COVERAGE_PROGRAMS,
    LEFT,
    PROGRAMS,
    RIGHT,
    TABLE_PROGRAMS,
    clip_program,
    generate_clip,
    g1_wrist_quat,
    make_program,
    num_library_clips,
    synth_config,
)

MOTIONS = pathlib.Path(__file__).resolve().parents[2] / "data" / "motions"
PLANTED = [p for p in COVERAGE_PROGRAMS if p not in ("step", "turn")]


def _accepted_draw(ik, program, index, cfg=None):
    """The first draw of clip `index`'s program that the library would keep (as `generate_clip`)."""
    cfg = cfg or synth_config()
    for attempt in range(cfg.max_attempts):
        prog = make_program(program, np.random.default_rng([cfg.seed, index, attempt]))
        res = ik.plan(
            prog.target_pos, prog.target_quat, prog.fps, hand_joint_pos=prog.hand_joint_pos,
            foot_pos=prog.foot_pos, foot_quat=prog.foot_quat, com_xy=prog.com_xy,
        )
        rep = res.report
        if not rep.qp_failed.any() and rep.pos_err.max() < cfg.accept_pos_m and rep.rot_err.max() < cfg.accept_rot_rad:
            return prog, res, attempt
    raise AssertionError(f"{program}: no draw of clip {index} accepted")


def test_coverage_clips_are_numbered_after_the_table_ones():
    cfg = synth_config()
    first = cfg.num_clips + cfg.num_table_clips
    assert first == 420  # the clips before the coverage block keep their names
    assert [clip_program(i, cfg) for i in range(cfg.num_clips)] == [PROGRAMS[i % len(PROGRAMS)] for i in range(cfg.num_clips)]
    assert [clip_program(cfg.num_clips + i, cfg) for i in range(cfg.num_table_clips)] == [
        TABLE_PROGRAMS[i % len(TABLE_PROGRAMS)] for i in range(cfg.num_table_clips)
    ]
    tail = [clip_program(first + i, cfg) for i in range(len(COVERAGE_PROGRAMS) + 1)]
    assert tail == list(COVERAGE_PROGRAMS) + [COVERAGE_PROGRAMS[0]]
    assert num_library_clips(cfg) == 420 + cfg.num_coverage_clips
    with pytest.raises(IndexError):
        clip_program(num_library_clips(cfg), cfg)


@pytest.mark.parametrize("index", [0, 285, 419])
def test_the_clips_before_the_coverage_block_regenerate_as_shipped(index):
    # Adding the coverage block (and the IK's new options) leaves the shipped clips as they
    # were: same draw, same IK solution (float32 files; placo differs by ~1e-15 across builds).
    motion, entry = generate_clip(index, synth_config())
    shipped = load_motion(MOTIONS / entry["file"])
    assert entry["attempt"] == 0 and motion.num_frames == shipped.num_frames
    for field in ("root_pos", "root_quat", "joint_pos", "hand_joint_pos"):
        np.testing.assert_allclose(getattr(motion, field), getattr(shipped, field), atol=1e-6, err_msg=field)


@pytest.mark.parametrize("program", PLANTED)
def test_the_ik_accepts_planted_coverage_programs_with_the_feet_fixed(wbik, program):
    index = 420 + COVERAGE_PROGRAMS.index(program)
    prog, res, _ = _accepted_draw(wbik, program, index)
    assert prog.foot_pos is None and not prog.footsteps
    m = motion_metrics(res.motion, target_pos=prog.target_pos, target_quat=prog.target_quat)
    assert m["wrist_pos_err_max_m"] < 0.01 and m["wrist_rot_err_max_rad"] < math.radians(5.0)
    assert m["foot_slide_max_cm_per_frame"] < 0.1 and m["foot_contact_frac"] == 1.0
    assert m["com_outside_frac"] == 0.0 and m["joint_limit_violation_frac"] == 0.0
    assert m["ground_penetration_max_m"] < 1e-3
    assert not res.report.com_soft.any()


@pytest.mark.parametrize("program", ["step", "turn"])
def test_stepping_programs_land_flat_and_hold_the_stance_foot(wbik, program):
    index = 420 + COVERAGE_PROGRAMS.index(program)
    prog, res, _ = _accepted_draw(wbik, program, index)
    steps = prog.footsteps
    assert 2 <= len(steps) <= 4
    assert [s.side for s in steps[1:]] == [1 - s.side for s in steps[:-1]]  # alternating feet
    feet_pos, feet_quat = body_poses(res.motion, c.FOOT_BODIES)  # (T, 2, 3), (T, 2, 4) by MuJoCo FK
    np.testing.assert_allclose(feet_pos, prog.foot_pos, atol=2e-3)  # the motion carries the foot trajectory
    t = np.arange(res.motion.num_frames) / prog.fps
    ankle_z = feet_pos[0, 0, 2]
    for side in (LEFT, RIGHT):
        swinging = np.zeros(len(t), dtype=bool)
        for s in steps:
            if s.side == side:
                swinging |= (t > s.t_lift) & (t < s.t_land)
        # During its stance a foot does not slide (< 1 mm frame to frame) and stays on the ground.
        for a, b in zip(np.flatnonzero(~swinging[:-1] & ~swinging[1:]), np.flatnonzero(~swinging[:-1] & ~swinging[1:]) + 1):
            assert np.linalg.norm(feet_pos[b, side, :2] - feet_pos[a, side, :2]) < 1e-3
        assert np.abs(feet_pos[~swinging, side, 2] - ankle_z).max() < 2e-3
    for s in steps:
        during = (t > s.t_lift) & (t < s.t_land)
        assert feet_pos[during, s.side, 2].max() - ankle_z > 0.9 * s.clearance  # the swing clears the ground
        assert 0.03 - 1e-9 <= s.clearance <= 0.06 + 1e-9
        if program == "step":
            assert s.length <= 2 * 0.3 + 1e-9
        else:
            assert abs(s.turn) <= math.radians(90.0) + 1e-9
    # Feet end flat on the ground: sole (z axis) vertical, at the standing height.
    up = rot.quat_rotate(feet_quat[-1], np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(up[:, 2], 1.0, atol=1e-4)
    np.testing.assert_allclose(feet_pos[-1, :, 2], ankle_z, atol=1e-3)
    if program == "turn":
        yaw = np.degrees(np.asarray(rot.quat_yaw(feet_quat[-1])))
        assert 18.0 < abs(yaw.mean()) < 92.0
    else:
        assert np.linalg.norm(feet_pos[-1].mean(0)[:2] - feet_pos[0].mean(0)[:2]) > 0.09
    m = motion_metrics(res.motion, target_pos=prog.target_pos, target_quat=prog.target_quat)
    assert m["wrist_pos_err_max_m"] < 0.01 and m["com_outside_frac"] == 0.0 and m["ground_penetration_max_m"] < 1e-3
    assert res.report.com_margin.min() > 0.0 and not res.report.com_soft.any()


def _probe_poses():
    """Left-hand wrist poses (position (3,), wxyz (4,)) outside the table-top workspace."""
    return {
        "t_pose": ([0.0, 0.5, 1.05], g1_wrist_quat([0, 1.0, 0], [0, 0, -1.0], LEFT)),
        "overhead": ([0.05, 0.2, 1.42], g1_wrist_quat([0, 0, 1.0], [1.0, 0, 0], LEFT)),
        "side": ([0.02, 0.46, 0.8], g1_wrist_quat([0, 1.0, -0.6], [0, 0, -1.0], LEFT)),
        "behind": ([-0.2, 0.25, 0.8], g1_wrist_quat([-1.0, 0.3, -1.0], [0, 1.0, 0], LEFT)),
        "across": ([0.3, -0.15, 1.0], g1_wrist_quat([1.0, -1.0, 0], [0, 0, -1.0], LEFT)),
    }


def _embed(p, q):  # (N, 3), (N, 4) -> (N, 9): position + 0.1 m x the finger and palm axes
    return np.concatenate([p, 0.1 * rot.quat_rotate(q, np.array([1.0, 0, 0])), 0.1 * rot.quat_rotate(q, np.array([0, 1.0, 0]))], -1)


@pytest.mark.skipif(not (MOTIONS / "index.json").is_file(), reason="needs the shipped motion library")
def test_the_shipped_library_covers_wrist_poses_beyond_the_table_top():
    # Reached wrist poses (MuJoCo FK of the clips, left hand and mirrored right hand) nearest
    # to each probe, in a pose distance (m; 0.1 m per unit of finger/palm axis chord). Measured:
    # every third of the 420 clips before the coverage block leaves the probes 14.5-25 cm away
    # (the T-pose: ~22 cm); the 180 coverage clips come within 0.4 (T-pose) to 9 cm.
    index = json.loads((MOTIONS / "index.json").read_text())
    files = [e["file"] for e in index["clips"]]
    assert len(files) == num_library_clips(synth_config()) and len(files) > 420
    mirror = np.array([1.0, -1.0, 1.0])

    def reached(names):
        P, Q = [], []
        for name in names:
            pos, quat = body_poses(load_motion(MOTIONS / name), c.WRIST_BODIES)
            P += [pos[:, LEFT], pos[:, RIGHT] * mirror]
            # Mirror of the right hand's orientation into a left hand's: R -> M R M with the
            # y axis flipped back (the left palm is -y, the right +y).
            R = np.asarray(rot.quat_to_matrix(quat[:, RIGHT]))
            Rm = mirror[:, None] * R * mirror[None, :]
            Q += [quat[:, LEFT], np.asarray(rot.matrix_to_quat(Rm))]
        return _embed(np.concatenate(P), np.concatenate(Q))

    old, new = reached(files[:420:3]), reached(files[420:])
    for name, (p, q) in _probe_poses().items():
        x = _embed(np.array([p]), np.array([q]))
        d_old = np.linalg.norm(old - x, axis=1).min()
        d_new = np.linalg.norm(new - x, axis=1).min()
        assert d_old > 0.1, f"{name}: the older clips already come within {d_old:.3f}"
        assert d_new < 0.1 and d_new < 0.6 * d_old, f"{name}: nearest coverage frame {d_new:.3f} away ({d_old:.3f} before)"
