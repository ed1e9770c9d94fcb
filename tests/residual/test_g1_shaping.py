"""Iterative reference shaping of the G1 tracker's command (`wbm.residual.shaping`, issue 25).

* On the shipped plan and tracker in MuJoCo C, one shaping update brings the tracker's wrists much closer to the
  plan's (measured 14.6 -> 5.1 cm over the whole box_lift episode; here the first 100 steps).
* The command file round-trips through the task (`G1ResidualConfig.tracker_command`); a command that is not one
  of the plan (frames, pelvis, joint ranges, another plan's hash, not a plan file) is refused naming the file and
  the field; it records the tracker it was shaped on and is refused under another.
* A command equal to the plan gives the task exactly the plan's tracker window (so `tracker_command=None`, which
  reads the plan, is the task as before); `--g1.tracker-command` reaches the task config.
* The smoothing is zero-phase and the rate limit holds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from residual_data import ROOT, TRACKER_2026_12_21

PLAN = ROOT / "data" / "plans" / "box_lift.plan.npz"
TRACKER = TRACKER_2026_12_21  # the measured wrist errors below are its response.
DEMO = ROOT / "data" / "demos" / "box_lift.npz"


def test_shaping_brings_the_tracker_wrists_onto_the_plan(tmp_path):
    """One update on the first 100 control steps (the approach and the grasp, before the lift): the mean wrist
    error falls below 0.6 x the tracker's on the plan; the written command reproduces the shaped env."""
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.residual.shaping import ShapingConfig, save_tracker_command, shape_tracker_command

    cfg = g1_residual_config(str(DEMO), str(PLAN), tracker=str(TRACKER))
    command, rows = shape_tracker_command(cfg, ShapingConfig(iterations=1, steps=100), log=None)
    assert [r["iteration"] for r in rows] == [0, 1]
    assert rows[0]["wrist_err_cm"] > 8.0  # the tracker on the plan: ~9 cm over these steps (14.6 over the episode)
    assert rows[1]["wrist_err_cm"] < 0.6 * rows[0]["wrist_err_cm"]
    assert rows[1]["valid"] and rows[1]["correction_max_rad"] <= 0.8 + 1e-9
    meta = command.motion.meta["tracker_command"]
    assert meta["iteration"] == 1 and len(meta["history"]) == 2
    path = save_tracker_command(tmp_path / "box_lift.command.npz", command)
    env = G1ResidualEnv(dataclasses.replace(cfg, tracker_command=str(path)))
    plan_env = G1ResidualEnv(cfg)
    # The plan stays the target; the tracker is fed the command (it differs where the wrists were pulled).
    np.testing.assert_array_equal(np.asarray(env.ref_joint_pos), np.asarray(plan_env.ref_joint_pos))
    np.testing.assert_array_equal(np.asarray(env.ref_wrist_pos), np.asarray(plan_env.ref_wrist_pos))
    moved = np.abs(np.asarray(env.cmd_joint_pos) - np.asarray(plan_env.cmd_joint_pos)).max()
    assert moved > 0.1
    # The command answers one tracker's response: it records that tracker and is refused under another.
    from wbm.sim.env import EnvError
    from wbm.tracker.policy import TrackerPolicy, save_untrained_tracker

    assert meta["tracker_sha256"] == TrackerPolicy.load(TRACKER).weights_sha256
    other = save_untrained_tracker(tmp_path / "other_tracker")
    with pytest.raises(EnvError, match="shaped on another tracker"):
        G1ResidualEnv(dataclasses.replace(cfg, tracker=str(other), tracker_command=str(path)))


def test_the_shipped_command_names_the_tracker_it_was_shaped_on():
    """data/plans/box_lift.command.npz was shaped on the 2026-12-21 tracker (data/checkpoints/tracker_2026-12-21)."""
    from wbm.motion.plan import load_plan
    from wbm.tracker.policy import TrackerPolicy

    meta = load_plan(ROOT / "data" / "plans" / "box_lift.command.npz").motion.meta["tracker_command"]
    assert meta["tracker_sha256"] == TrackerPolicy.load(TRACKER).weights_sha256


def _plan():
    from wbm.motion.plan import load_plan

    return load_plan(PLAN)


def _check(command, plan=None):
    from wbm.residual.g1_reference import check_tracker_command

    check_tracker_command(command, _plan() if plan is None else plan, "cmd.npz", PLAN)


