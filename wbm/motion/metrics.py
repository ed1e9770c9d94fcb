"""Quality metrics of a G1 whole-body motion (used by `wbm eval plan`).

`motion_metrics(motion, ...)` returns a flat `dict[str, float]`; every key
carries its unit. Definitions:

* Contact: a sole point (bottom of a foot sphere) touches the ground when its
  height is below `contact_height`; a foot is in contact when any of its four do.
* `foot_slide_*_cm_per_frame`: horizontal displacement of a foot frame origin
  between consecutive frames in which that foot is in contact on both frames.
* `com_outside_frac`: fraction of frames whose COM ground projection lies
  outside the convex hull of the supporting sole points: those below
  `support_height` (4 cm; real retargeted soles rest 1-3 cm up and sink up to
  3.5 cm, `shared/facts/measurements.md`). A frame with fewer than three
  supporting points has no polygon and counts as outside.
* `zmp_outside_frac`, `zmp_margin_min_m`, `zmp_margin_p05_m`: the same test for the
  zero-moment point of the cart-table model (`zmp_xy`): the COM (x, y, z) smoothed
  by a centred moving average of `ZMP_SMOOTH_S` (0.1 s: 3 frames at 30 fps, 5 at
  50; its ends held), its horizontal acceleration by two central differences
  (`np.gradient`), ZMP = COM_xy - z_COM / g * COM_xy''. A COM held still has its
  ZMP on it; one accelerated toward the toes puts the ZMP behind the heels (and a
  stop, ahead of the toes). Feet that stay planted cannot hold a ZMP outside their
  soles, so a plan whose ZMP leaves the support asks for a push no tracker makes.
  A coarse check: on a tracker's own MuJoCo rollouts of the five demos' plans (50
  fps) the estimate wanders ~10 cm around the soles (issue 29).
* `joint_limit_violation_*`: body joints beyond the model's ranges by more than
  `limit_tol` rad.
* velocities by central differences, jerk by third differences (`np.diff`,
  exact for cubic trajectories), both on the body joints.
* `joint_vel_violations`: frame steps (`np.diff` of consecutive frames) in which
  some body joint moves faster than its URDF velocity limit
  (`constants.JOINT_GAINS[j].velocity_limit`); `joint_vel_violation_frac` the
  fraction of the T-1 steps.
* `ground_penetration_max_m`: depth of the lowest sole point or hand site below
  z = 0 (0 when nothing is below the floor).
* wrist errors (with targets): distance and geodesic angle between the target
  frames (`*_wrist_yaw_link` by default) and their targets.

`motion_errors(motion, reference)` compares two motions frame by frame:
MPJPE over the pelvis and the 29 links the body joints move (`global`: in the
shared frame; `root_rel`: after subtracting each motion's own pelvis position)
and the mean absolute joint-angle error per group (`constants.JOINT_GROUPS`
legs, waist, arms).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.ndimage

from robots.g1_dex3 import constants as c
from wbm.math import quat_angle_between
from wbm.motion.format import Motion
from wbm.motion.kinematics import _body_ids, _forward, g1_mj_model, motion_qpos
from wbm.motion.support import foot_sole_points_w, signed_distance_to_polygon, support_polygon_w

# Sites that could touch the floor besides the soles (hands reaching low).
_HAND_SITES = c.FINGERTIP_SITES + c.PALM_SITES


def body_joint_limits(model=None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits `(29,)` of the body joints (rad), from the MuJoCo model."""
    model = g1_mj_model() if model is None else model
    rng = np.array([model.jnt_range[model.joint(j).id] for j in c.BODY_JOINTS])
    return rng[:, 0], rng[:, 1]


def body_joint_velocity_limits() -> np.ndarray:
    """URDF velocity limits `(29,)` of the body joints (rad/s)."""
    return np.array([c.JOINT_GAINS[j].velocity_limit for j in c.BODY_JOINTS])


# m: a sole point below this height supports the body. Real retargeted clips rest their soles 1-3 cm above
# z = 0 when standing (issue 19) and sink up to 3.5 cm (`shared/facts/measurements.md`); a 1 cm test made a
# real standing frame "outside" its support.
SUPPORT_HEIGHT = 0.04


