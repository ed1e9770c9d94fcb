"""Whole-body refinement of a planned G1 motion toward wrist targets: the hybrid planner's second stage.

A planner that gives a whole-body posture prior (the inpainting network) is
followed by a limited, smooth whole-body IK that closes the gap to the wrist
targets. The prior is first smoothed in time by a Gaussian whose width follows the
targets, as a one-euro filter's cutoff follows its signal (`prior_smoothing_sigmas`):
narrow (`prior_smooth_sigma_frames`) where the wrist targets move fast or the prior's
body moves much, up to `prior_smooth_max_sigma_frames` where the targets move slowly
or hold still. Posture motion faster than the targets ask for is not driven by them
(the network's drift and wobble out of its workspace), and the refinement would
carry it as jerk; the wrist motion itself comes from the wrist tasks. Per
frame one small placo QP (`RefineConfig.iterations`, 1 by default) over the
floating base and the 29 body joints, warm-started from the previous refined
frame moved by the prior's own step (`prior_step_fraction`: without it the
step damping holds back every motion of the prior the wrists do not ask for):

* soft, posture prior: the body joints toward the prior's (`posture_weight`) and
  the pelvis toward its pose (`root_*_weight`);
* soft, targets: the `*_wrist_yaw_link` frames toward the known wrist targets; the
  weight of each wrist is 1 on its known frames and falls off as a minimum-jerk ramp
  of the distance (frames) to the nearest known frame, to 0 at `known_ramp_frames`,
  so a constraint starting or ending gives no step; the unknown frames within that
  reach are pulled toward targets interpolated between the known ones (held before
  the first and after the last), so sparse keyframes are followed between them too;
  per iteration a target is clamped to a few
  cm / a fraction of a radian from the current wrist (as `wbm.motion.ik`: far
  targets otherwise drive the arms at the velocity limit into oscillation);
* soft, feet (from the prior's contact flags): a foot marked in contact is held at the
  prior's pose of the contact's first frame with a strong weight (`planted_foot_weight`,
  100x the wrists'; soft, so the QP is never infeasible: measured within 0.05 mm of the
  held pose on the probes and held-out clips), a swing foot follows the prior's foot pose
  with the wrists' weight;
* stepping (`feet`, a `wbm.motion.stepping.FootTrajectory`): the footsteps replace the contact flags; a
  foot is planted outside its swings and held at its footstep pose, a swing foot follows the rendered swing
  (`footstep_swing_weight`), and the COM's ground projection is pulled toward the footsteps' COM targets (over
  the stance foot before and during each swing; `com_target_weight`, the IK's task); such a refinement takes
  `footstep_iterations` QP iterations per frame; a walk (`FootTrajectory.gait == "walk"`, `wbm.motion.walking`:
  the COM is the pendulum's) weighs its swing foot `walk_swing_weight` and takes `walk_iterations`;
* soft, balance: the COM `com_margin` inside the support polygon of the held feet
  (`com_weight`; without it reaching the last centimetres moved the COM out of support
  on up to 3 % of a shipped demo's frames);
* hard: joint position limits and joint velocity limits (URDF, over the frame's dt,
  scaled by `velocity_limit_scale`; the prior's step takes `prior_step_fraction` of
  them, the QP the rest), and self-collision avoidance between the arms, trunk and legs
  (the IK's primitives and pairs, `wbm.motion.ik`; `self_collisions`);
* a small damping of every step (`step_damping_weight`).

After the loop the pelvis is shifted vertically per frame so the lowest sole point of
the feet in contact is exactly as high as in the prior (one QP step leaves them a
second-order ~0.1-0.3 mm off).

The hand (Dex3) joints are copied from the input and masked out of the QP. The first
frame is solved from the prior's first frame with up to `first_frame_iterations` steps
(until a step moves nothing more than `first_frame_tolerance`) and no velocity limit.
Frames after `solve_frames` are not solved (the loop runs forward in time: a caller that
drops them, the planner's lead-out, gets the frames it keeps as from a full refinement).
Frames before `start_frame` are not solved either: the loop starts there, that frame solved as
the first (a caller that drops the head, the planner's lead-in); they hold its configuration.

Outputs: the refined motion and a `RefineReport` with the per-frame wrist errors;
frames whose known error stays above the IK's unreachable thresholds (`IKConfig`,
2 cm / 10 deg) are reported, never hidden.

Frames: everything in the motion's world frame (the robot frame of `wbm plan`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import scipy.ndimage

from robots.g1_dex3 import constants as c
from robots.g1_dex3.placo_model import placo_q_from_pose, placo_q_indices
from wbm.math import (
    matrix_to_quat,
    min_jerk,
    quat_angle_between,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_sign_continuous,
    quat_slerp,
)
from wbm.motion.format import Motion
from wbm.motion.ik import SelfCollisionGate, add_self_collision_avoidance, clamp_target, load_ik_robot, pose_matrices
from wbm.motion.kinematics import _body_ids, _forward, g1_mj_model, motion_qpos
from wbm.motion.support import convex_hull_clockwise, foot_sole_points_w


def sole_height_shift(z_in: np.ndarray, z_out: np.ndarray) -> np.ndarray:
    """`(T,)` how far to raise the pelvis so that the lowest sole point in contact is back at its input height:
    `z_in - z_out` where a foot is in contact, 0 where none is (both inf there: inf - inf would be NaN)."""
    dz = np.zeros(np.shape(z_in))
    touching = np.isfinite(z_in)
    dz[touching] = np.asarray(z_in)[touching] - np.asarray(z_out)[touching]
    return dz


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """Weights and iteration counts of the whole-body refinement (build with `refine_config()`)."""

    iterations: int = 1
    """QP iterations per frame, warm-started from the previous refined frame plus the prior's step."""
    prior_step_fraction: float = 0.5
    """Each frame starts from the previous refined frame moved by the prior's own step (its joint change clipped to
    this fraction of the velocity limits, its pelvis displacement), and the QP may move the joints by the rest of
    the limits. Without it the step damping holds back every motion of the prior that the wrists do not ask for
    (a 30-frame lag at posture 1e-4 / damping 3e-3): refined toward its own wrists, a library clip drifted
    0.15 rad (right shoulder pitch) and 2.4 cm (pelvis) from itself."""
    first_frame_iterations: int = 20
    """QP iterations on the first frame (from the input's first frame, no velocity limit), at most: they stop once
    an iteration moves no configuration coordinate more than `first_frame_tolerance`."""
    first_frame_tolerance: float = 1e-3
    """rad / m (0 = all `first_frame_iterations`). The first frame converges linearly (steps 3e-2, 6e-3, 1.4e-3,
    8e-4, ... 2e-4 at the 20th on box_lift: the step damping), so the 20 iterations were not converged either;
    stopping at 1e-3 takes 4-6 of them on the five shipped demos and moves their refined joints by at most
    7 mrad on the lead-in's first frames and 0.34 mrad / 0.04 mm (pelvis) on the frames the planner keeps (wrist error
    mean / max and jerk unchanged to the table's digits)."""
    wrist_position_weight: float = 1.0
    """Soft weight of each known wrist position (error in m)."""
    wrist_orientation_weight: float = 0.1
    """Soft weight of each known wrist orientation (error in rad; as the IK's: 1 cm on par with ~1.8 deg)."""
    prior_smooth_sigma_frames: float = 3.0
    """Std (frames) of the Gaussian over the prior's joints and pelvis before it is used, where the targets move
    fast (the narrowest; 0 = off). The refinement carries the prior's frame-to-frame motion
    (`prior_step_fraction`), decoder noise included: on the probes the hybrid's jerk was 9-11 rad/s^3 with the
    network's output as it is (the planner already smooths it at 1.5 frames), 3-4 at 3 frames; root-relative
    MPJPE on five held-out clips unchanged (0.45-1.20 cm)."""
    prior_smooth_max_sigma_frames: float = 20.0
    """The widest std (frames), where the targets hold still (<= `prior_smooth_sigma_frames`: a fixed std). Measured
    (shipped model; `wbm eval plan`: probe jerk T-pose / overhead / side reach in rad/s^3, IK 0.61 / 4.26 / 0.66;
    the 46 held-out clips' root-relative MPJPE): fixed 3 frames 1.86 / 4.69 / 1.15, MPJPE 1.572 cm; the defaults
    0.58 / 1.99 / 0.64, 1.603 cm (held-out jerk 12.8 -> 12.1, wrist error 0.031 -> 0.034 cm mean, 0.45 max both);
    a fixed 10 frames 0.55 / 1.67 / 0.57 but 1.713 cm; only the still rule (`prior_target_band_factor` 0,
    `prior_body_speed_hz` 0) 1.22 / 3.21 / 1.15, 1.572 cm (the T-pose's move and the side reach's sweep keep the
    network's wobble)."""
    prior_target_band_factor: float = 1.0
    """The cutoff's target term: this times the targets' local frequency (`target_frequency`; 0 = none, the still
    rule alone). The T-pose probe's 1.5 s minimum-jerk move is a 0.37-0.44 Hz motion; the network wobbles at ~1 Hz
    during it (its own jerk 30-70 rad/s^3 mid-move against the IK's 2-4). 1.0: the numbers above; 1.41
    (`prior_body_speed_hz` 0): 0.68 / 2.26 / 0.70, MPJPE 1.587 cm; 1.0 with `prior_body_speed_hz` 0: 0.56 / 1.88 /
    0.64, 1.620 cm. Real targets' noise raises their measured frequency, so noise narrows the smoothing, never
    widens it."""
    prior_body_speed_hz: float = 0.3
    """The cutoff's body term (Hz per rad/s): this times the RMS speed of the prior's leg and waist joints. A body
    that moves much (a crouch, a lunge: 0.4-1.1 rad/s in the held-out clips; the probes' prior 0.06-0.36) is meant
    by the network and passes; the held-out clips that lost most MPJPE to the target term alone were lunge,
    squat and crouch reaches (+0.4-0.45 cm each). 0.3 -> 0.6 -> 1.0: MPJPE 1.603 -> 1.594 -> 1.587 cm, T-pose jerk
    0.58 -> 0.62 -> 0.66 (above the IK's from 0.6)."""
    prior_sigma_smooth_frames: float = 8.0
    """Std (frames) of a Gaussian over the per-frame std itself: a width that turns abruptly moves the output
    abruptly (without it, target window 15 frames: T-pose 0.95 against 0.58 with it, the holds' jerk 0.55 against
    0.03)."""
    target_band_window_frames: float = 30.0
    """Std (frames) of the window of `target_frequency`. It should span a motion's period: with 15 frames the
    side reach's 0.25 Hz sweep read high at its turning points (side reach 0.66-0.69 against 0.64)."""
    target_band_rot_m: float = 0.2
    """Metres per unit of the targets' quaternion components in `target_frequency` (0.2: 1 rad/s of turning
    counts as 0.1 m/s), so a wrist that turns in place is moving."""
    target_band_floor_m_s: float = 0.02
    """Target speed (m/s) below which `target_frequency` falls to 0 (still targets: the widest std)."""
    prior_still_targets: bool = True
    """Also bound the std by a third of the distance (frames) to the nearest moving target frame
    (`frames_to_moving`), so a held frame's 3-std window stays (up to the std's own smoothing) out of the targets'
    motion, and a hold right after
    a move is not smoothed by the move's frequency (which `target_frequency`'s window keeps for up to ~100
    frames)."""
    still_speed_m_s: float = 0.02
    """A target frame is moving where a wrist target moves faster than this (m/s; central differences). With
    0.05 m/s and 0.25 rad/s (still rule alone) the probes' jerk moved by < 0.1 rad/s^3 and the held-out clips'
    MPJPE not at all."""
    still_speed_rad_s: float = 0.1
    """... or turns faster than this (rad/s)."""
    posture_weight: float = 1e-4
    """Weight of the body joints' pull toward the input motion's (error in rad). It sets the residual wrist
    error where the input is far off: T-pose probe (input 34 cm off) 0.42 cm mean at 1e-4, 0.77 cm at 3e-4,
    1.46 cm at 1e-3 (shipped model, one iteration per frame)."""
    root_position_weight: float = 1e-2
    """Weight of the pelvis position's pull toward the input's (m)."""
    root_orientation_weight: float = 1e-3
    """Weight of the pelvis orientation's pull toward the input's (rad)."""
    planted_foot_weight: float = 100.0
    """Weight holding a foot in contact at its pose of the contact's first frame (m; orientation the same per rad)."""
    swing_foot_weight: float = 1.0
    """Weight pulling a swing foot toward the input's foot pose."""
    footstep_iterations: int = 2
    """With footsteps: QP iterations per frame. On a 0.9 m reach (six steps) one iteration let a planted foot slide
    up to 1.8 mm in a frame (during double support, where the arms at the edge of their reach jerk the body; two
    iterations on the swing frames only, or a 10x foot weight, still 1.6-1.8 mm); two on every frame 0.4 mm,
    hybrid 1,330 -> 1,030 frames/s there."""
    footstep_swing_weight: float = 100.0
    """With footsteps (`refine(feet=...)`): weight pulling a swing foot along its rendered swing (the plan's, not a
    prior's suggestion: as strong as a planted foot's)."""
    walk_swing_weight: float = 1.0
    """With walking footsteps (`FootTrajectory.gait == "walk"`, `wbm.motion.walking`): the swing foot's weight.
    A walking swing carries the foot up to ~90 cm in 0.34 s; pulled as hard as the stance foot
    (`footstep_swing_weight`) it dragged the stance foot up to 5.4 mm in a frame on the `walk_curve` probe (1 m/s;
    wrists 0.51 / 3.1 cm mean / max); weight 1 with `walk_iterations` 3: 0.25 mm, wrists 0.12 / 0.53 cm (0.3:
    0.18 mm, 0.11 / 0.49 cm; 1 with 2 iterations: 1.4 mm)."""
    walk_iterations: int = 3
    """With walking footsteps: QP iterations per frame (4: 0.20 mm, 0.10 / 0.41 cm on `walk_curve`, 25 % slower)."""
    com_target_weight: float = 10.0
    """With footsteps: weight of the soft task pulling the COM's ground projection toward the footsteps' COM
    targets (m; the IK's `com_target_weight`)."""
    step_damping_weight: float = 3e-3
    """Weight on each QP step's |dq|^2 (damped least squares near arm singularities). With 1e-3 the straight
    arms of the overhead probe set the waist pitch into a two-frame oscillation (jerk 3,600 rad/s^3); 3e-3
    (the IK's value) gives 2-3 rad/s^3 there and a lag that costs < 0.1 mm on the held-out clips."""
    max_target_step_m: float = 0.05
    """Per QP iteration a wrist target is moved at most this far from the wrist (m)."""
    max_target_step_rad: float = 0.3
    """... and turned at most this much (rad)."""
    known_ramp_frames: float = 8.0
    """Frames over which a wrist target's weight falls from 1 (known) to 0 away from the known frames."""
    velocity_limits: bool = True
    """Enforce the URDF joint velocity limits over each frame's dt."""
    velocity_limit_scale: float = 0.98
    """Fraction of the URDF velocity limits the QP allows (a margin for the QP's tolerance)."""
    self_collisions: bool = True
    """Avoid collisions between the pairs of `wbm.motion.ik.ik_collision_pairs()`. Affordable: `wbm plan`'s code
    path on the five shipped demos, interleaved in one process on the shared 2-core CPU (load ~4.8): 1,260-1,470
    frames/s with it, 1,540-1,780 without, the IK planner 740-980, the raw network 2,870-3,070 (the refinement
    alone on box_lift: 4,470 vs 6,770 frames/s)."""
    collision_margin: float = 0.01
    """m: minimum distance kept between colliding primitives."""
    collision_trigger: float = 0.04
    """m: pairs closer than this enter the QP as constraints."""
    com_weight: float = 1.0
    """Weight of the soft constraint keeping the COM's ground projection `com_margin` inside the support polygon
    of the held feet (0 = none). Reaching the last centimetres moves the arms' mass: without it the COM left the
    support polygon on 0-3 % of the frames of the five shipped demos (by up to 1.7 cm on pour; the network's own
    output: 0 %); with it none leaves (smallest margin 1.5 cm), the wrist error max going 0.37 -> 0.66 cm on
    pour and the mean unchanged (0.04 cm). Soft, so it never makes the QP infeasible (the IK's hard one froze
    up to 259 of 300 frames of a dynamic clip, issue 19)."""
    com_margin: float = 0.06
    """m: the COM is kept this far inside the support polygon of both held feet, without footsteps (the IK keeps
    0.02, a hard constraint). A tracker holds its COM near the middle of the soles (the shipped one at most 3.5 cm
    ahead of the ankles, 9.5 cm behind the toes): with 0.02 the five demos' plans put it 1.4 cm from the toes, the
    tracked pelvis ended 4-8 cm behind the plan's and the wrists 106.7 mm from the plan's (MuJoCo C); 0.04 91.9,
    0.05 86.3, 0.06 83.3, 0.08 83.8 (weight 10: 84.8), 0.10 (weight 10) 85.0 mm, for plans whose own wrist error
    went from 0.45 / 6.4 mm (mean / max) to 0.54 / 9.8, 0.62 / 12.7, 0.73 / 14.5, 1.03 / 18.4 and 1.27 / 22.6 mm
    (0 frames above 2 cm at 0.06) and whose cart-table ZMP left the soles on 14-23 % of the frames at 0.02, 9-12 %
    at 0.06 (docs/results.md, "The demos' plans: what the tracker can follow", issue 29). The cost: library clips
    (IK-built with 0.02) are pulled back from their lean: MPJPE root-rel on 8 held-out clips 0.93 -> 0.98 (0.04),
    1.10 (0.05), 1.32 (0.06), 2.05 cm (0.08); the walking probes keep `com_margin_stepping` and are unchanged."""
    com_margin_stepping: float = 0.02
    """m: ... and this far where one foot is off the ground or footsteps move the feet (`refine(feet=...)`): a sole
    is 17.5 x 5.2 cm (a margin above 2.6 cm cannot be met on one foot), and a step's COM targets carry the COM
    toward the next foot."""
    unreachable_pos_m: float = 0.02
    """A frame whose known wrist position error exceeds this is reported (the IK's threshold)."""
    unreachable_rot_rad: float = math.radians(10.0)
    """... or whose known wrist orientation error exceeds this."""