def test_malformed_commands_are_refused_naming_the_field(tmp_path):
    from robots.g1_dex3 import constants as c
    from wbm.motion.format import slice_motion
    from wbm.residual.g1_reference import ReferenceError, load_g1_reference
    from wbm.residual.g1_task import CONTROL_HZ
    from wbm.residual.shaping import command_from_plan, save_tracker_command

    plan = _plan()
    _check(plan)  # the plan itself is a command of itself
    short = dataclasses.replace(plan, motion=slice_motion(plan.motion, 0, plan.motion.num_frames - 1))
    with pytest.raises(ReferenceError, match=r"cmd\.npz: .*frames at .*expected the plan's"):
        _check(short)
    moved = dataclasses.replace(plan, motion=dataclasses.replace(plan.motion, root_pos=plan.motion.root_pos + [0.01, 0, 0]))
    with pytest.raises(ReferenceError, match=r"cmd\.npz: root_pos is 10\.0 mm from the plan's"):
        _check(moved)
    q = plan.motion.joint_pos.copy()
    q[40, c.BODY_JOINTS.index("left_elbow_joint")] = 3.0
    with pytest.raises(ReferenceError, match=r"cmd\.npz: joint_pos of left_elbow_joint is 3\.000 rad at frame 40, outside"):
        _check(command_from_plan(plan, q, {}))
    other = command_from_plan(plan, plan.motion.joint_pos, {"tracker_command": {"plan_sha256": "0" * 64}})
    with pytest.raises(ReferenceError, match=r"cmd\.npz: meta tracker_command\.plan_sha256 does not match"):
        _check(other)
    frame = dataclasses.replace(plan, world_from_robot_pos=plan.world_from_robot_pos + [0, 0.1, 0])
    with pytest.raises(ReferenceError, match=r"cmd\.npz: world_from_robot_pos"):
        _check(frame)
    # Not a plan file at all: the loader names the file.
    with pytest.raises(ReferenceError, match=r"tracker command: .*box_lift\.npz"):
        load_g1_reference(DEMO, PLAN, CONTROL_HZ, tracker_command=DEMO)
    # A valid plan file whose pelvis is not the plan's, written and read back: refused at load, naming the file.
    bad = save_tracker_command(tmp_path / "moved.command.npz", moved)
    with pytest.raises(ReferenceError, match=r"moved\.command\.npz: root_pos"):
        load_g1_reference(DEMO, PLAN, CONTROL_HZ, tracker_command=bad)


def test_command_round_trips_and_the_plan_as_command_is_the_plan(tmp_path):
    """A command written to a file reaches the task's arrays (the tracker's joints and anchor on the control grid);
    the plan written as its own command gives exactly the plan's tracker window."""
    from robots.g1_dex3 import constants as c
    from wbm.math.interp import resample_linear
    from wbm.residual.g1_reference import load_g1_reference, with_tracker_command
    from wbm.residual.g1_task import CONTROL_HZ
    from wbm.residual.shaping import command_from_plan, save_tracker_command
    from wbm.rewards.tracking import rot_error

    plan = _plan()
    base = load_g1_reference(DEMO, PLAN, CONTROL_HZ)
    assert base.command_joint_pos is None
    same = with_tracker_command(base, plan, PLAN, plan)
    for got, want in zip(same.tracker_command(), base.tracker_command()):
        np.testing.assert_allclose(got, want, atol=1e-6)
    q = plan.motion.joint_pos.copy()
    pitch = c.BODY_JOINTS.index("waist_pitch_joint")
    q[:, pitch] += 0.2  # lean the trunk 0.2 rad forward
    path = save_tracker_command(tmp_path / "lean.command.npz", command_from_plan(plan, q, {"note": "test"}))
    ref = load_g1_reference(DEMO, PLAN, CONTROL_HZ, tracker_command=path)
    assert ref.command_path == str(path)
    want = resample_linear(q, plan.motion.fps, CONTROL_HZ)
    np.testing.assert_allclose(ref.command_joint_pos, want, atol=1e-5)
    np.testing.assert_array_equal(ref.joint_pos, base.joint_pos)  # the plan is untouched
    # The anchor (the torso, whose origin sits on the waist joints) turns by the lean and stays where it was.
    np.testing.assert_allclose(ref.command_anchor_pos_w, base.anchor_pos_w, atol=1e-5)
    turn = rot_error(ref.command_anchor_quat_w, base.anchor_quat_w)
    np.testing.assert_allclose(turn, 0.2, atol=0.01)


def test_tracker_command_option_reaches_the_task(tmp_path):
    from wbm import cli
    from wbm.errors import UsageError
    from wbm.residual.g1_config import g1_config_from_dict, g1_config_to_dict, g1_residual_config

    f = tmp_path / "x.command.npz"
    f.write_bytes(b"")
    line = ["train", "residual", "--robot", "g1_dex3", "--demo", str(DEMO)]
    _, command = cli.parse([*line, "--g1.tracker-command", str(f)])
    command.check_options()
    task = command.task_config("cws", plan=str(PLAN))
    assert task.tracker_command == str(f)
    assert g1_config_from_dict(g1_config_to_dict(task)).tracker_command == str(f)  # saved with the run
    old = g1_config_to_dict(g1_residual_config(str(DEMO), str(PLAN)))
    old.pop("tracker_command")
    assert g1_config_from_dict(old).tracker_command is None  # a run saved before the field: the plan
    with pytest.raises(UsageError, match="tracker-command"):
        cli.parse([*line, "--g1.tracker-command", str(tmp_path / "missing.npz")])[1].check_options()


def test_smoothing_is_zero_phase_and_the_rate_limit_holds():
    from wbm.residual.shaping import rate_limited, smoothed

    fps = 30.0
    bump = np.zeros((91, 1))
    bump[40:51] = 0.5  # a 0.5 rad step up and down, symmetric about frame 45
    for y in (smoothed(bump, fps, 0.1), rate_limited(bump, fps, 2.0)):
        np.testing.assert_allclose(y[:, 0], y[::-1, 0], atol=1e-9)  # still symmetric: no lag
        assert 0.1 < y[45, 0] <= 0.5
    limited = rate_limited(bump, fps, 2.0)
    assert np.abs(np.diff(limited[:, 0])).max() <= 2.0 / fps + 1e-12
