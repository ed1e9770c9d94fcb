"""Evaluation metrics of object-tracking rollouts, as pure numpy functions of trajectories.

Definitions: `shared/facts/reference_numbers.md`, "Evaluation metrics" and
"success (paper)". Shapes: E episodes, T frames, K object parts, O objects,
A hinges, P surface points. Positions in m, quaternions wxyz. `valid (E, T)`
marks frames whose state is finite (a frame after a simulator failure is not
valid: it fails the success tests and counts as inaccurate in ADD; the mean
errors JPE, RPE and MPPE average over valid frames only).

| metric | definition here |
|---|---|
| rollout success | an episode succeeds when it runs to the end of the reference with no failing frame; a frame fails when any part is > 15 cm or > 40 deg from its reference (or is not valid) (paper sec. 5) |
| completion ratio | the fraction of a task's rollouts that succeed (paper sec. 5) |
| task success | completion ratio > 0.7 (paper sec. 5; the headline success rate is the fraction of tasks that succeed) |
| frames before failure | per episode, frames before the first failing frame / T, mean over episodes (not a paper metric: a diagnostic of how far failed rollouts get) |
| ADD-AUC | ADD per (episode, frame, part) = mean over P surface points of the distance between the point under the achieved and the reference pose; accuracy(t) = fraction of (episode, frame) with ADD < t, t = 0.01 ... 0.09 m; AUC = trapezoid of accuracy over the thresholds mapped onto [0, 1]; mean over parts |
| SP-SR | per episode, the trajectory-mean position error <= 0.1 m and rotation error <= 0.5 rad, for every part |
| MP-SR | per episode, the frame-averaged position error < 3 cm and rotation error < 30 deg, for every part |
| JPE | mean absolute hinge angle error, degrees |
| RPE | mean over object pairs (i < j) of `||(p_j - p_i) - (p_j^ref - p_i^ref)||` of the objects' root parts, cm, over the demo's interaction frames when it marks any, else all frames |
| MPPE | 6 keypoints at +-5 cm along each part axis: per frame, the mean keypoint distance of each part, max over parts; mean over frames and episodes, cm |
| rise / reference rise | per episode, the highest the objects' root parts get above their first frame (world z, max over valid frames and objects), mean over episodes, cm; the same of the reference (not a paper metric: a lift that gets halfway never leaves 15 cm of a 15 cm reference lift, so completion alone cannot tell it from a lift) |
| max rotation error | per episode, the largest part rotation error over valid frames, mean over episodes, deg (what the 40-deg rule trips on) |

SP-SR and MP-SR take every *part* (an articulated object's base and lid
both count), the strict reading of "for every object".
"""

from __future__ import annotations

import math

import numpy as np

from wbm.math import quat_to_matrix

ADD_THRESHOLDS = tuple(round(0.01 * i, 2) for i in range(1, 10))  # m
FAIL_POS = 0.15  # m
FAIL_ROT = math.radians(40.0)
SUCCESS_COMPLETION = 0.7
SP_POS, SP_ROT = 0.1, 0.5
MP_POS, MP_ROT = 0.03, math.radians(30.0)
MPPE_OFFSET = 0.05  # m