def com_margins(com_xy: np.ndarray, sole_points_w: np.ndarray, support_height: float = SUPPORT_HEIGHT) -> np.ndarray:
    """Signed COM distance to the support polygon per frame `(T,)`, m (positive inside,
    -inf without a polygon). com_xy (T, 2), sole_points_w (T, 2, 4, 3); the polygon is
    the convex hull of the sole points below `support_height`."""
    margins = np.empty(len(com_xy))
    for t, (p, soles) in enumerate(zip(com_xy, sole_points_w)):
        poly = support_polygon_w(soles, soles[..., 2] < support_height)
        margins[t] = -np.inf if poly is None else float(signed_distance_to_polygon(p, poly))
    return margins


# s: width of the moving average that smooths the COM before its second difference (`zmp_xy`); 0.1 s keeps a
# 5 Hz sway (the tracker's fastest balance motions) and drops frame-to-frame noise that the second difference
# multiplies by fps^2.
ZMP_SMOOTH_S = 0.1
GRAVITY = 9.81


def zmp_xy(com: np.ndarray, fps: float, smooth_s: float = ZMP_SMOOTH_S) -> np.ndarray:
    """Cart-table zero-moment point `(T, 2)` (m, world frame) of a COM trajectory `com (T, 3)` sampled at `fps`:
    the COM smoothed by a centred moving average of `smooth_s` seconds (an odd number of frames, >= 1; its ends
    held), then ZMP = COM_xy - COM_z / g * d2/dt2 COM_xy (central differences). Fewer than 3 frames: the COM."""
    com = np.asarray(com, dtype=np.float64)
    if com.ndim != 2 or com.shape[1] != 3:
        raise ValueError(f"zmp_xy: com has shape {com.shape}, expected (T, 3)")
    width = max(1, int(round(smooth_s * fps)) | 1)  # odd, so the average is centred
    smooth = scipy.ndimage.uniform_filter1d(com, width, axis=0, mode="nearest") if width > 1 else com
    if len(com) < 3:
        return smooth[:, :2].copy()
    acc = np.gradient(np.gradient(smooth[:, :2], 1.0 / fps, axis=0), 1.0 / fps, axis=0)  # (T, 2) m/s^2
    return smooth[:, :2] - smooth[:, 2:3] / GRAVITY * acc


