"""Stepping in the hybrid planner (`PlannerConfig.stepping`, `wbm.motion.refine.WholeBodyRefiner.refine(feet=...)`)
and `wbm plan --stepping/--no-stepping`, on the shipped model."""

import math

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm import math as rot
from wbm.inpaint.planner import InpaintPlanner, planner_config
from wbm.motion import stepping
from wbm.motion.kinematics import body_poses, stand_target_poses
from wbm.motion.metrics import motion_metrics
from wbm.math import min_jerk


def _far_reach(x=0.9, num_frames=300, ramp=120):
    """Both wrists from rest to `x` m in front at chest height (z = 1.0 m), then held (as the IK's stepping test)."""
    p0, q0 = stand_target_poses()
    p1 = np.array([[x, 0.2, 1.0], [x, -0.2, 1.0]])
    s = min_jerk(np.arange(num_frames) / ramp)
    return p0[None] + s[:, None, None] * (p1 - p0)[None], np.broadcast_to(q0, (num_frames, 2, 4)).copy()


@pytest.fixture(scope="module")
def far_plans(shipped_planner):
    pos, quat = _far_reach()
    planted = InpaintPlanner(shipped_planner.model, planner_config(stepping=False))
    (m0,), (r0,) = planted.plan_batch_with_reports(pos[None], quat[None])
    (m1,), (r1,) = shipped_planner.plan_batch_with_reports(pos[None], quat[None])
    return pos, quat, (m0, r0), (m1, r1)


def test_without_stepping_the_far_target_stays_out_of_reach_and_is_reported(far_plans):
    _, _, (motion, report), _ = far_plans
    assert report.pos_err[-1].max() > 0.2 and report.unreachable[-30:].all()  # measured 25 cm
    assert report.footsteps == () and "footsteps" not in motion.meta and "frames" in report.describe()


def test_the_hybrid_steps_to_a_far_target_and_reaches_it(far_plans):
    pos, quat, _, (motion, report) = far_plans
    assert report.pos_err[-30:].max() < 0.02  # reached once the steps are done (measured 1.2 mm)
    steps = report.footsteps
    assert len(steps) >= 2 and [s.side for s in steps[1:]] == [1 - s.side for s in steps[:-1]]
    assert max(s.length for s in steps) <= stepping.stepping_config().max_step_m + 1e-9
    assert motion.meta["footsteps"] == [s.to_json() for s in steps] and "footsteps" in report.describe()
    m = motion_metrics(motion, pos, quat)
    assert m["joint_vel_violations"] == 0 and m["joint_limit_violation_frac"] == 0.0
    feet_pos, feet_quat = body_poses(motion, c.FOOT_BODIES)
    slide = stepping.stance_slide(feet_pos, steps, motion.fps)
    assert slide.max() < 1e-3, slide  # no sliding of a stance foot (measured 0.4 mm)
    # The support (and the pelvis with it) moved toward the targets; the feet end flat on the ground, on the footsteps.
    assert feet_pos[-1, :, 0].mean() - feet_pos[0, :, 0].mean() > 0.3 and motion.root_pos[-1, 0] > 0.3
    final = {s.side: s.end for s in steps}  # each foot's last footstep
    np.testing.assert_allclose(feet_pos[-1, :, :2], [final[0][:2], final[1][:2]], atol=2e-3)
    _, ankle_z = stepping.stand_feet()
    np.testing.assert_allclose(feet_pos[-1, :, 2], ankle_z, atol=1e-3)
    np.testing.assert_allclose(rot.quat_rotate(feet_quat[-1], np.array([0.0, 0, 1.0]))[:, 2], 1.0, atol=1e-4)


def test_the_pelvis_prior_is_carried_with_the_feet():
    """`carry_with_body`: the rigid motion taking body[0] to body[t]; identity for a still body."""
    T = 4
    root_pos = np.array([[0.1, 0.0, 0.8]] * T)
    root_quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    body = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, math.pi / 2]])
    p, q = stepping.carry_with_body(root_pos, root_quat, body)
    np.testing.assert_allclose(p[:2], root_pos[:2], atol=1e-12)
    np.testing.assert_allclose(p[2], [0.6, 0.0, 0.8], atol=1e-12)
    np.testing.assert_allclose(p[3], [0.5, 0.1, 0.8], atol=1e-12)  # turned a quarter about the body's origin
    np.testing.assert_allclose(q[3], [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], atol=1e-12)


def test_a_side_reach_the_planted_feet_reach_takes_no_steps(shipped_planner):
    """The side-reach probe (right wrist 0.58 m out to the side) is within the hand's reach from its shoulder
    (`hand_reach_radius_m`), so the trigger is quiet; the rule before it (either wrist within `reach_radius_m` of the
    support centre) fired, and a hybrid with that rule, whose planted plan reaches the probe, still plans exactly
    what it plans without stepping."""
    from wbm.motion.probes import probe_targets

    pos, quat = probe_targets("side_reach")
    feet0, _ = stepping.stand_feet()
    old_rule = stepping.stepping_config(hand_reach_radius_m=stepping.stepping_config().reach_radius_m,
                                        shoulder_offset_m=0.0)

    def fires(cfg):
        try:
            return bool(stepping.plan_footsteps(pos, 30.0, feet0, cfg))
        except ValueError:  # steps that do not fit in the clip: the trigger fired too
            return True

    assert not fires(stepping.stepping_config()) and fires(old_rule)
    planner = InpaintPlanner(shipped_planner.model, planner_config(stepping_config=old_rule))
    (m1,), (r1,) = planner.plan_batch_with_reports(pos[None], quat[None])
    m0 = InpaintPlanner(shipped_planner.model, planner_config(stepping=False)).plan_batch(pos[None], quat[None])[0]
    assert not r1.unreachable.any() and r1.footsteps == () and r1.stepping_note == ""
    assert "footsteps" not in m1.meta and "stepping_note" not in m1.meta
    np.testing.assert_array_equal(m1.joint_pos, m0.joint_pos)
    np.testing.assert_array_equal(m1.root_pos, m0.root_pos)


