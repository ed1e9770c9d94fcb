"""The hybrid planner (network + `wbm.motion.refine`, the default of `InpaintPlanner`) on the shipped model."""

import dataclasses

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.inpaint.planner import InpaintPlanner, planner_config
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import motion_metrics
from wbm.motion.probes import probe_targets


@pytest.fixture(scope="module")
def tpose_plans(shipped_planner):
    """T-pose probe (196 frames): the IK's reached frames and the plans of the hybrid, the raw network and the
    old arm refinement."""
    from wbm.motion.ik import WholeBodyIK, ik_config

    pos, quat = probe_targets("tpose")
    ik = WholeBodyIK(ik_config(on_unreachable="report")).plan(pos, quat, 30.0)
    reached = ~(ik.report.unreachable | ik.report.qp_failed)
    (hybrid,), (report,) = shipped_planner.plan_batch_with_reports(pos[None], quat[None])
    plans = {"hybrid": hybrid, "ik": ik.motion}
    for refine in ("none", "arms"):
        plans[refine] = InpaintPlanner(shipped_planner.model, planner_config(refine=refine)).plan_batch(pos[None], quat[None])[0]
    return pos, quat, reached, plans, report


def _reached_err(motion, pos, reached):
    wrist, _ = body_poses(motion, c.WRIST_BODIES)
    return np.linalg.norm(wrist - pos, axis=-1)[reached]  # (R, 2)


def test_the_default_is_the_wholebody_refinement(shipped_planner):
    assert shipped_planner.config.refine == "wholebody" and planner_config().refine == "wholebody"


def test_the_hybrid_reaches_the_tpose_probe_where_the_ik_does(tpose_plans):
    """The issue's bounds (mean <= 2 cm, max <= 5 cm on the frames the IK reaches). Measured on the shipped model
    (trained before the coverage programs): raw network 33.7 cm mean (44 cm max) off the T-pose, the old default
    (arm DLS) 20.5 cm mean, 42.7 cm max, so it fails them; the hybrid 0.43 / 0.54 cm (the IK reaches all 196
    frames). The raw network's error is not bounded here: a model retrained on the coverage library may well
    reach the T-pose itself (`tests/motion/test_motion_refine.py` closes a 36 cm gap from a standing prior)."""
    pos, quat, reached, plans, _ = tpose_plans
    assert reached.sum() > 150
    err = {k: _reached_err(m, pos, reached) for k, m in plans.items()}
    assert err["hybrid"].mean() < 0.02 and err["hybrid"].max() < 0.05, (err["hybrid"].mean(), err["hybrid"].max())
    assert err["hybrid"].mean() <= err["none"].mean() and err["hybrid"].mean() <= err["arms"].mean()


def test_the_hybrid_stays_within_the_limits_and_keeps_its_feet(tpose_plans):
    pos, quat, _, plans, _ = tpose_plans
    m = motion_metrics(plans["hybrid"], pos, quat)
    assert m["joint_vel_violations"] == 0 and m["joint_limit_violation_frac"] == 0.0
    assert m["foot_slide_max_cm_per_frame"] < 0.01 and m["com_outside_frac"] == 0.0
    raw = motion_metrics(plans["none"], pos, quat)
    assert m["joint_jerk_mean_abs_rad_s3"] < raw["joint_jerk_mean_abs_rad_s3"]  # no rougher than the network


@pytest.fixture(scope="module")
def probe_plans(shipped_planner):
    """Every probe: the hybrid's and the IK's plans (`wbm eval plan --probes`' code paths)."""
    from wbm.motion.ik import WholeBodyIK, ik_config
    from wbm.motion.probes import PROBE_NAMES

    ik = WholeBodyIK(ik_config(on_unreachable="report"))
    out = {}
    for name in PROBE_NAMES:
        pos, quat = probe_targets(name)
        out[name] = (pos, quat, shipped_planner.plan_batch(pos[None], quat[None])[0], ik.plan(pos, quat, 30.0).motion)
    return out