def motion_metrics(
    motion: Motion,
    target_pos: np.ndarray | None = None,
    target_quat: np.ndarray | None = None,
    target_frames: Sequence[str] = c.WRIST_BODIES,
    contact_height: float = 0.01,
    limit_tol: float = 1e-3,
    model=None,
    support_height: float = SUPPORT_HEIGHT,
) -> dict[str, float]:
    """Named quality metrics of `motion` (see the module docstring).

    Args:
        motion: the motion (T frames).
        target_pos, target_quat: optional (T, 2, 3), (T, 2, 4) targets of `target_frames`.
        contact_height: m, sole points below this height touch the ground (foot slide, contact fraction).
        support_height: m, sole points below this height make the COM support polygon.
        limit_tol: rad of slack before a joint counts as past its limit.
    """
    model = g1_mj_model() if model is None else model
    names = tuple(c.FOOT_BODIES) + tuple(target_frames)
    site_ids = np.array([model.site(n).id for n in _HAND_SITES], dtype=np.int64)
    fk = _forward(model, motion_qpos(motion, model), None, _body_ids(model, names), site_ids)
    foot_pos, foot_quat = fk["pos"][:, :2], fk["quat"][:, :2]  # (T, 2, 3), (T, 2, 4)
    soles = foot_sole_points_w(foot_pos, foot_quat)  # (T, 2, 4, 3)
    dt = motion.dt
    out: dict[str, float] = {"num_frames": float(motion.num_frames), "duration_s": motion.duration}

    # Feet.
    in_contact = (soles[..., 2] < contact_height).any(axis=-1)  # (T, 2)
    both = in_contact[1:] & in_contact[:-1]  # (T-1, 2)
    step_cm = 100.0 * np.linalg.norm(np.diff(foot_pos[..., :2], axis=0), axis=-1)  # (T-1, 2)
    slide = step_cm[both]
    out["foot_contact_frac"] = float(in_contact.mean())
    out["foot_slide_mean_cm_per_frame"] = float(slide.mean()) if slide.size else 0.0
    out["foot_slide_max_cm_per_frame"] = float(slide.max()) if slide.size else 0.0

    # Balance.
    margins = com_margins(fk["com"][:, :2], soles, support_height)
    out["com_outside_frac"] = float((margins < 0.0).mean())
    out["com_margin_min_m"] = float(margins.min())
    zmp_margins = com_margins(zmp_xy(fk["com"], motion.fps), soles, support_height)
    out["zmp_outside_frac"] = float((zmp_margins < 0.0).mean())
    out["zmp_margin_min_m"] = float(zmp_margins.min())
    out["zmp_margin_p05_m"] = float(np.percentile(zmp_margins, 5.0, method="lower"))  # "lower": -inf frames stay -inf

    # Ground.
    lowest = np.minimum(soles[..., 2].min(axis=(1, 2)), fk["site_pos"][..., 2].min(axis=1))  # (T,)
    out["ground_penetration_max_m"] = float(max(0.0, -lowest.min()))
    out["ground_penetration_frac"] = float((lowest < -1e-3).mean())

    # Joint limits and smoothness.
    q = np.asarray(motion.joint_pos, dtype=np.float64)
    lo, hi = body_joint_limits(model)
    excess = np.maximum(np.maximum(lo - q, q - hi), 0.0)  # (T, 29) rad beyond the range
    out["joint_limit_violation_frac"] = float((excess > limit_tol).any(axis=1).mean())
    out["joint_limit_violation_max_rad"] = float(excess.max())
    if motion.num_frames >= 2:
        vel = np.gradient(q, dt, axis=0)
        out["joint_vel_mean_abs_rad_s"] = float(np.abs(vel).mean())
        out["joint_vel_max_abs_rad_s"] = float(np.abs(vel).max())
        out["joint_vel_over_limit_frac"] = float((np.abs(vel) > body_joint_velocity_limits()).any(axis=1).mean())
        step_over = (np.abs(np.diff(q, axis=0)) / dt > body_joint_velocity_limits()).any(axis=1)  # (T-1,)
        out["joint_vel_violations"] = float(step_over.sum())
        out["joint_vel_violation_frac"] = float(step_over.mean())
        root_vel = np.gradient(np.asarray(motion.root_pos, dtype=np.float64), dt, axis=0)
        out["root_lin_vel_max_m_s"] = float(np.linalg.norm(root_vel, axis=-1).max())
    if motion.num_frames >= 4:
        jerk = np.diff(q, n=3, axis=0) / dt**3
        out["joint_jerk_mean_abs_rad_s3"] = float(np.abs(jerk).mean())
        out["joint_jerk_max_abs_rad_s3"] = float(np.abs(jerk).max())
        root_jerk = np.diff(np.asarray(motion.root_pos, dtype=np.float64), n=3, axis=0) / dt**3
        out["root_jerk_mean_m_s3"] = float(np.linalg.norm(root_jerk, axis=-1).mean())

    # Wrist targets.
    if target_pos is not None:
        target_pos = np.asarray(target_pos, dtype=np.float64)
        if target_pos.shape != (motion.num_frames, len(target_frames), 3):
            raise ValueError(f"motion_metrics: target_pos has shape {target_pos.shape}, expected ({motion.num_frames}, {len(target_frames)}, 3)")
        pos_err = np.linalg.norm(fk["pos"][:, 2:] - target_pos, axis=-1)
        out["wrist_pos_err_mean_m"] = float(pos_err.mean())
        out["wrist_pos_err_max_m"] = float(pos_err.max())
    if target_quat is not None:
        target_quat = np.asarray(target_quat, dtype=np.float64)
        if target_quat.shape != (motion.num_frames, len(target_frames), 4):
            raise ValueError(f"motion_metrics: target_quat has shape {target_quat.shape}, expected ({motion.num_frames}, {len(target_frames)}, 4)")
        rot_err = np.asarray(quat_angle_between(fk["quat"][:, 2:], target_quat))
        out["wrist_rot_err_mean_rad"] = float(rot_err.mean())
        out["wrist_rot_err_max_rad"] = float(rot_err.max())
    return out