HELD_OUT = ("0006_handover", "0148_lift", "0449_turn", "0485_full_reach", "0487_lunge_reach")


def test_demos_and_held_out_clips_plan_the_same_with_stepping_on(shipped_planner):
    """No step is needed on the shipped demos and the held-out clips (turns and lunges included): identical plans."""
    from wbm.inpaint.planner import plan_from_demo
    from wbm.motion.format import load_motion
    from wbm.motion.loaders import is_held_out

    from inpaint_data import MOTIONS, REPO

    off = InpaintPlanner(shipped_planner.model, planner_config(stepping=False))
    for name in ("box_lift", "pour", "lid_open_close"):
        path = REPO / "data" / "demos" / f"{name}.npz"
        a, b = plan_from_demo(path, shipped_planner).motion, plan_from_demo(path, off).motion
        np.testing.assert_array_equal(a.joint_pos, b.joint_pos)
        np.testing.assert_array_equal(a.root_pos, b.root_pos)
        assert "footsteps" not in a.meta
    assert all(is_held_out(n, 0.1) for n in HELD_OUT)
    for name in HELD_OUT:
        clip = load_motion(MOTIONS / f"{name}.npz")
        pos, quat = body_poses(clip, c.WRIST_BODIES)
        a, b = shipped_planner.plan_batch(pos[None], quat[None])[0], off.plan_batch(pos[None], quat[None])[0]
        np.testing.assert_array_equal(a.joint_pos, b.joint_pos, err_msg=name)
        np.testing.assert_array_equal(a.root_pos, b.root_pos, err_msg=name)


def _write_far_demo(path, num_frames=210):
    """A demo-like input whose wrists reach an object placed so that `--standoff 0.85` puts it out of reach."""
    from wbm.demo.format import Demo, save_demo
    from wbm.geometry.spec import ObjectSpec, PartSpec

    rest = np.array([[0.2, 0.2, 0.9], [0.2, -0.2, 0.9]])
    grasp = np.array([[0.42, 0.16, 0.95], [0.42, -0.16, 0.95]])
    s = min_jerk(np.arange(num_frames) / 60)
    wrist_pos = rest[None] + s[:, None, None] * (grasp - rest)[None]
    q = np.stack([rot.quat_from_rotvec(np.array([-math.pi / 2, 0, 0])), rot.quat_from_rotvec(np.array([math.pi / 2, 0, 0]))])
    K, C = 1, 2
    normal = np.zeros((num_frames, 2, K, C, 3))
    normal[..., 2] = -1.0
    save_demo(Demo(
        fps=30.0, wrist_pos=wrist_pos, wrist_quat=np.tile(q, (num_frames, 1, 1)),
        keypoints=np.repeat(wrist_pos[:, :, None], 21, axis=2) + 0.01 * np.arange(21)[None, None, :, None],
        object_pos=np.tile([[[0.5, 0.0, 0.95]]], (num_frames, 1, 1)),
        object_quat=np.tile([[[1.0, 0.0, 0.0, 0.0]]], (num_frames, 1, 1)),
        objects=(ObjectSpec("cup", (PartSpec("cup", "cylinder", (0.04, 0.05), 0.2),)),),
        contact_pos=np.zeros((num_frames, 2, K, C, 3)), contact_normal=normal,
        contact_mask=np.arange(num_frames)[:, None, None, None] >= np.full((1, 2, K, C), 60), source="test", dataset="tiny", license="CC0",
    ), path)


@pytest.mark.parametrize("planner", ["inpaint", "ik"])
def test_wbm_plan_steps_by_default_and_not_with_no_stepping(tmp_path, capsys, planner):
    from wbm.cli import main
    from wbm.motion.plan import load_plan

    demo = tmp_path / "far.npz"
    _write_far_demo(demo)
    main(["plan", str(demo), "--planner", planner, "--standoff", "0.85", "--out", str(tmp_path / "on.npz")])
    out = capsys.readouterr().out
    on = load_plan(tmp_path / "on.npz")
    steps = on.motion.meta["footsteps"]
    assert len(steps) >= 2 and f"stepping: {len(steps)} footsteps" in out
    assert on.planner_settings["stepping"] is True
    assert on.wrist_pos_err[-20:].max() < 0.02 and not on.unreachable[-20:].any()
    main(["plan", str(demo), "--planner", planner, "--standoff", "0.85", "--no-stepping", "--out", str(tmp_path / "off.npz")])
    out = capsys.readouterr().out
    off = load_plan(tmp_path / "off.npz")
    assert "footsteps" not in off.motion.meta and "stepping:" not in out and off.planner_settings["stepping"] is False
    assert off.unreachable[-20:].all() and off.wrist_pos_err[-1].max() > 0.05
