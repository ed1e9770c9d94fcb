"""Graceful degradation of the whole-body IK: an infeasible hard COM constraint is re-solved
soft and reported instead of freezing the pose."""

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.motion import stepping
from wbm.motion.ik import WholeBodyIK, ik_config
from wbm.motion.kinematics import body_poses, stand_target_poses

NUM_FRAMES = 120


def _side_step_without_a_com_shift():
    """Wrists at rest; the right foot steps 30 cm out to the side (lift at 1.0 s, land at
    1.55 s) with no COM target: the COM must be over the left foot the moment the right one
    lifts, which the legs cannot reach with the feet hard (as in retargeted human stepping,
    where the COM is rarely over the stance foot)."""
    p0, q0 = stand_target_poses()
    feet, ankle_z = stepping.stand_feet()
    step = stepping.Footstep(1, 1.0, 1.55, tuple(feet[1]), (feet[1][0], feet[1][1] - 0.3, 0.0), 0.05)
    tr = stepping.render_footsteps([step], feet, ankle_z, np.zeros(2), NUM_FRAMES, 30.0, stepping.StepTiming())
    pos = np.broadcast_to(p0, (NUM_FRAMES, 2, 3)).copy()
    quat = np.broadcast_to(q0, (NUM_FRAMES, 2, 4)).copy()
    return pos, quat, tr


def _plan(mode):
    pos, quat, tr = _side_step_without_a_com_shift()
    ik = WholeBodyIK(ik_config(on_unreachable="report", com_constraint=mode))
    return ik.plan(pos, quat, 30.0, foot_pos=tr.foot_pos, foot_quat=tr.foot_quat), tr


def test_hard_com_freezes_the_pose_on_the_side_step():
    # Today's behaviour (com_constraint="hard", the only one before): most frames infeasible, the
    # previous configuration kept, so the foot never follows its target (measured: 81 of 120).
    res, tr = _plan("hard")
    rep = res.report
    assert rep.qp_failed.sum() > 60 and not rep.com_soft.any()
    frozen = np.abs(np.diff(res.motion.joint_pos, axis=0)).max(axis=1) == 0.0
    assert frozen.sum() >= rep.qp_failed.sum() - 1
    feet = body_poses(res.motion, c.FOOT_BODIES)[0]
    assert np.abs(feet - tr.foot_pos).max() > 0.1


def test_hard_then_soft_never_freezes_and_reports_the_com_violation():
    res, tr = _plan("hard_then_soft")
    rep = res.report
    assert not rep.qp_failed.any()  # no frozen frame
    assert not (np.abs(np.diff(res.motion.joint_pos, axis=0)).max(axis=1) == 0.0).any()
    # Soft only where the hard QP is infeasible (a few frames at lift-off), reported with the violation.
    assert 0 < rep.com_soft.sum() < 20
    assert rep.com_outside.any() and rep.com_margin.min() < -0.01
    s = rep.summary()
    assert s["num_com_soft"] == int(rep.com_soft.sum()) and s["num_com_outside"] == int(rep.com_outside.sum())
    assert s["com_violation_max_m"] == -rep.com_margin.min()
    assert "COM soft" in rep.describe() and not rep.ok
    # The foot follows its target and the wrists keep tracking (frozen, they would not).
    feet = body_poses(res.motion, c.FOOT_BODIES)[0]
    assert np.abs(feet - tr.foot_pos).max() < 0.04
    assert rep.pos_err[-30:].max() < 0.02
    hard = _plan("hard")[0].report
    assert rep.pos_err.max() <= hard.pos_err.max() + 1e-3


def test_soft_com_mode_marks_every_frame_and_library_ik_stays_hard():
    from wbm.motion.synth import _worker_ik

    assert _worker_ik().config.com_constraint == "hard"
    pos, quat, _ = _side_step_without_a_com_shift()
    rep = WholeBodyIK(ik_config(on_unreachable="report", com_constraint="soft", self_collisions=False)).plan(pos[:10], quat[:10], 30.0).report
    assert rep.com_soft.all() and rep.ok  # planted feet, rest wrists: soft everywhere, COM inside