def _body_link_ids(model) -> np.ndarray:
    """Body ids `(30,)`: the pelvis, then the child body of each of the 29 body joints."""
    ids = [model.body(c.ROOT_BODY).id] + [int(model.jnt_bodyid[model.joint(j).id]) for j in c.BODY_JOINTS]
    return np.array(ids, dtype=np.int64)


ERROR_GROUPS = ("legs", "waist", "arms")


def motion_errors(motion: Motion, reference: Motion, model=None) -> dict[str, float]:
    """Errors of `motion` against `reference` (same frame count, same frame of reference); see the module docstring.

    Returns mpjpe_global_m, mpjpe_root_rel_m (means over frames and the 30 links) and
    joint_err_<group>_rad for `ERROR_GROUPS` (mean absolute angle error).
    """
    if motion.num_frames != reference.num_frames:
        raise ValueError(f"motion_errors: motion has {motion.num_frames} frames, reference {reference.num_frames}")
    model = g1_mj_model() if model is None else model
    ids = _body_link_ids(model)
    pos = _forward(model, motion_qpos(motion, model), None, ids, com=False)["pos"]  # (T, 30, 3), pelvis first
    ref = _forward(model, motion_qpos(reference, model), None, ids, com=False)["pos"]
    out = {
        "mpjpe_global_m": float(np.linalg.norm(pos - ref, axis=-1).mean()),
        "mpjpe_root_rel_m": float(np.linalg.norm((pos - pos[:, :1]) - (ref - ref[:, :1]), axis=-1).mean()),
    }
    dq = np.abs(np.asarray(motion.joint_pos, dtype=np.float64) - np.asarray(reference.joint_pos, dtype=np.float64))
    for group in ERROR_GROUPS:
        cols = [c.BODY_JOINTS.index(j) for j in c.JOINT_GROUPS[group]]
        out[f"joint_err_{group}_rad"] = float(dq[:, cols].mean())
    return out


# (key, label, scale, unit) of the motion metrics a summary shows, in order.
SUMMARY_METRICS = (
    ("foot_contact_frac", "foot contact", 100.0, "% of frames"),
    ("foot_slide_max_cm_per_frame", "foot slide max", 1.0, "cm/frame"),
    ("com_outside_frac", "COM outside support", 100.0, "% of frames"),
    ("com_margin_min_m", "COM margin min", 100.0, "cm"),
    ("zmp_outside_frac", "ZMP outside support (cart-table)", 100.0, "% of frames"),
    ("zmp_margin_min_m", "ZMP margin min", 100.0, "cm"),
    ("ground_penetration_max_m", "ground penetration max", 100.0, "cm"),
    ("joint_limit_violation_frac", "joint limit violations", 100.0, "% of frames"),
    ("joint_limit_violation_max_rad", "joint limit violation max", 1.0, "rad"),
    ("joint_vel_max_abs_rad_s", "joint speed max", 1.0, "rad/s"),
    ("joint_vel_over_limit_frac", "joint speed over limit", 100.0, "% of frames"),
    ("root_lin_vel_max_m_s", "root speed max", 1.0, "m/s"),
)


def motion_summary_rows(motion: Motion, metrics: dict[str, float] | None = None) -> list[tuple[str, str]]:
    """`(label, value)` rows describing a motion: length, root height and `SUMMARY_METRICS`."""
    m = motion_metrics(motion) if metrics is None else metrics
    z = np.asarray(motion.root_pos)[:, 2]
    rows = [
        ("frames / fps / duration", f"{motion.num_frames} / {motion.fps:g} / {motion.duration:.2f} s"),
        ("root height", f"{z.min():.3f} to {z.max():.3f} m"),
        ("hand joints", "yes" if motion.hand_joint_pos is not None else "no (open hands)"),
    ]
    rows += [(label, f"{scale * m[key]:.3g} {unit}") for key, label, scale, unit in SUMMARY_METRICS]
    return rows