def refine_config(**overrides: Any) -> RefineConfig:
    """The default refinement config, with any field overridden by keyword."""
    return dataclasses.replace(RefineConfig(), **overrides)


# ---------------------------------------------------------------------------
# Report


def frame_ranges(frames: np.ndarray, limit: int = 8) -> str:
    """'3-7, 12, 40-52' of sorted frame indices (at most `limit` ranges, then '...')."""
    frames = np.asarray(frames, dtype=np.int64)
    if frames.size == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(frames) > 1)
    starts = np.concatenate([[frames[0]], frames[breaks + 1]])
    stops = np.concatenate([frames[breaks], [frames[-1]]])
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts, stops)]
    return ", ".join(parts[:limit]) + (", ..." if len(parts) > limit else "")


def describe_residuals(pos_err: np.ndarray, rot_err: np.ndarray, known: np.ndarray | None,
                       pos_threshold: float, rot_threshold: float, what: str = "wrist") -> str:
    """One line about the frames whose known `what` error `(T, 2)` exceeds the thresholds (m, rad)."""
    pos_err, rot_err = np.asarray(pos_err), np.asarray(rot_err)
    known = np.ones(pos_err.shape, dtype=bool) if known is None else np.asarray(known, dtype=bool)
    bad = (((pos_err > pos_threshold) | (rot_err > rot_threshold)) & known).any(axis=1)
    pe, re = np.where(known, pos_err, 0.0), np.where(known, rot_err, 0.0)
    head = (f"{what} error above {100 * pos_threshold:.1f} cm or {math.degrees(rot_threshold):.0f} deg on "
            f"{int(bad.sum())} of {len(bad)} frames")
    if not bad.any():
        return f"{head} (max {100 * pe.max():.2f} cm, {math.degrees(re.max()):.1f} deg)"
    return (f"{head}: max {100 * pe.max():.1f} cm, {math.degrees(re.max()):.0f} deg; "
            f"frames {frame_ranges(np.flatnonzero(bad))}")