def _unit(q: np.ndarray) -> np.ndarray:
    """Quaternions renormalized in float64 (rollouts store float32)."""
    q = np.asarray(q, np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _valid(valid, shape) -> np.ndarray:
    return np.ones(shape, bool) if valid is None else np.asarray(valid, bool)


def object_errors(pos, quat, ref_pos, ref_quat) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and geodesic rotation error (rad), `(..., K)` each, from `(..., K, 3)`, `(..., K, 4)`."""
    pos_err = np.linalg.norm(np.asarray(pos, np.float64) - np.asarray(ref_pos, np.float64), axis=-1)
    q, r = np.asarray(quat, np.float64), np.asarray(ref_quat, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    dot = np.clip(np.abs(np.sum(q * r, axis=-1)), 0.0, 1.0)
    return pos_err, 2.0 * np.arccos(dot)


def frame_failed(pos_err, rot_err, valid=None, pos_thresh: float = FAIL_POS, rot_thresh: float = FAIL_ROT) -> np.ndarray:
    """`(E, T)` bool: any part beyond the thresholds, or the frame is not valid. Inputs `(E, T, K)`."""
    pos_err, rot_err = np.asarray(pos_err), np.asarray(rot_err)
    bad = np.any((pos_err > pos_thresh) | (rot_err > rot_thresh) | ~np.isfinite(pos_err) | ~np.isfinite(rot_err), axis=-1)
    return bad | ~_valid(valid, bad.shape)


def frames_before_failure(pos_err, rot_err, valid=None, pos_thresh: float = FAIL_POS, rot_thresh: float = FAIL_ROT) -> np.ndarray:
    """`(E,)` frames before the first failing frame, divided by T (1 when none fails). Inputs `(E, T, K)`.

    Not the paper's completion ratio (`completion_ratio`): a diagnostic of how far each rollout gets.
    """
    failed = frame_failed(pos_err, rot_err, valid, pos_thresh, rot_thresh)  # (E, T)
    T = failed.shape[1]
    first = np.where(np.any(failed, axis=1), np.argmax(failed, axis=1), T)
    return first / T


def rollout_success(
    pos_err, rot_err, valid=None, reached_end: bool = True, pos_thresh: float = FAIL_POS, rot_thresh: float = FAIL_ROT
) -> np.ndarray:
    """`(E,)` bool: the rollout reached the end of the reference (`reached_end`) with no failing frame (paper sec. 5).

    Inputs `(E, T, K)`; `reached_end` is False when the rollouts stop before the reference's last frame
    (a capped evaluation cannot show that a rollout succeeds).
    """
    failed = frame_failed(pos_err, rot_err, valid, pos_thresh, rot_thresh)  # (E, T)
    return ~np.any(failed, axis=1) & bool(reached_end)


def completion_ratio(succeeded) -> float:
    """The paper's completion ratio of a task: the fraction of its rollouts `(E,)` bool that succeed."""
    s = np.asarray(succeeded, bool)
    if s.size == 0:
        raise ValueError("completion_ratio: no rollouts")
    return float(np.mean(s))


def task_success(ratio: float, threshold: float = SUCCESS_COMPLETION) -> bool:
    """A task succeeds when its completion ratio is > `threshold` (0.7, paper sec. 5)."""
    return bool(ratio > threshold)


def add_per_frame(points_p, pos, quat, ref_pos, ref_quat) -> np.ndarray:
    """ADD `(E, T, K)`: mean distance of each part's P points `(K, P, 3)` (part frame) between the two poses."""
    pts = np.asarray(points_p, np.float64)  # (K, P, 3)
    rot = quat_to_matrix(_unit(quat))  # (E, T, K, 3, 3)
    rot_ref = quat_to_matrix(_unit(ref_quat))
    # R p + t - (R_ref p + t_ref) = (R - R_ref) p + (t - t_ref)
    d = np.einsum("etkij,kpj->etkpi", rot - rot_ref, pts) + (np.asarray(pos) - np.asarray(ref_pos))[..., None, :]
    return np.linalg.norm(d, axis=-1).mean(axis=-1)


def add_auc(add, valid=None, thresholds=ADD_THRESHOLDS) -> tuple[float, np.ndarray]:
    """AUC of the ADD accuracy curve, mean over parts, and the accuracy `(K, len(thresholds))`.

    Args:
      add: `(E, T, K)` ADD (m); non-finite or not-valid frames count as inaccurate.
    """
    add = np.asarray(add, np.float64)
    ok = _valid(valid, add.shape[:2])[..., None] & np.isfinite(add)
    t = np.asarray(thresholds, np.float64)
    acc = np.stack([np.mean(ok & (add < th), axis=(0, 1)) for th in t], axis=-1)  # (K, n)
    x = (t - t[0]) / (t[-1] - t[0])  # the thresholds on [0, 1]
    auc = np.sum(0.5 * (acc[:, 1:] + acc[:, :-1]) * np.diff(x), axis=-1)  # (K,)
    return float(np.mean(auc)), acc


def _episode_mean(x, valid) -> np.ndarray:
    """Mean over frames of `x (E, T, K)`; an episode with an invalid frame gets inf (it fails)."""
    x = np.asarray(x, np.float64)
    bad = ~np.all(valid, axis=1)  # (E,)
    m = np.mean(np.where(valid[..., None], x, 0.0), axis=1)
    return np.where(bad[:, None], np.inf, m)


def sp_success(pos_err, rot_err, valid=None, pos_thresh: float = SP_POS, rot_thresh: float = SP_ROT) -> float:
    """SP-SR: fraction of episodes whose trajectory-mean errors are within the thresholds for every part."""
    v = _valid(valid, np.shape(pos_err)[:2])
    ok = (_episode_mean(pos_err, v) <= pos_thresh) & (_episode_mean(rot_err, v) <= rot_thresh)  # (E, K)
    return float(np.mean(np.all(ok, axis=-1)))


def mp_success(pos_err, rot_err, valid=None, pos_thresh: float = MP_POS, rot_thresh: float = MP_ROT) -> float:
    """MP-SR: fraction of episodes whose frame-averaged errors are below the thresholds for every part."""
    v = _valid(valid, np.shape(pos_err)[:2])
    ok = (_episode_mean(pos_err, v) < pos_thresh) & (_episode_mean(rot_err, v) < rot_thresh)
    return float(np.mean(np.all(ok, axis=-1)))


def joint_position_error_deg(joint_pos, ref_joint_pos, valid=None) -> float | None:
    """JPE: mean |q - q_ref| over valid frames, episodes and hinges (degrees); None without hinges. `(E, T, A)`."""
    q = np.asarray(joint_pos, np.float64)
    if q.shape[-1] == 0:
        return None
    v = _valid(valid, q.shape[:2])
    err = np.abs(q - np.asarray(ref_joint_pos, np.float64))[v]  # (n, A)
    return float(np.degrees(err.mean())) if err.size else None


def relative_position_error_cm(root_pos, ref_root_pos, valid=None, frames=None) -> float | None:
    """RPE over object pairs (i < j) of `(E, T, O, 3)` root positions (cm); None with fewer than 2 objects.

    `frames (T,)` bool selects the frames (the demo's interaction phases); None or none selected: all frames.
    """
    p, r = np.asarray(root_pos, np.float64), np.asarray(ref_root_pos, np.float64)
    O = p.shape[2]
    if O < 2:
        return None
    v = _valid(valid, p.shape[:2])
    if frames is not None and np.any(frames):
        v = v & np.asarray(frames, bool)[None, :]
    i, j = np.triu_indices(O, k=1)
    err = np.linalg.norm((p[:, :, j] - p[:, :, i]) - (r[:, :, j] - r[:, :, i]), axis=-1)  # (E, T, pairs)
    err = err[v]
    return float(100.0 * err.mean()) if err.size else None


def mppe_keypoints(offset: float = MPPE_OFFSET) -> np.ndarray:
    """`(6, 3)` body-local keypoints at +-offset along x, y, z."""
    eye = np.eye(3)
    return offset * np.concatenate([eye, -eye], axis=0)


def mean_per_part_position_error_cm(pos, quat, ref_pos, ref_quat, valid=None, offset: float = MPPE_OFFSET) -> float | None:
    """MPPE (cm): per frame the keypoint error of each part (mean of 6), max over parts; mean over valid frames, episodes."""
    kp = np.broadcast_to(mppe_keypoints(offset), (np.shape(pos)[2], 6, 3))
    per_part = add_per_frame(kp, pos, quat, ref_pos, ref_quat)  # (E, T, K): mean over the 6 keypoints
    worst = per_part.max(axis=-1)  # (E, T)
    v = _valid(valid, worst.shape) & np.isfinite(worst)
    return float(100.0 * worst[v].mean()) if np.any(v) else None


def object_rise_cm(pos, root_parts, valid=None) -> float | None:
    """Mean over episodes of the highest rise (cm, world z) of any object's root part above its first frame.

    `pos (E, T, K, 3)`; `root_parts (O,)`; valid `(E, T)`. None when no episode has a valid frame."""
    z = np.asarray(pos, np.float64)[:, :, np.asarray(root_parts, np.int64), 2]  # (E, T, O)
    v = _valid(valid, z.shape[:2])[..., None] & np.isfinite(z)
    rise = np.where(v, z - z[:, :1], -np.inf).max(axis=(1, 2))  # (E,)
    ok = np.isfinite(rise)
    return float(100.0 * rise[ok].mean()) if np.any(ok) else None


def max_rotation_error_deg(rot_err, valid=None) -> float | None:
    """Mean over episodes of the largest part rotation error over valid frames (deg). `rot_err (E, T, K)`."""
    r = np.asarray(rot_err, np.float64)
    v = _valid(valid, r.shape[:2])[..., None] & np.isfinite(r)
    worst = np.where(v, r, -np.inf).max(axis=(1, 2))
    ok = np.isfinite(worst)
    return float(np.degrees(worst[ok].mean())) if np.any(ok) else None


def summarize(
    pos,
    quat,
    ref_pos,
    ref_quat,
    surface_points,
    root_parts,
    joint_pos=None,
    ref_joint_pos=None,
    valid=None,
    interaction=None,
    reference_frames: int | None = None,
) -> dict[str, float | None]:
    """Every metric of a batch of episodes (the table of the module docstring).

    Args:
      pos, quat, ref_pos, ref_quat: `(E, T, K, 3/4)` achieved and reference part poses.
      surface_points: `(K, P, 3)` points on each part's surface (part frame), for ADD.
      root_parts: `(O,)` part index of each object's root, for RPE.
      joint_pos, ref_joint_pos: `(E, T, A)` hinge angles, or None.
      valid: `(E, T)`; interaction: `(T,)` the demo's interaction frames, or None.
      reference_frames: frames of the whole reference; rollouts shorter than it did not reach its end
        and cannot succeed (None: the rollouts span the reference).
    """
    pos_err, rot_err = object_errors(pos, quat, ref_pos, ref_quat)
    v = _valid(valid, pos_err.shape[:2])
    reached_end = reference_frames is None or pos_err.shape[1] >= reference_frames
    succeeded = rollout_success(pos_err, rot_err, v, reached_end)
    ratio = completion_ratio(succeeded)
    auc, _ = add_auc(add_per_frame(surface_points, pos, quat, ref_pos, ref_quat), v)
    roots = np.asarray(root_parts, np.int64)
    out: dict[str, float | None] = {
        "episodes": int(pos_err.shape[0]),
        "frames": int(pos_err.shape[1]),
        "reached_end": bool(reached_end),
        "rollout_successes": int(np.sum(succeeded)),
        "completion_ratio": ratio,
        "task_success": float(task_success(ratio)),
        "frames_before_failure": float(np.mean(frames_before_failure(pos_err, rot_err, v))),
        "add_auc": auc,
        "sp_sr": sp_success(pos_err, rot_err, v),
        "mp_sr": mp_success(pos_err, rot_err, v),
        "jpe_deg": None if joint_pos is None else joint_position_error_deg(joint_pos, ref_joint_pos, v),
        "rpe_cm": relative_position_error_cm(np.asarray(pos)[:, :, roots], np.asarray(ref_pos)[:, :, roots], v, interaction),
        "mppe_cm": mean_per_part_position_error_cm(pos, quat, ref_pos, ref_quat, v),
        "object_pos_err_cm": float(100.0 * np.mean(np.where(v[..., None], pos_err, 0.0)) / max(np.mean(v), 1e-9)),
        "object_rot_err_deg": float(np.degrees(np.mean(np.where(v[..., None], rot_err, 0.0)) / max(np.mean(v), 1e-9))),
        "object_rise_cm": object_rise_cm(pos, roots, v),
        "ref_object_rise_cm": object_rise_cm(ref_pos, roots),
        "max_rot_err_deg": max_rotation_error_deg(rot_err, v),
        "invalid_frames": int(np.sum(~v)),
    }
    return out