@pytest.mark.parametrize("name", ["tpose", "overhead", "side_reach"])
def test_the_hybrid_is_no_jerkier_than_the_ik_on_the_probes(probe_plans, name):
    """Issue 19's bound. Measured: hybrid 0.58 / 1.99 / 0.64 rad/s^3 against the IK's 0.61 / 4.26 / 0.66 (T-pose /
    overhead / side reach); with the prior smoothed by a fixed 3 frames (before) 1.86 / 4.69 / 1.15. The wrists
    stay within the bounds (<= 0.25 cm max) and the velocity limits hold."""
    pos, quat, hybrid, ik = probe_plans[name]
    m, m_ik = motion_metrics(hybrid, pos, quat), motion_metrics(ik, pos, quat)
    assert m["joint_jerk_mean_abs_rad_s3"] <= m_ik["joint_jerk_mean_abs_rad_s3"], (m["joint_jerk_mean_abs_rad_s3"],
                                                                                 m_ik["joint_jerk_mean_abs_rad_s3"])
    assert m["joint_vel_violations"] == 0 and m["wrist_pos_err_mean_m"] < 0.02 and m["wrist_pos_err_max_m"] < 0.05


def test_a_held_posture_holds_without_jerk(probe_plans):
    """T-pose probe, the hold (frames 60-195, targets still from frame 45): the network's posture drifts
    (0.5-2 Hz; knees 5 cm, shoulders 0.1 rad peak to peak), which a fixed 3-frame smoothing let through (hold jerk
    0.87 rad/s^3; the IK 0.003); with the prior's smoothing widened on held targets 0.03 (what is left drifts
    below ~0.2 Hz: the knees still 0.06 rad over the 4.5 s)."""
    pos, quat, hybrid, _ = probe_plans["tpose"]
    jerk = np.abs(np.diff(hybrid.joint_pos[60:], n=3, axis=0)) * hybrid.fps**3
    assert jerk.mean() < 0.1, jerk.mean()


def test_the_report_gives_the_per_frame_errors_of_the_plan(shipped_planner, tpose_plans):
    pos, quat, _, plans, report = tpose_plans
    pos_err, rot_err = shipped_planner.wrist_errors(plans["hybrid"], pos, quat)
    assert report.pos_err.shape == (len(pos), 2)
    np.testing.assert_allclose(report.pos_err, pos_err, atol=2e-4)
    np.testing.assert_allclose(report.rot_err, rot_err, atol=2e-3)
    assert not report.unreachable.any() and "on 0 of 196 frames" in report.describe()


def test_unreachable_frames_are_reported_by_the_planner(shipped_planner):
    """Targets 1 m above the standing wrists from frame 45 on: the report flags those frames, none hidden.

    (Above, not ahead: since the planner walks, targets 1 m ahead are reached by stepping toward them.)"""
    pos, quat = probe_targets("tpose")
    far = pos.copy()
    far[45:] = pos[0] + np.array([0.0, 0.0, 1.0])
    quat = np.repeat(quat[:1], len(pos), 0)
    (motion,), (report,) = shipped_planner.plan_batch_with_reports(far[None], quat[None])
    assert report.unreachable[60:].all() and report.pos_err[60:].min() > 0.2
    assert motion_metrics(motion)["joint_vel_violations"] == 0
    assert "frames" in report.describe() and str(len(pos)) in report.describe()


def test_raw_and_arms_are_the_model_without_the_wholebody_refinement(shipped_planner):
    pos, quat = probe_targets("side_reach")
    pos, quat = pos[:64], quat[:64]
    none = InpaintPlanner(shipped_planner.model, planner_config(refine="none"))
    arms0 = InpaintPlanner(shipped_planner.model, planner_config(refine="arms", refine_iters=0))
    a, b = none.plan_batch(pos[None], quat[None])[0], arms0.plan_batch(pos[None], quat[None])[0]
    np.testing.assert_array_equal(a.joint_pos, b.joint_pos)
    assert none.plan_batch_with_reports(pos[None], quat[None])[1] == [None]
    hyb = shipped_planner.plan_batch(pos[None], quat[None])[0]
    assert not np.allclose(hyb.joint_pos, a.joint_pos, atol=1e-3)
    assert dataclasses.asdict(shipped_planner.config)["wholebody"]["iterations"] == 1