@dataclasses.dataclass(frozen=True, eq=False)
class RefineReport:
    """Per-frame outcome of a refinement.

    Attributes:
        pos_err: (T, 2) wrist position error to the targets, m (left, right; unknown targets included as given).
        rot_err: (T, 2) wrist orientation error, rad.
        known: (T, 2) bool, the targets that were known.
        unreachable: (T,) bool, frames with a known error above the thresholds.
        qp_failed: (T,) bool, frames whose QP failed (the previous configuration is kept there).
        foot_err: (T, 2) distance of each planted foot to its held pose, m (0 for swing feet).
        thresholds: (unreachable_pos_m, unreachable_rot_rad).
        footsteps: the `wbm.motion.stepping.Footstep`s the feet followed (empty: feet from the prior's contacts).
        stepping_note: why a plan that could have stepped did not ('' when it stepped or had no reason to).
        qp_iterations: (T,) int, the QP iterations each frame ran (0 on frames not solved: `solve_frames`).
    """

    pos_err: np.ndarray
    rot_err: np.ndarray
    known: np.ndarray
    unreachable: np.ndarray
    qp_failed: np.ndarray
    foot_err: np.ndarray
    thresholds: tuple[float, float]
    footsteps: tuple = ()
    stepping_note: str = ""
    qp_iterations: np.ndarray | None = None

    def sliced(self, start: int, stop: int | None = None) -> "RefineReport":
        """The report of frames [start, stop)."""
        sl = slice(start, stop)
        return dataclasses.replace(self, pos_err=self.pos_err[sl], rot_err=self.rot_err[sl], known=self.known[sl],
                                   unreachable=self.unreachable[sl], qp_failed=self.qp_failed[sl],
                                   foot_err=self.foot_err[sl],
                                   qp_iterations=None if self.qp_iterations is None else self.qp_iterations[sl])

    def describe(self) -> str:
        line = describe_residuals(self.pos_err, self.rot_err, self.known, *self.thresholds)
        if self.footsteps:
            from wbm.motion.stepping import describe_footsteps

            line += f"; {describe_footsteps(self.footsteps)}"
        if self.stepping_note:
            line += f"; {self.stepping_note}"
        if self.qp_failed.any():
            line += f"; {int(self.qp_failed.sum())} failed QPs (frames {frame_ranges(np.flatnonzero(self.qp_failed))})"
        return line


