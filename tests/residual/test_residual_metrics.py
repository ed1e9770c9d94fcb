"""Evaluation metrics against hand-computed values (pure numpy, no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbm.residual import metrics as M


def _quat_z(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def _still(E: int, T: int, K: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.zeros((E, T, K, 3))
    quat = np.zeros((E, T, K, 4))
    quat[..., 0] = 1.0
    return pos, quat


def test_object_errors_hand_computed():
    pos_err, rot_err = M.object_errors(
        np.array([[3.0, 4.0, 0.0]]), _quat_z(0.3)[None], np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]])
    )
    assert pos_err[0] == pytest.approx(5.0)
    assert rot_err[0] == pytest.approx(0.3, abs=1e-9)
    # q and -q are the same rotation.
    _, r = M.object_errors(np.zeros((1, 3)), -_quat_z(0.3)[None], np.zeros((1, 3)), _quat_z(0.3)[None])
    assert r[0] == pytest.approx(0.0, abs=1e-6)


def test_completion_ratio_is_the_fraction_of_rollouts_that_succeed():
    # Paper sec. 5: a rollout succeeds if it reaches the end with no object-centric failure; a task's
    # completion ratio is the fraction of its rollouts that succeed; the task succeeds above 0.7.
    E, T = 3, 10
    pos_err = np.zeros((E, T, 1))
    rot_err = np.zeros((E, T, 1))
    pos_err[1, 6:] = 0.2  # fails (> 15 cm) from frame 6
    rot_err[2, 8] = math.radians(41.0)  # one frame beyond 40 deg, at frame 8 (then recovers: still a failure)
    ok = M.rollout_success(pos_err, rot_err)
    np.testing.assert_array_equal(ok, [True, False, False])
    ratio = M.completion_ratio(ok)
    assert ratio == pytest.approx(1 / 3)  # the old per-episode frame fraction averaged 0.8 and "passed" 2 of 3
    assert not M.task_success(ratio)
    assert M.task_success(M.completion_ratio([True] * 8 + [False] * 2))  # 0.8 > 0.7
    assert not M.task_success(M.completion_ratio([True] * 7 + [False] * 3))  # 0.7 is not > 0.7
    # The frame fraction is kept under its own name.
    np.testing.assert_allclose(M.frames_before_failure(pos_err, rot_err), [1.0, 0.6, 0.8])
    # Just below the thresholds never fails.
    assert M.rollout_success(np.full((1, T, 1), 0.149), np.full((1, T, 1), math.radians(39.9)))[0]
    # A non-finite frame fails like an error beyond the threshold.
    valid = np.ones((1, T), bool)
    valid[0, 5:] = False
    assert not M.rollout_success(np.zeros((1, T, 1)), np.zeros((1, T, 1)), valid)[0]
    assert M.frames_before_failure(np.zeros((1, T, 1)), np.zeros((1, T, 1)), valid)[0] == pytest.approx(0.5)
    # A rollout cut before the end of the reference has not succeeded.
    assert not M.rollout_success(np.zeros((1, T, 1)), np.zeros((1, T, 1)), reached_end=False)[0]
    s = M.summarize(*_still(2, T, 1), *_still(2, T, 1), np.zeros((1, 1, 3)), root_parts=[0], reference_frames=T + 5)
    assert s["completion_ratio"] == 0.0 and s["task_success"] == 0.0 and not s["reached_end"]


def test_add_translation_and_rotation():
    pts = np.array([[[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [-0.1, 0.0, 0.0]]])  # (K=1, P=3, 3), radius 0.1 in xy
    pos, quat = _still(1, 2, 1)
    ref_pos, ref_quat = _still(1, 2, 1)
    pos[0, 0, 0] = [0.03, 0.0, 0.04]  # frame 0: translated by 5 cm
    quat[0, 1, 0] = _quat_z(math.pi)  # frame 1: turned half a circle: every point moves 0.2
    add = M.add_per_frame(pts, pos, quat, ref_pos, ref_quat)
    np.testing.assert_allclose(add[0, :, 0], [0.05, 0.2], atol=1e-12)


def test_add_auc_hand_computed():
    add = np.array([0.005, 0.025, 0.055, 0.2]).reshape(1, 4, 1)
    auc, acc = M.add_auc(add)
    # accuracy at 0.01..0.09: 1/4, 1/4, 2/4, 2/4, 2/4, 3/4, 3/4, 3/4, 3/4; trapezoid with step 1/8.
    np.testing.assert_allclose(acc[0], [0.25, 0.25, 0.5, 0.5, 0.5, 0.75, 0.75, 0.75, 0.75])
    assert auc == pytest.approx(0.5625)
    # Perfect tracking: AUC 1; everything beyond 9 cm: 0; parts are averaged.
    two = np.concatenate([np.zeros((1, 4, 1)), np.full((1, 4, 1), 0.5)], axis=-1)
    assert M.add_auc(two)[0] == pytest.approx(0.5)
    # Invalid frames count as inaccurate.
    valid = np.array([[True, True, False, False]])
    assert M.add_auc(np.zeros((1, 4, 1)), valid)[0] == pytest.approx(0.5)


def test_sp_and_mp_success():
    T = 5
    pos_err = np.zeros((2, T, 1))
    rot_err = np.zeros((2, T, 1))
    pos_err[0] = 0.05  # SP: 5 cm <= 10 cm passes; MP: 5 cm >= 3 cm fails
    pos_err[1] = 0.02
    rot_err[1] = 0.4  # 23 deg: SP (<= 0.5 rad) and MP (< 30 deg) pass
    assert M.sp_success(pos_err, rot_err) == pytest.approx(1.0)
    assert M.mp_success(pos_err, rot_err) == pytest.approx(0.5)
    # Every part must pass: a second part at 12 cm fails SP for that episode.
    pos2 = np.concatenate([pos_err, np.full((2, T, 1), 0.12)], axis=-1)
    rot2 = np.concatenate([rot_err, np.zeros((2, T, 1))], axis=-1)
    assert M.sp_success(pos2, rot2) == 0.0
    # The mean is over the trajectory: one bad frame among good ones can pass.
    pos3 = np.zeros((1, T, 1))
    pos3[0, 0] = 0.4  # mean 8 cm
    assert M.sp_success(pos3, np.zeros((1, T, 1))) == 1.0


def test_jpe_rpe_mppe_hand_computed():
    E, T = 1, 4
    assert M.joint_position_error_deg(np.full((E, T, 1), 0.1), np.zeros((E, T, 1))) == pytest.approx(math.degrees(0.1))
    assert M.joint_position_error_deg(np.zeros((E, T, 0)), np.zeros((E, T, 0))) is None
    # Two objects; the second sits (3, 4, 0) cm off its reference relative to the first.
    root = np.zeros((E, T, 2, 3))
    ref = np.zeros((E, T, 2, 3))
    root[:, :, 1] = [0.03, 0.04, 0.0]
    assert M.relative_position_error_cm(root, ref) == pytest.approx(5.0)
    # Moving both together leaves the relative error 0; frames select the interaction phase.
    root2 = root.copy()
    root2[:, :2] = 0.1
    assert M.relative_position_error_cm(root2, ref, frames=np.array([True, True, False, False])) == pytest.approx(0.0)
    assert M.relative_position_error_cm(root[:, :, :1], ref[:, :, :1]) is None
    # MPPE: a 2 cm shift moves all 6 keypoints 2 cm; a z rotation by theta moves the 4 in-plane
    # keypoints by the chord 2 r sin(theta / 2) and not the 2 on the axis: mean 4/6 of the chord.
    pos, quat = _still(E, T, 2)
    rpos, rquat = _still(E, T, 2)
    pos[0, :, 0] = [0.02, 0.0, 0.0]
    assert M.mean_per_part_position_error_cm(pos, quat, rpos, rquat) == pytest.approx(2.0)
    theta = 0.5
    pos, quat = _still(E, T, 2)
    quat[0, :, 1] = _quat_z(theta)
    chord = 2 * 0.05 * math.sin(theta / 2)
    assert M.mean_per_part_position_error_cm(pos, quat, rpos, rquat) == pytest.approx(100 * chord * 4 / 6)  # max over parts


def test_summarize_perfect_and_failed_episode():
    E, T, K = 2, 6, 1
    pos, quat = _still(E, T, K)
    ref_pos, ref_quat = _still(E, T, K)
    pos[1, 3:] = [0.5, 0.0, 0.0]  # episode 1 drops the object at frame 3
    pts = np.array([[[0.05, 0.0, 0.0], [0.0, 0.05, 0.0]]])
    s = M.summarize(pos, quat, ref_pos, ref_quat, pts, root_parts=[0])
    assert s["completion_ratio"] == pytest.approx(0.5) and s["rollout_successes"] == 1 and s["reached_end"]
    assert s["task_success"] == 0.0  # 0.5 is not > 0.7
    assert s["frames_before_failure"] == pytest.approx((1.0 + 0.5) / 2)
    assert s["add_auc"] == pytest.approx(0.75)  # 9 of 12 (episode, frame) pairs exact, 3 far off
    assert s["mp_sr"] == pytest.approx(0.5) and s["sp_sr"] == pytest.approx(0.5)
    assert s["rpe_cm"] is None and s["jpe_deg"] is None


def test_a_half_lift_completes_by_the_paper_rule_and_the_rise_tells_it_apart():
    """The box of the second G1 GPU run: the reference lifts 15 cm, the rollout 7 cm and tilts 30 deg. Every
    frame is within 15 cm / 40 deg, so the rollout 'succeeds'; the rise (7 of 15 cm) and the largest rotation
    error say what it did. A frame made invalid is left out of both."""
    T = 50
    lift = 0.15 * np.sin(np.linspace(0.0, np.pi, T))  # the reference: up 15 cm and down
    ref_pos = np.zeros((1, T, 1, 3))
    ref_pos[0, :, 0, 2] = 0.8 + lift
    pos = ref_pos.copy()
    pos[0, :, 0, 2] = 0.8 + 7.0 / 15.0 * lift
    tilt = np.radians(30.0) * np.sin(np.linspace(0.0, np.pi, T))
    quat = np.zeros((1, T, 1, 4))
    quat[0, :, 0, 0], quat[0, :, 0, 1] = np.cos(tilt / 2), np.sin(tilt / 2)
    ref_quat = np.zeros_like(quat)
    ref_quat[..., 0] = 1.0
    s = M.summarize(pos, quat, ref_pos, ref_quat, np.zeros((1, 1, 3)), root_parts=[0])
    assert s["completion_ratio"] == 1.0
    assert s["object_rise_cm"] == pytest.approx(7.0, abs=0.05)
    assert s["ref_object_rise_cm"] == pytest.approx(15.0, abs=0.05)
    assert s["max_rot_err_deg"] == pytest.approx(30.0, abs=0.1)
    valid = np.ones((1, T), bool)
    valid[0, T // 2] = False  # the highest, most tilted frame
    s = M.summarize(pos, quat, ref_pos, ref_quat, np.zeros((1, 1, 3)), root_parts=[0], valid=valid)
    assert s["object_rise_cm"] < 7.0 and s["max_rot_err_deg"] < 30.0
    assert s["completion_ratio"] == 0.0  # an invalid frame fails the rollout