# ---------------------------------------------------------------------------
# Weights


def _nearest_known(known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column of `known (T, K)` bool: the previous and next known frame of every frame `(T, K)` int (-1 / T
    where there is none)."""
    T = known.shape[0]
    t = np.arange(T)[:, None]
    prev = np.maximum.accumulate(np.where(known, t, -1), axis=0)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(known, t, T), 0), axis=0), 0)
    return prev, nxt


def known_ramp_weights(known: np.ndarray, ramp_frames: float) -> np.ndarray:
    """Weights `(T, K)` in [0, 1] of known flags `(T, K)`: 1 on known frames, falling off with the distance d
    (frames) to the nearest known frame as the minimum-jerk ramp s(u) = 10u^3 - 15u^4 + 6u^5 of
    u = 1 - d / `ramp_frames`, 0 from `ramp_frames` frames away (and where nothing is known). A constraint that
    starts or ends thus fades in or out over `ramp_frames` frames, and keyframes a few frames apart keep their
    in-between frames weighted (10 frames apart: >= 0.27). Consecutive weights differ by at most
    1.875 / ramp_frames."""
    known = np.asarray(known, dtype=bool)
    if ramp_frames <= 0:
        return known.astype(np.float64)
    T = known.shape[0]
    prev, nxt = _nearest_known(known)
    t = np.arange(T)[:, None]
    d = np.minimum(np.where(prev >= 0, t - prev, np.inf), np.where(nxt < T, nxt - t, np.inf))
    return min_jerk(1.0 - d / ramp_frames)


def fill_unknown_targets(pos: np.ndarray, quat: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Targets `pos (T, K, 3)`, `quat (T, K, 4)` wxyz with every unknown frame of `known (T, K)` filled: between two
    known frames linearly (positions) and by slerp (orientations) in time, before the first / after the last
    known frame held at it; a column with nothing known is left as given."""
    known = np.asarray(known, dtype=bool)
    T = known.shape[0]
    prev, nxt = _nearest_known(known)
    t = np.arange(T)[:, None]
    a = np.where(prev >= 0, prev, np.where(nxt < T, nxt, t))  # (T, K) frame to start from
    b = np.where(nxt < T, nxt, a)  # frame to end at
    span = np.maximum(b - a, 1)
    u = np.where(b > a, (t - a) / span, 0.0)  # (T, K)
    k = np.arange(known.shape[1])[None, :]
    out_pos = pos[a, k] + u[..., None] * (pos[b, k] - pos[a, k])
    out_quat = np.asarray(quat_slerp(quat[a, k], quat[b, k], u))
    keep = known | ~known.any(0, keepdims=True)
    return np.where(keep[..., None], pos, out_pos), np.where(keep[..., None], quat, out_quat)


def contact_phase_starts(contact: np.ndarray) -> np.ndarray:
    """(T, K) int: on a contact frame of `contact (T, K)` bool, the first frame of its contact phase; elsewhere
    the frame itself."""
    contact = np.asarray(contact, dtype=bool)
    T = contact.shape[0]
    t = np.arange(T)[:, None]
    start = np.where(contact & ~np.concatenate([np.zeros_like(contact[:1]), contact[:-1]], 0), t, -1)
    first = np.maximum.accumulate(start, axis=0)  # first frame of the current phase (-1 before any)
    return np.where(contact, first, t)


def contact_hold_poses(foot_T: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Held foot poses `(T, 2, 4, 4)`: on a contact frame the pose `foot_T (T, 2, 4, 4)` of that contact
    phase's first frame, elsewhere the frame's own pose."""
    return foot_T[contact_phase_starts(contact), np.arange(2)[None, :]]


# ---------------------------------------------------------------------------
# Solver


def gaussian_smooth_np(x: np.ndarray, sigma: float) -> np.ndarray:
    """`x (T, ...)` smoothed along time by a Gaussian of std `sigma` frames (reflected at the ends); a convex
    combination of frames, so it keeps any bound on values and on frame-to-frame steps."""
    x = np.asarray(x, dtype=np.float64)
    T = x.shape[0]
    if sigma <= 0 or T < 2:
        return x
    radius = min(int(math.ceil(3.0 * sigma)), T - 1)  # <= T - 1: one reflection at each end
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    k /= k.sum()
    # scipy's "mirror" mode reflects about the end frames (x[1] before x[0]); 80x faster than summing the 2r + 1
    # shifted copies in numpy (the 30-frame window of `target_frequency`: 3 ms -> 0.04 ms), equal to 3e-16.
    return scipy.ndimage.correlate1d(x, k, axis=0, mode="mirror")


def varying_gaussian_smooth_np(x: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """`x (T, ...)` smoothed along time by a Gaussian whose std `sigma (T,)` (frames) is that of each output frame,
    cut at 3 std and reflected at the ends; a convex combination of frames per frame, so it keeps any bound on
    values. Equal to `gaussian_smooth_np` (to its 3-std cut) where `sigma` is constant; sigma 0 copies the frame."""
    x = np.asarray(x, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    T = x.shape[0]
    if sigma.shape != (T,):
        raise ValueError(f"varying_gaussian_smooth_np: sigma has shape {sigma.shape}, expected ({T},)")
    if T < 2 or not (sigma > 0).any():
        return x.copy()
    radius = min(int(math.ceil(3.0 * sigma.max())), T - 1)
    k = np.arange(-radius, radius + 1)  # (K,)
    s = np.maximum(sigma, 1e-9)[:, None]  # (T, 1)
    w = np.where(np.abs(k)[None, :] <= np.ceil(3.0 * s), np.exp(-0.5 * (k[None, :] / s) ** 2), 0.0)  # (T, K)
    w /= w.sum(1, keepdims=True)
    idx = np.abs(np.arange(T)[:, None] + k[None, :])  # (T, K) reflect at 0
    idx = np.where(idx > T - 1, 2 * (T - 1) - idx, idx)  # reflect at T-1
    return np.einsum("tk,tk...->t...", w, x[idx])


def _known_wrist_tracks(pos: np.ndarray, quat: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The targets of the wrists with some known frame, unknown frames filled as the refinement's tasks are:
    `pos (T, K', 3)` and sign-continuous `quat (T, K', 4)` wxyz (K' = 0 where nothing is known)."""
    known = np.asarray(known, dtype=bool)
    has = np.flatnonzero(known.any(0))
    T = known.shape[0]
    if has.size == 0 or T == 0:
        return np.zeros((T, 0, 3)), np.zeros((T, 0, 4))
    p, q = fill_unknown_targets(np.asarray(pos, dtype=np.float64), np.asarray(quat, dtype=np.float64), known)
    return p[:, has], np.stack([quat_sign_continuous(q[:, k]) for k in has], 1)


def frames_to_moving(pos: np.ndarray, quat: np.ndarray, known: np.ndarray, fps: float, speed_m_s: float,
                     speed_rad_s: float, tracks: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Per frame the distance (frames, `(T,)`; T where there is none) to the nearest moving frame: one where some
    wrist target (`pos (T, K, 3)`, `quat (T, K, 4)` wxyz, the unknown frames of `known (T, K)` filled as the
    refinement's tasks are) moves faster than `speed_m_s` or turns faster than `speed_rad_s` (central
    differences). 0 on the moving frames. `tracks`: `_known_wrist_tracks` of the targets where the caller has them."""
    T = np.asarray(known).shape[0]
    p, q = _known_wrist_tracks(pos, quat, known) if tracks is None else tracks
    if T < 2 or p.shape[1] == 0:
        return np.full(T, float(T))
    v = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps  # (T, K') m/s
    w = 2.0 * np.linalg.norm(np.gradient(q, axis=0), axis=-1) * fps  # (T, K') rad/s (unit q: |q'| = omega / 2)
    moving = ((v > speed_m_s) | (w > speed_rad_s)).any(-1)  # (T,)
    prev, nxt = _nearest_known(moving[:, None])
    t = np.arange(T)
    return np.minimum(np.where(prev[:, 0] >= 0, t - prev[:, 0], T),
                      np.where(nxt[:, 0] < T, nxt[:, 0] - t, T)).astype(np.float64)


def target_frequency(pos: np.ndarray, quat: np.ndarray, known: np.ndarray, fps: float, window_frames: float,
                     rot_m: float, floor_m_s: float, tracks: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The wrist targets' local frequency (Hz, `(T,)`): f = sqrt(A / (V + floor^2)) / (2 pi), A and V the
    Gaussian-weighted (std `window_frames`) means of |x''|^2 and |x'|^2 of the targets x (`pos (T, K, 3)` in m and
    the sign-continuous `quat (T, K, 4)` wxyz components times `rot_m`; the unknown frames of `known (T, K)` filled
    as the refinement's tasks are, wrists with nothing known left out). A sine of frequency f gives f (with a
    window spanning its period), a minimum-jerk move of duration D 0.551 / D, targets that hold still
    (V << `floor_m_s`^2) 0. `tracks`: as `frames_to_moving`'s."""
    T = np.asarray(known).shape[0]
    p, q = _known_wrist_tracks(pos, quat, known) if tracks is None else tracks
    if T < 3 or p.shape[1] == 0:
        return np.zeros(T)
    x = np.concatenate([p.reshape(T, -1), rot_m * q.reshape(T, -1)], 1)  # (T, F)
    v = np.gradient(x, axis=0) * fps
    a = np.gradient(v, axis=0) * fps
    V = gaussian_smooth_np((v**2).sum(1), window_frames)  # (T,)
    A = gaussian_smooth_np((a**2).sum(1), window_frames)
    return np.sqrt(A / (V + floor_m_s**2)) / (2.0 * math.pi)


_LEG_WAIST_COLS = np.array([i for i, j in enumerate(c.BODY_JOINTS) if j not in c.ARM_JOINTS])  # (15,) of BODY_JOINTS

# Half power of a Gaussian of std s (seconds), |H(f)|^2 = exp(-4 pi^2 s^2 f^2) = 1/2 at f_c: s = sqrt(ln 2) / (2 pi f_c).
GAUSSIAN_HALF_POWER = math.sqrt(math.log(2.0)) / (2.0 * math.pi)  # 0.1325 s Hz


def prior_smoothing_sigmas(pos: np.ndarray, quat: np.ndarray, known: np.ndarray, body_joint_pos: np.ndarray,
                           fps: float, config: RefineConfig) -> np.ndarray:
    """Per frame the std (frames, `(T,)`) of the Gaussian that smooths the prior (`RefineConfig.prior_*`), as a
    one-euro filter adapts its cutoff: the half-power frequency is f_c = f_T + `prior_body_speed_hz` x the RMS
    speed (rad/s) of the prior's leg and waist joints (`body_joint_pos (T, 29)`, smoothed by
    `prior_smooth_sigma_frames` first), where f_T is `prior_target_band_factor` x the wrist targets' local
    frequency (`target_frequency` of `pos (T, K, 3)`, `quat (T, K, 4)`, `known (T, K)`), at most the cutoff of a
    std of a third of the distance to the nearest moving target frame (`prior_still_targets`); std =
    0.1325 s / f_c, clipped to [`prior_smooth_sigma_frames`, `prior_smooth_max_sigma_frames`] and smoothed over
    `prior_sigma_smooth_frames`. Held targets and a still body: the widest; fast targets or a body that moves
    much (a crouch): the narrowest."""
    cfg = config
    lo = max(cfg.prior_smooth_sigma_frames, 0.0)
    hi = max(cfg.prior_smooth_max_sigma_frames, lo)
    T = np.asarray(known).shape[0]
    if hi <= lo:
        return np.full(T, lo)
    f_c = np.full(T, np.inf)  # Hz
    tracks = _known_wrist_tracks(pos, quat, known)  # filled once for both terms
    if cfg.prior_target_band_factor > 0:
        f_c = cfg.prior_target_band_factor * target_frequency(pos, quat, known, fps, cfg.target_band_window_frames,
                                                              cfg.target_band_rot_m, cfg.target_band_floor_m_s, tracks)
    if cfg.prior_still_targets:  # a held frame's 3-std window stays out of the targets' motion
        d = frames_to_moving(pos, quat, known, fps, cfg.still_speed_m_s, cfg.still_speed_rad_s, tracks)
        f_c = np.minimum(f_c, GAUSSIAN_HALF_POWER * fps / np.maximum(d / 3.0, 1e-9))
    if cfg.prior_body_speed_hz > 0:
        legs_waist = gaussian_smooth_np(np.asarray(body_joint_pos, dtype=np.float64)[:, _LEG_WAIST_COLS], lo)  # (T, 15)
        speed = np.sqrt((np.gradient(legs_waist, axis=0) ** 2).mean(1)) * fps  # (T,) rad/s
        f_c = f_c + cfg.prior_body_speed_hz * speed
    sig = np.clip(GAUSSIAN_HALF_POWER * fps / np.maximum(f_c, 1e-9), lo, hi)
    return gaussian_smooth_np(sig, cfg.prior_sigma_smooth_frames) if cfg.prior_sigma_smooth_frames > 0 else sig


def _turn_xyzw(d_wxyz: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    """The unit xyzw quaternion of d q: world-frame turn `d_wxyz (4,)` applied to `q_xyzw (4,)` (placo's order;
    plain floats: called per frame, where numpy's per-call cost would dominate)."""
    aw, ax, ay, az = d_wxyz.tolist()
    bx, by, bz, bw = q_xyzw.tolist()
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([x / n, y / n, z / n, w / n])


class WholeBodyRefiner:
    """The placo problem of the refinement, built once and reused for many motions (see the module docstring)."""

    def __init__(self, config: RefineConfig | None = None):
        import placo

        self.config = cfg = config or refine_config()
        if cfg.iterations < 1 or cfg.first_frame_iterations < 1:
            raise ValueError(f"RefineConfig: iterations ({cfg.iterations}) and first_frame_iterations "
                             f"({cfg.first_frame_iterations}) must be >= 1")
        self.robot = robot = load_ik_robot(cfg.self_collisions)
        self._fk_ids = _body_ids(g1_mj_model(), c.FOOT_BODIES + c.WRIST_BODIES)  # MuJoCo ids (looked up once: ~1 ms)
        self._body_idx = placo_q_indices(robot, c.BODY_JOINTS)
        self._hand_idx = placo_q_indices(robot, c.HAND_JOINTS)
        limits = np.array([robot.get_joint_limits(j) for j in c.HAND_JOINTS])  # (14, 2)
        self._hand_lo, self._hand_hi = limits[:, 0], limits[:, 1]
        body_limits = np.array([robot.get_joint_limits(j) for j in c.BODY_JOINTS])  # (29, 2)
        self._body_vel_lim = np.array([c.JOINT_GAINS[j].velocity_limit for j in c.BODY_JOINTS])  # (29,) rad/s
        self._body_lo, self._body_hi = body_limits[:, 0], body_limits[:, 1]
        robot.update_kinematics()
        solver = placo.KinematicsSolver(robot)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(cfg.velocity_limits)
        for j in c.HAND_JOINTS:
            solver.mask_dof(j)
        eye = np.eye(4)
        self.root_task = solver.add_frame_task(c.ROOT_BODY, eye)
        self.root_task.configure("root_prior", "soft", cfg.root_position_weight, cfg.root_orientation_weight)
        self.foot_tasks = []
        for frame in c.FOOT_BODIES:
            task = solver.add_frame_task(frame, eye)
            task.configure(f"{frame}_contact", "soft", cfg.swing_foot_weight, cfg.swing_foot_weight)
            self.foot_tasks.append(task)
        self.wrist_tasks = []
        for frame in c.WRIST_BODIES:
            task = solver.add_frame_task(frame, eye)
            task.configure(f"{frame}_target", "soft", cfg.wrist_position_weight, cfg.wrist_orientation_weight)
            self.wrist_tasks.append(task)
        self.posture_task = solver.add_joints_task()
        self.posture_task.configure("posture_prior", "soft", cfg.posture_weight)
        self.com_constraint = None
        if cfg.com_weight > 0:  # soft: never infeasible; it acts only where the COM nears the polygon's edge
            square = [np.array(p) for p in ((0.1, 0.1), (0.1, -0.1), (-0.1, -0.1), (-0.1, 0.1))]  # clockwise
            self.com_constraint = solver.add_com_polygon_constraint(square, cfg.com_margin)
            self.com_constraint.configure("com_in_support", "soft", cfg.com_weight)
        solver.add_regularization_task(cfg.step_damping_weight)
        self._collision_gate = None
        if cfg.self_collisions:
            add_self_collision_avoidance(solver, cfg.collision_margin, cfg.collision_trigger)
            # Pairs measured only on solves where one is near (bit-identical plans; the five demos' hybrid
            # 57 % of solves have none within the trigger).
            self._collision_gate = SelfCollisionGate(robot, cfg.collision_trigger)
        self.solver = solver
        for j in c.BODY_JOINTS:  # the limits the metrics check (`wbm.motion.metrics.body_joint_velocity_limits`)
            robot.set_velocity_limit(j, cfg.velocity_limit_scale * c.JOINT_GAINS[j].velocity_limit)

    def _set_wrist_targets(self, targets: np.ndarray) -> None:
        """Point each wrist task at its target `(2, 4, 4)`, clamped to `max_target_step_*` from the wrist."""
        cfg = self.config
        for task, frame, T_t in zip(self.wrist_tasks, c.WRIST_BODIES, targets):
            task.T_world_frame = clamp_target(self.robot.get_T_world_frame(frame), T_t, cfg.max_target_step_m,
                                              cfg.max_target_step_rad)

    def refine(
        self,
        motion: Motion,
        target_pos: np.ndarray,
        target_quat: np.ndarray,
        known: np.ndarray | None = None,
        foot_contact: np.ndarray | None = None,
        feet=None,
        solve_frames: int | None = None,
        start_frame: int = 0,
    ) -> tuple[Motion, RefineReport]:
        """Refine `motion` toward the wrist targets (module docstring).

        Args:
            motion: the posture prior (T frames; its fps sets dt of the velocity limits).
            target_pos: (T, 2, 3) left/right `*_wrist_yaw_link` targets, motion's world frame.
            target_quat: (T, 2, 4) wxyz.
            known: (T, 2) bool, True = the target is given (default all); unknown targets' values are ignored.
            foot_contact: (T, 2) bool, left/right foot in contact in `motion` (default: a sole point of the foot
                below 1 cm, the metrics' contact height).
            feet: a `wbm.motion.stepping.FootTrajectory` of T frames (footsteps, motion's world frame): the feet
                follow it instead of `foot_contact` and the prior's feet (module docstring); its COM targets
                become a soft task. The prior should move along with it (`wbm.motion.stepping.carry_with_body`).
            solve_frames: solve only frames [0, solve_frames) (default all); the later ones hold the last solved
                configuration. The loop runs forward in time, so the solved frames are those of a refinement of all
                T frames (the prior's smoothing still sees all of them): for a caller that drops the tail (the
                planner's lead-out).
            start_frame: start the loop at this frame (< `solve_frames`), solved as the first frame is (from the
                prior's, `first_frame_iterations`, no velocity limit); the earlier frames hold its configuration and
                run no QP. For a caller that drops the head (the planner's lead-in): the prior's smoothing, the
                held foot poses and the target weights still see every frame.

        Returns:
            the refined motion (same fps, hands and meta) and its `RefineReport`.
        """
        cfg, robot, solver = self.config, self.robot, self.solver
        T = motion.num_frames
        T_solve = T if solve_frames is None else int(solve_frames)
        if not 1 <= T_solve <= T:
            raise ValueError(f"refine: solve_frames must be in [1, {T}] for a {T}-frame motion, got {solve_frames}")
        t0 = int(start_frame)
        if not 0 <= t0 < T_solve:
            raise ValueError(f"refine: start_frame must be in [0, {T_solve}) (solve_frames), got {start_frame}")
        target_pos = np.asarray(target_pos, dtype=np.float64)
        target_quat = np.asarray(target_quat, dtype=np.float64)
        if target_pos.shape != (T, 2, 3) or target_quat.shape != (T, 2, 4):
            raise ValueError(f"refine: targets must be ({T}, 2, 3) and ({T}, 2, 4) for a {T}-frame motion, "
                             f"got {target_pos.shape} and {target_quat.shape}")
        known = np.ones((T, 2), dtype=bool) if known is None else np.asarray(known, dtype=bool)
        if known.shape != (T, 2):
            raise ValueError(f"refine: known has shape {known.shape}, expected ({T}, 2)")
        target_pos = np.where(known[..., None], target_pos, 0.0)
        target_quat = np.where(known[..., None], target_quat, np.array([1.0, 0.0, 0.0, 0.0]))
        if not (np.isfinite(target_pos).all() and np.isfinite(target_quat).all()):
            raise ValueError("refine: known wrist targets contain NaN/inf")
        target_quat = np.asarray(quat_normalize(target_quat))
        # Near a known frame an unknown one is pulled (with the ramp's weight) toward the interpolated targets.
        task_pos, task_quat = fill_unknown_targets(target_pos, target_quat, known)
        model = g1_mj_model()
        fk = _forward(model, motion_qpos(motion, model), None, self._fk_ids[:2], com=False)  # one pass
        foot_pos, foot_quat = fk["pos"], fk["quat"]  # (T, 2, 3), (T, 2, 4) of the input
        if feet is not None:  # footsteps: planted outside the swings, at the footstep poses
            if feet.foot_pos.shape != (T, 2, 3) or feet.foot_quat.shape != (T, 2, 4) or feet.swing.shape != (T, 2) \
                    or feet.com_xy.shape != (T, 2):
                raise ValueError(f"refine: feet must have {T} frames (foot_pos ({T}, 2, 3), foot_quat ({T}, 2, 4), "
                                 f"swing and com_xy ({T}, 2)), got {feet.foot_pos.shape}, {feet.foot_quat.shape}, "
                                 f"{feet.swing.shape}, {feet.com_xy.shape}")
            foot_contact = ~np.asarray(feet.swing, dtype=bool)
            foot_pos = np.asarray(feet.foot_pos, dtype=np.float64)  # the sole heights below come from the footsteps
            foot_quat = np.asarray(quat_normalize(np.asarray(feet.foot_quat, dtype=np.float64)))
        if foot_contact is None:
            foot_contact = (foot_sole_points_w(foot_pos, foot_quat)[..., 2] < 0.01).any(-1)
        foot_contact = np.asarray(foot_contact, dtype=bool)
        if foot_contact.shape != (T, 2):
            raise ValueError(f"refine: foot_contact has shape {foot_contact.shape}, expected ({T}, 2)")
        foot_T = pose_matrices(foot_pos, foot_quat)  # (T, 2, 4, 4)
        held_T = contact_hold_poses(foot_T, foot_contact)
        walking = feet is not None and getattr(feet, "gait", "shuffle") == "walk"
        swing_weight = cfg.swing_foot_weight if feet is None else cfg.walk_swing_weight if walking else cfg.footstep_swing_weight
        target_T = pose_matrices(task_pos, task_quat)  # (T, 2, 4, 4) the wrist tasks' targets
        w_wrist = known_ramp_weights(known, cfg.known_ramp_frames)  # (T, 2)
        hand = motion.hand_joint_pos
        if hand is None:
            hand = np.broadcast_to(np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.HAND_JOINTS]), (T, c.NUM_HAND_JOINTS))
        hand = np.clip(np.asarray(hand, dtype=np.float64), self._hand_lo, self._hand_hi)
        joints = np.clip(np.asarray(motion.joint_pos, dtype=np.float64), self._body_lo, self._body_hi)
        prior_root_pos = np.asarray(motion.root_pos, dtype=np.float64)
        rq = np.asarray(quat_normalize(np.asarray(motion.root_quat, dtype=np.float64)))
        rq = quat_sign_continuous(rq)
        sig = prior_smoothing_sigmas(target_pos, target_quat, known, joints, motion.fps, cfg)  # (T,)
        # One pass over the joints, pelvis position and orientation together (the same per-frame weights).
        smoothed = varying_gaussian_smooth_np(np.concatenate([joints, prior_root_pos, rq], axis=1), sig)  # (T, 36)
        joints, prior_root_pos = smoothed[:, :29], smoothed[:, 29:32]
        rq = np.asarray(quat_normalize(smoothed[:, 32:]))
        root_T = pose_matrices(prior_root_pos, rq)

        q0 = placo_q_from_pose(robot, prior_root_pos[t0], rq[t0],
                               np.concatenate([joints[t0], hand[t0]]))
        robot.state.q = q0
        robot.state.qd = np.zeros(robot.model.nv)
        robot.update_kinematics()
        qs = np.empty((T, robot.model.nq))
        qp_failed = np.zeros(T, dtype=bool)
        qp_iterations = np.zeros(T, dtype=np.int64)
        weights_now = [None, None, None, None]  # last (wrist L, wrist R, foot L, foot R) weight set
        polygon_key = None
        phase_start = contact_phase_starts(foot_contact)  # (T, 2)
        frac = cfg.prior_step_fraction if cfg.velocity_limits else 1.0
        step_lim = frac * cfg.velocity_limit_scale * self._body_vel_lim / motion.fps  # (29,) rad per frame
        root_dquat = quat_mul(rq[1:], quat_conj(rq[:-1]))  # (T-1, 4) world-frame turn
        # The prior's step of every frame as one placo-q vector (body joints clipped to the step limit, pelvis
        # position; zero elsewhere), applied below as q + step clipped to the joint limits (+-inf off the body joints).
        prior_step = np.zeros((T, robot.model.nq))  # (T, nq); row t: the step into frame t (row 0 unused)
        prior_step[1:, self._body_idx] = np.clip(np.diff(joints, axis=0), -step_lim, step_lim)
        prior_step[1:, 0:3] = np.diff(prior_root_pos, axis=0)
        # Bounds of each frame's start: the joint limits on the body joints, the frame's hand (Dex3) joints exactly
        # (lo = hi: the QP does not move them), none elsewhere.
        q_lo, q_hi = np.full((T, robot.model.nq), -np.inf), np.full((T, robot.model.nq), np.inf)
        q_lo[:, self._body_idx], q_hi[:, self._body_idx] = self._body_lo, self._body_hi
        q_lo[:, self._hand_idx] = q_hi[:, self._hand_idx] = hand
        planted = feet is None  # no footsteps: the feet stay where the prior holds them (the wider `com_margin`)
        iterations = cfg.iterations if feet is None else max(cfg.iterations, cfg.walk_iterations if walking else cfg.footstep_iterations)
        # The COM target task exists only while refining with footsteps: without them the QP is the one it was.
        com_task = None
        if feet is not None and cfg.com_target_weight > 0:
            com_xy = np.asarray(feet.com_xy, dtype=np.float64)
            com_task = solver.add_com_task(np.array([*com_xy[0], 0.0]))
            com_task.configure("com_target", "soft", cfg.com_target_weight)
            com_task.mask.set_axises("xy")
        # Per-frame task inputs prepared at once as Python values (the loop's Python cost was as large as the QPs'):
        # the posture targets, the foot and wrist weights, which held foot poses change (set only then) and the
        # support polygon's key (the held feet: flags and contact phase starts).
        posture_rows = joints.tolist()
        foot_moved = np.ones((T, 2), dtype=bool)
        foot_moved[1:] = (held_T[1:] != held_T[:-1]).any(axis=(-1, -2))
        foot_moved[t0] = True  # the first solved frame sets every held pose
        foot_moved = foot_moved.tolist()
        foot_weight = np.where(foot_contact, cfg.planted_foot_weight, swing_weight).tolist()
        wrist_weight = w_wrist.astype(np.float64).tolist()
        polygon_keys = list(zip(*foot_contact.T.tolist(), *phase_start.T.tolist()))
        q_last = robot.state.q.copy()  # the configuration of the previous frame (qs[t - 1]), here the start
        gate = self._collision_gate
        try:
            for t in range(t0, T_solve):
                if t > t0:  # the prior's step (module docstring); then the QP corrects within the rest of the limits
                    q = np.minimum(np.maximum(q_last + prior_step[t], q_lo[t]), q_hi[t])
                    q[3:7] = _turn_xyzw(root_dquat[t - 1], q_last[3:7])
                else:
                    q = q_last
                robot.state.q = q
                robot.update_kinematics()
                if com_task is not None:  # off the stepping phase: follow the current COM (no pull)
                    xy = com_xy[t] if feet.com_active[t] else robot.com_world()[:2]
                    com_task.target_world = np.array([*xy, 0.0])
                self.posture_task.set_joints(dict(zip(c.BODY_JOINTS, posture_rows[t])))
                self.root_task.T_world_frame = root_T[t]
                for k in range(2):
                    wf = foot_weight[t][k]
                    if weights_now[2 + k] != wf:
                        self.foot_tasks[k].configure(f"{c.FOOT_BODIES[k]}_contact", "soft", wf, wf)
                        weights_now[2 + k] = wf
                    if foot_moved[t][k]:
                        self.foot_tasks[k].T_world_frame = held_T[t, k]
                    ww = wrist_weight[t][k]
                    if weights_now[k] != ww:
                        self.wrist_tasks[k].configure(f"{c.WRIST_BODIES[k]}_target", "soft",
                                                      ww * cfg.wrist_position_weight, ww * cfg.wrist_orientation_weight)
                        weights_now[k] = ww
                if self.com_constraint is not None:
                    key = polygon_keys[t]
                    if key != polygon_key:  # the held feet changed: a new support polygon
                        polygon_key = key
                        grounded = foot_contact[t]
                        if grounded.any():
                            soles = foot_sole_points_w(held_T[t, :, :3, 3], np.asarray(matrix_to_quat(held_T[t, :, :3, :3])))
                            pts = soles[grounded].reshape(-1, 3)[:, :2]  # (4 or 8, 2)
                            self.com_constraint.polygon = [np.asarray(p) for p in convex_hull_clockwise(pts)]
                            self.com_constraint.margin = cfg.com_margin if planted and grounded.all() else cfg.com_margin_stepping
                        self.com_constraint.configure("com_in_support", "soft", cfg.com_weight if grounded.any() else 0.0)
                first = t == t0
                n_iter = cfg.first_frame_iterations if first else iterations
                if t <= t0 + 1:  # the first frame and then all others
                    solver.enable_velocity_limits(cfg.velocity_limits and not first)
                    # The velocity limits bound each QP step by dt * limit: the QP's share of the frame, split over its
                    # iterations.
                    solver.dt = 1.0 / motion.fps if first or not cfg.velocity_limits else (1.0 - frac) / (motion.fps * n_iter)
                try:
                    for it in range(n_iter):
                        self._set_wrist_targets(target_T[t])
                        # (a copy: placo reuses the array's memory)
                        q_it = robot.state.q.copy() if first and cfg.first_frame_tolerance > 0 else None
                        if gate is not None:
                            gate.update(robot.state.q)
                        solver.solve(True)
                        qp_iterations[t] = it + 1
                        if it == n_iter - 1:
                            break  # the next frame updates after its own warm start (the poses: MuJoCo FK below)
                        if q_it is not None and np.abs(robot.state.q - q_it).max() <= cfg.first_frame_tolerance:
                            break  # converged
                        robot.update_kinematics()
                except RuntimeError:  # placo raises QPError (a RuntimeError) on an infeasible problem
                    q_prev = q_last.copy()  # the previous frame, with this frame's hands
                    q_prev[self._hand_idx] = hand[t]
                    robot.state.q = q_prev
                    qp_failed[t] = True
                qs[t] = robot.state.q
                q_last = qs[t]  # (not placo's array: its memory is reused by the next solve)
        finally:
            if com_task is not None:
                solver.remove_task(com_task)
            if gate is not None:
                gate.restore()
        qs[T_solve:] = qs[T_solve - 1]
        qs[:t0] = qs[t0]

        # One QP step per frame leaves the held feet a second-order ~0.1-0.3 mm off their poses (measured on the
        # probes; the foot weight does not change it). Vertically that lifts or sinks a planted sole: shift the
        # pelvis per frame so the lowest sole point of the feet in contact is as high as in the input (exact, and
        # no joint moves).
        def lowest_contact_sole(pos, quat):  # (T,) lowest sole point of the feet in contact (inf: none)
            z = foot_sole_points_w(pos, quat)[..., 2].min(-1)  # (T, 2)
            return np.where(foot_contact, z, np.inf).min(-1)

        quat_xyzw = qs[:, 3:7] / np.linalg.norm(qs[:, 3:7], axis=1, keepdims=True)
        root_quat = quat_sign_continuous(quat_xyzw[:, [3, 0, 1, 2]])
        out = dataclasses.replace(motion, root_pos=qs[:, 0:3].copy(), root_quat=root_quat,
                                  joint_pos=qs[:, self._body_idx].copy(), hand_joint_pos=qs[:, self._hand_idx].copy())
        fk = _forward(model, motion_qpos(out, model), None, self._fk_ids, com=False)
        feet_p, feet_q, wrist_p, wrist_q = fk["pos"][:, :2], fk["quat"][:, :2], fk["pos"][:, 2:], fk["quat"][:, 2:]
        dz = sole_height_shift(lowest_contact_sole(foot_pos, foot_quat), lowest_contact_sole(feet_p, feet_q))  # (T,)
        out.root_pos[:, 2] += dz
        feet_p[..., 2] += dz[:, None]
        wrist_p[..., 2] += dz[:, None]
        pos_err = np.linalg.norm(wrist_p - target_pos, axis=-1)
        rot_err = np.asarray(quat_angle_between(wrist_q, target_quat))
        bad = ((pos_err > cfg.unreachable_pos_m) | (rot_err > cfg.unreachable_rot_rad)) & known
        foot_err = np.where(foot_contact, np.linalg.norm(feet_p - held_T[..., :3, 3], axis=-1), 0.0)
        report = RefineReport(pos_err=pos_err, rot_err=rot_err, known=known, unreachable=bad.any(axis=1),
                              qp_failed=qp_failed, foot_err=foot_err, qp_iterations=qp_iterations,
                              thresholds=(cfg.unreachable_pos_m, cfg.unreachable_rot_rad))
        return out, report
