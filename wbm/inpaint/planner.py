"""Inference: wrist trajectories (any subset known) -> G1 whole-body motions.

Generation (`InpaintPlanner.plan_batch`), batched over N sequences of T frames
at the model's fps, in the robot frame (standing pelvis above the origin,
facing +x, floor z = 0):

0. When the first targets are away from the standing pose, a lead-in
   (`lead_in_frames`) is prepended: the wrist targets move from the standing
   pose's to the sequence's first ones; a lead-out (`lead_out_frames`) holding
   the last targets is appended (both dropped from the output).
1. The time axis is cut into chunks of `chunk_tokens` tokens (4 frames each)
   that overlap by `overlap_tokens`; the last chunk is aligned to the end.
2. Each chunk is seeded by 4 context frames: a nominal standing pose for
   chunk 0 (every library clip starts standing), the previous chunk's output
   after that. The chunk frame is the heading frame of the last context frame.
3. The root module predicts the chunk's root trajectory from the context and
   the chunk-frame wrist constraints; the wrists are then made relative to each
   frame's heading frame with it, and the pose module fills the chunk's tokens
   by iterative decoding with cosine re-masking (MaskGIT; `decode_steps = 1` is
   one argmax pass). The tokenizer decodes them into features.
4. Overlapping frames of consecutive chunks are cross-faded linearly (joints,
   root position, the tilt and every other feature) with the root orientation
   slerped.

Post-processing (`postprocess`, then the `wholebody` refinement in `plan_batch`), in this order:

* temporal smoothing: a Gaussian (`smooth_sigma_frames`, reflected at the ends)
  over the joints, the root position and heading and the 6-D tilt (then
  re-orthonormalized); the decoder's tokens carry frame-to-frame noise that the
  jerk metric amplifies by 1/dt^3;
* joints clamped to the model's limits;
* planted feet level (`level_feet`, `FootLeveller`): on frames where the model
  marks a foot in contact, leg IK (the six joints of that leg, pelvis fixed)
  turns the foot flat in the world (roll and pitch 0, heading kept) about its
  unchanged horizontal position and brings two planted feet to one height
  (each leg takes half the difference); the correction fades in and out over
  `level_blend_frames` at contact changes (minimum jerk), frames off contact
  are untouched; joints stay within the limits (a joint pushed to a limit is
  held there and the rest of the leg takes up what it can);
* feet on the ground: per frame the pelvis is shifted in z so that the lowest
  sole point of the feet the model marks as in contact is at z = 0 (with no
  foot in contact only ground penetration is removed); after the levelling
  this puts the whole soles of planted feet on z = 0;
* planted feet do not slide: the pelvis is shifted horizontally by the running
  sum of the mean displacement of the feet that are in contact on consecutive
  frames (this removes the common-mode slide; a difference between the two feet
  would need leg IK and is left as is);
* the refinement toward the known wrists (`refine`):
  - `"wholebody"` (the default: the hybrid planner): `wbm.motion.refine.WholeBodyRefiner`
    on each post-processed sequence, its loop from the sequence's first frame (the lead-in is smoothed
    over and held, not solved: it is dropped) to the lead-out, with the model's foot
    contact flags: one warm-started placo QP per frame with the network's joints and
    pelvis as the posture prior, the wrists as ramped soft tasks, planted feet held
    at their first contact pose, the COM softly in support, joint position and
    velocity limits and self-collision avoidance; `plan_batch_with_reports` returns
    its per-frame report (frames above the IK's unreachable thresholds);
  - `"arms"` (the default before issue 19): `refine_iters` damped-least-squares
    steps on the 7 arm joints of each side toward the known wrist targets (position
    and orientation, analytic Jacobians from the torch FK); the correction found on
    known frames is carried to unknown frames from the nearest known frame with
    weight exp(-distance / `refine_fade_frames`), smoothed in time with the same
    Gaussian, joints clamped again; no step or velocity limit (on wrist targets
    outside the model's programs it closes little of a 30-100 cm gap: T-pose probe
    33.7 -> 20.5 cm, and raised the jerk of a real dance clip from 83 to 2,700
    rad/s^3, issue 19);
  - `"none"`: the model's raw output.
  `wbm eval plan` reports all three.

Stepping (`stepping`, `wholebody` only). The network was trained on a library whose feet almost never step, so
a sequence whose targets leave the reach of planted feet ends with residual errors. A sequence steps when
(1) the refined plan with the network's contacts reports frames above the unreachable thresholds, (2) the
network's own contact flags show no swing over the sequence (where the network steps, its steps are kept), and
(3) `wbm.motion.stepping.plan_footsteps` (the IK's trigger and `SteppingConfig`) plans steps from the standing
feet toward the targets. Then the footsteps are rendered (`render_footsteps`, lead-in frames before them), the
network's pelvis is carried along with the feet (`carry_with_body`: the prior does not pull it back), and the
refinement runs again with the footsteps as the feet (planted and swing phases and poses, the COM over the
stance foot; `WholeBodyRefiner.refine(feet=...)`). The footsteps go to the motion's meta (`footsteps`) and the
report (`RefineReport.footsteps`); why a sequence that could have stepped did not (steps that do not fit in the
clip, the network stepping itself) goes to `stepping_note` in both. Gate (1) keeps every plan that is reached
with planted feet as it was: the trigger before `SteppingConfig.hand_reach_radius_m` (either wrist within 0.55 m of
the support centre) fired on the `side_reach` probe (its right wrist 0.58 m out to the side), which planted feet
reach.

Walking (`stepping` and `wholebody`; issue 32). Before generation, each sequence's known targets are checked
for travel (`wbm.motion.walking.targets_travel`: the midpoint faster than `WalkConfig.travel_speed_mps` while out
of the planted feet's reach, or the body turning more than `turn_trigger_rad`). A sequence that travels gets
its footsteps and the linear-inverted-pendulum COM from `wbm.motion.walking.plan_walk` (lead-in frames before
them), and one source of root motion: the walk. The network is handed the wrist targets in the walking body's
frame (`to_body_frame`: targets that travel with the body stand still there, the in-place motion the library
taught it), so its root module plans the pelvis in place; that pelvis is carried along the walk's body frame
(`carry_with_body`) and the refinement follows the footsteps (`refine(feet=...)`, walking weights
`RefineConfig.walk_swing_weight` / `walk_iterations`) toward the targets in the world. Such a sequence skips the
reach stepping above; its footsteps go to the report and the motion's meta as the stepping ones do. Sequences
that do not travel are planned exactly as before (the shipped demos: bit-identical joints).

Hand joints are carried from a hand reference (the retargeted Dex3 joints) or
the standing keyframe's. Deterministic for a fixed seed (argmax decoding uses no
randomness; sampling with `temperature > 0` draws from a generator seeded with `seed`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import Any, Literal, Sequence

import numpy as np
import torch

from robots.g1_dex3 import constants as c
from wbm.demo.format import load_demo
from wbm.demo.retarget import default_dex3_ref, load_dex3_hand_reference
from wbm.inpaint.config import CONTEXT_FRAMES, FRAMES_PER_TOKEN
from wbm.inpaint.features import (
    FEATURE_DIM,
    feature_slice,
    frame_of,
    motion_to_arrays,
    root_in_frame,
    root_to_world,
    sole_heights,
    wrist_conditions,
)
from wbm.inpaint.fk import TorchFK
from wbm.inpaint.geometry import (
    matrix_to_quat,
    matrix_to_rot6d,
    quat_to_matrix,
    rot6d_to_matrix,
    rotz,
    slerp_matrix,
    wrap_angle,
    yaw_of_matrix,
)
from wbm.inpaint.model import DEFAULT_CHECKPOINT, InpaintModel, load_inpaint_model
from wbm.math import quat_sign_continuous, resample_quat
from wbm.math.interp import resample_linear
from wbm.motion.format import Motion, resample_motion, standing_motion
from wbm.motion.ik import ik_config
from wbm.motion.metrics import body_joint_limits
from wbm.motion.plan import (
    DEFAULT_STANDOFF,
    Plan,
    file_sha256,
    human_wrist_to_g1_wrist,
    robot_frame_from_demo,
    world_to_robot,
)
from wbm.motion.refine import RefineConfig, RefineReport
from wbm.motion.stepping import (
    FootTrajectory,
    SteppingConfig,
    footstep_targets_xy,
    plan_footsteps,
    render_footsteps,
    shift_footsteps,
    start_feet_and_com,
)
from wbm.motion.support import foot_sole_points_local
from wbm.motion.walking import WalkConfig, plan_walk, to_body_frame


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    decode_steps: int = 1
    """Iterative decoding steps with cosine re-masking (1 = a single argmax pass)."""
    temperature: float = 0.0
    """0: take the most likely code of every head; > 0: sample codes at this temperature (seeded)."""
    seed: int = 0
    """Seed of the sampling generator."""
    lead_in_frames: int = 30
    """Frames prepended (and dropped after planning) in which the wrist targets move from the standing
    pose's to each sequence's first targets (minimum jerk): generation starts from a standing pose, and a
    demo may start with its hands anywhere (without it the first chunk must jump). Added only when some
    known first-frame wrist target is more than `lead_in_threshold_m` from the standing pose's."""
    lead_in_threshold_m: float = 0.05
    """See `lead_in_frames` (library clips start standing and get no lead-in)."""
    lead_out_frames: int = 16
    """Frames appended (and dropped after planning) that hold each sequence's last targets: the network's last
    frames carry an end-of-sequence artifact (the last chunk has no future). Measured on the T-pose probe: the
    last 10 frames' jerk 5.2 -> 0.3 rad/s^3 (8 frames: 1.3; 24: 0.03), the probe's mean 2.11 -> 1.86. 0 = off."""
    chunk_tokens: int = 16
    """Tokens per chunk (16 = 64 frames, ~2.1 s at 30 fps)."""
    overlap_tokens: int = 2
    """Tokens shared by consecutive chunks, cross-faded."""
    smooth_sigma_frames: float = 1.5
    """Std (frames) of the Gaussian that smooths the decoded joints and root (0 = off); it removes the
    decoder's frame-to-frame noise (jerk) and keeps ~95 % of a 1 Hz motion's amplitude at 30 fps."""
    feet_on_ground: bool = True
    """Shift the pelvis so the contact feet touch z = 0."""
    lock_feet: bool = True
    """Remove the common-mode slide of planted feet."""
    level_feet: bool = True
    """Before the height step, lay the planted soles flat (roll and pitch 0, heading kept) on one plane by leg IK
    (`FootLeveller`): the decoder leaves planted feet tilted by a few degrees, which lifts a heel or toe past the
    1 cm contact height of the metrics and shrinks the support polygon."""
    level_iters: int = 2
    """Gauss-Newton steps of the foot levelling (0 = off)."""
    level_blend_frames: float = 8.0
    """Frames over which the levelling fades in after a foot lands and out before it lifts (minimum jerk)."""
    refine: Literal["wholebody", "arms", "none"] = "wholebody"
    """Post-processing toward the known wrists: `wholebody` = the limited whole-body placo refinement
    (`wbm.motion.refine`, the hybrid planner), `arms` = damped least squares on the arm joints (`refine_iters`
    steps, no step or velocity limit: the planner before issue 19), `none` = the model's output."""
    wholebody: RefineConfig = RefineConfig()
    """Settings of the `wholebody` refinement."""
    stepping: bool = True
    """`wholebody`: step where the wrist targets leave the reach of planted feet (module docstring, "Stepping")."""
    stepping_config: SteppingConfig = SteppingConfig()
    """When and how to step: the IK's trigger and footstep settings (`wbm.motion.stepping`)."""
    walk_config: WalkConfig = WalkConfig()
    """`stepping`: when and how to walk where the targets travel (`wbm.motion.walking`; module docstring, "Walking")."""
    refine_iters: int = 2
    """`arms`: damped-least-squares iterations on the arms toward known wrists (0 = none)."""
    refine_damping: float = 1e-3
    """Damping lambda of (J^T J + lambda I) dq = J^T e."""
    refine_rot_weight: float = 0.2
    """Metres per radian of wrist orientation error in the refinement."""
    refine_fade_frames: float = 6.0
    """Decay (frames) of the arm correction away from the nearest known frame."""


def planner_config(**overrides: Any) -> PlannerConfig:
    return dataclasses.replace(PlannerConfig(), **overrides)


def _quat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    """wxyz `(..., 4)` -> rotation vectors `(..., 3)` (shortest arc)."""
    q = torch.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = v.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, q[..., :1])
    return torch.where(s > 1e-9, v / s.clamp(min=1e-12) * angle, 2.0 * v)


def gaussian_smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Smooth `x (N, T, D)` along time with a Gaussian of std `sigma` frames (reflect padding)."""
    if sigma <= 0 or x.shape[1] < 2:
        return x
    radius = min(int(math.ceil(3.0 * sigma)), x.shape[1] - 1)
    t = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (t / sigma) ** 2)
    kernel = (kernel / kernel.sum()).expand(x.shape[-1], 1, -1)  # (D, 1, K) depthwise
    y = torch.nn.functional.pad(x.transpose(1, 2), (radius, radius), mode="reflect")
    return torch.nn.functional.conv1d(y, kernel, groups=x.shape[-1]).transpose(1, 2)


def _nearest_known(known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For known (..., T) bool: index (..., T) of the nearest known frame and its distance
    (inf where nothing is known)."""
    T = known.shape[-1]
    t = torch.arange(T, device=known.device).expand_as(known)
    big = torch.full_like(t, 10 * T)
    prev = torch.cummax(torch.where(known, t, -big), dim=-1).values
    nxt = torch.flip(torch.cummin(torch.flip(torch.where(known, t, 2 * big), [-1]), dim=-1).values, [-1])
    d_prev, d_next = t - prev, nxt - t
    idx = torch.where(d_prev <= d_next, prev, nxt)
    dist = torch.minimum(d_prev, d_next).to(torch.float32)
    dist = torch.where(known.any(-1, keepdim=True), dist, torch.full_like(dist, float("inf")))
    return idx.clamp(0, T - 1), dist


def minimum_jerk_ramp(u: torch.Tensor) -> torch.Tensor:
    """10u^3 - 15u^4 + 6u^5 of `u` clamped to [0, 1]: 0 -> 1 with zero slope and curvature at both ends
    (largest slope 1.875)."""
    u = u.clamp(0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def contact_blend_weights(contact: torch.Tensor, blend_frames: float) -> torch.Tensor:
    """Weights `(N, T, 2)` of the foot levelling from contact flags `(N, T, 2)`: 0 off contact, a
    minimum-jerk ramp of the distance (frames) to the nearest off-contact frame over `blend_frames`
    frames, 1 deeper inside a contact phase. The clip ends are no transition (a foot planted on the
    first frame is taken as planted before it). Consecutive weights differ by at most 1.875 / blend_frames."""
    if blend_frames <= 0:
        return contact.float()
    _, dist = _nearest_known(~contact.transpose(1, 2))  # (N, 2, T), 0 off contact, inf with no off-contact frame
    return minimum_jerk_ramp(dist.transpose(1, 2) / blend_frames)


class FootLeveller:
    """Leg IK that lays planted soles flat on one floor plane (the `level_feet` step of `postprocess`).

    Target of a planted foot's `*_ankle_roll_link`: the same horizontal position; roll and pitch
    zero in the world with the heading of its x axis kept; the height at which its flat sole lies on
    the mean flat-sole height of the planted feet (two planted feet end on one plane, which the
    pelvis height step then moves to z = 0; each leg takes half of their difference). The six joints
    of each leg (hip pitch/roll/yaw, knee, ankle pitch/roll) reach it by `iters` Gauss-Newton steps
    with damping; the pelvis and everything above it stay put. The correction `dq` found for a fully
    planted foot is applied scaled by the contact weight w (`contact_blend_weights`), so frames off
    contact are untouched and the joint change it adds between consecutive frames is at most
    1.875 / blend_frames * |dq| + |dq_{t+1} - dq_t| per joint.

    Only the two leg chains are evaluated (a 13-body sub-tree of the G1 FK).
    """

    def __init__(self, fk: TorchFK, lower: torch.Tensor, upper: torch.Tensor, iters: int = 2, damping: float = 1e-5,
                 rot_weight: float = 0.1, blend_frames: float = 8.0):
        self.tree = fk.tree.subtree(c.FOOT_BODIES)  # each pelvis-to-foot path, parents first
        self.fk = TorchFK(self.tree).to(fk.offset_pos.device)  # leg FK: 13 bodies instead of the whole tree
        self.foot_idx = [self.tree.index(b) for b in c.FOOT_BODIES]
        chains = [self.fk.chain(b) for b in c.FOOT_BODIES]  # leg-tree indices of each leg's hinges, pelvis first
        if chains != [list(range(1, 7)), list(range(7, 13))]:  # bodies 1..12 are the hinges: slices, no gathers
            raise ValueError(f"FootLeveller expects 6 hinged bodies from the pelvis to each foot, found {chains} in "
                             f"{self.tree.body_names}")
        self._leg_joints = torch.tensor([int(self.tree.joint_index[k]) for ch in chains for k in ch],
                                        device=fk.offset_pos.device)  # (12,) BODY_JOINTS of the left, then right leg

        # Depth of a level sole below its foot frame origin (the lowest sole point when level).
        self.sole_depth = float(-foot_sole_points_local()[:, 2].min())
        # rot_weight (m per rad of foot orientation error) matters only where a joint is held at a limit (else the
        # 6x6 system is square and met exactly): 0.1 favours keeping the foot in place over levelling it, as a
        # planted foot that slides is worse for tracking than a heel lifted a few mm. damping is a guard: the
        # smallest singular value of the weighted leg Jacobian over the library is ~0.04 (knees >= 0.3 rad).
        self.iters, self.damping, self.rot_weight, self.blend_frames = iters, damping, rot_weight, blend_frames
        self.lower, self.upper = lower, upper  # (29,) joint limits

    def foot_poses(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """Feet (left, right `*_ankle_roll_link`) `(..., 2, 3)`, `(..., 2, 3, 3)` by the leg FK."""
        pos, rot = self.fk(root_pos, root_rot, q)
        return pos[..., self.foot_idx, :], rot[..., self.foot_idx, :, :]

    def __call__(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor, contact: torch.Tensor
                 ) -> torch.Tensor:
        """root_pos (N, T, 3), root_rot (N, T, 3, 3), q (N, T, 29) within the limits, contact (N, T, 2) bool ->
        q (N, T, 29) with the planted legs levelled, within the limits."""
        w = contact_blend_weights(contact, self.blend_frames).to(q.dtype)  # (N, T, 2)
        planted = w > 0
        if self.iters <= 0 or not bool(planted.any()):
            return q
        joints = self._leg_joints  # (12,) left leg then right leg
        lower, upper = self.lower[joints].view(2, 6), self.upper[joints].view(2, 6)
        q_leg = q[..., joints].view(*q.shape[:-1], 2, 6)  # (N, T, 2, 6)
        q_full = q_leg.clone()
        locked = torch.zeros_like(q_full, dtype=torch.bool)
        eye = torch.eye(6, dtype=q.dtype, device=q.device)
        for it in range(self.iters):
            body_pos, body_rot = self.fk(root_pos, root_rot, self._with_legs(q, q_full))
            foot_p, foot_r = body_pos[..., self.foot_idx, :], body_rot[..., self.foot_idx, :, :]  # (N, T, 2, 3[, 3])
            if it == 0:  # targets from the decoded pose
                target_r = rotz(yaw_of_matrix(foot_r))
                level_h = foot_p[..., 2] - self.sole_depth  # (N, T, 2) sole height once levelled about the origin
                common = (level_h * w).sum(-1, keepdim=True) / w.sum(-1, keepdim=True).clamp(min=1e-6)
                target_p = torch.cat([foot_p[..., :2], (common + self.sole_depth).expand_as(level_h)[..., None]], -1)
            anchors, axes = self.fk.joint_frames(body_pos, body_rot)
            e_pos = target_p - foot_p  # (N, T, 2, 3)
            # Orientation error as the axis of the skew part of R_target R^T (sin of the angle): cheaper than a
            # quaternion log and the same to first order, which is all a Gauss-Newton step uses.
            r_err = target_r @ foot_r.transpose(-1, -2)
            e_rot = 0.5 * torch.stack([r_err[..., 2, 1] - r_err[..., 1, 2], r_err[..., 0, 2] - r_err[..., 2, 0],
                                       r_err[..., 1, 0] - r_err[..., 0, 1]], -1)  # (N, T, 2, 3)
            # A joint that an earlier step pushed past a limit is held at it: the other joints of the leg take up
            # what they can (e.g. the knee and hip when a deep squat has the ankle at full dorsiflexion).
            a = axes[..., 1:, :].unflatten(-2, (2, 6)) * (~locked)[..., None].to(q.dtype)  # (N, T, 2, 6 joints, 3)
            J_pos = torch.cross(a, foot_p[..., None, :] - anchors[..., 1:, :].unflatten(-2, (2, 6)), dim=-1)  # rows of J^T
            Jt = torch.cat([J_pos, self.rot_weight * a], -1)  # (N, T, 2, 6 joints, 6 task)
            e = torch.cat([e_pos, self.rot_weight * e_rot], -1)[..., None]  # (N, T, 2, 6, 1)
            dq = torch.linalg.solve(Jt @ Jt.transpose(-1, -2) + self.damping * eye, Jt @ e)[..., 0]  # (N, T, 2, 6)
            raw = q_full + torch.where(planted[..., None], dq, torch.zeros_like(dq))
            locked |= (raw < lower) | (raw > upper)
            q_full = torch.minimum(torch.maximum(raw, lower), upper)
        return self._with_legs(q, q_leg + w[..., None] * (q_full - q_leg))

    def _with_legs(self, q: torch.Tensor, q_leg: torch.Tensor) -> torch.Tensor:
        """q (..., 29) with the leg joints replaced by q_leg (..., 2, 6)."""
        out = q.clone()
        out[..., self._leg_joints] = q_leg.reshape(*q_leg.shape[:-2], 12)
        return out


class InpaintPlanner:
    """A loaded inpainting model plus the generation settings (see the module docstring)."""

    def __init__(self, model: InpaintModel, config: PlannerConfig | None = None, device: str | torch.device = "cpu",
                 checkpoint: str = ""):
        self.model = model.to(device).eval()
        self.config = config or PlannerConfig()
        self.device = torch.device(device)
        self.checkpoint = checkpoint
        cfg = self.config
        if not 1 <= cfg.chunk_tokens <= model.cfg.max_tokens:
            raise ValueError(f"chunk_tokens must be in [1, {model.cfg.max_tokens}], got {cfg.chunk_tokens}")
        if not 0 <= cfg.overlap_tokens < cfg.chunk_tokens:
            raise ValueError(f"overlap_tokens must be in [0, chunk_tokens), got {cfg.overlap_tokens}")
        if cfg.decode_steps < 1:
            raise ValueError(f"decode_steps must be >= 1, got {cfg.decode_steps}")

        lo, hi = body_joint_limits()
        self._lo = torch.as_tensor(lo, dtype=torch.float32, device=self.device)
        self._hi = torch.as_tensor(hi, dtype=torch.float32, device=self.device)
        stand = motion_to_arrays(standing_motion(CONTEXT_FRAMES, model.cfg.fps), model.fk.cpu(), model.cfg.fps)
        self.model.fk.to(self.device)
        self._stand_feats = torch.as_tensor(stand.features, device=self.device)  # (4, F)
        self._stand_root = torch.as_tensor(stand.root_w, device=self.device)  # (4, 4)
        self._stand_hand = np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.HAND_JOINTS])
        fk = self.model.fk
        with torch.no_grad():
            sp, sr = fk(torch.as_tensor(stand.root_w[0, :3], device=self.device),
                        rotz(torch.as_tensor(stand.root_w[0, 3], device=self.device)) @ rot6d_to_matrix(self._stand_feats[0, feature_slice("root_tilt")]),
                        self._stand_feats[0, feature_slice("joint_pos")])
        wrists = [fk.tree.index(b) for b in c.WRIST_BODIES]
        self._stand_wrist_pos, self._stand_wrist_rot = sp[wrists], sr[wrists]  # (2, 3), (2, 3, 3)
        self._wrist_idx = [fk.tree.index(b) for b in c.WRIST_BODIES]
        # `wrist_errors`: the FK of the pelvis-to-wrist paths only (18 of the tree's 32 bodies, the same wrist poses).
        self._wrist_fk = TorchFK(fk.tree.subtree(c.WRIST_BODIES)).to(self.device)
        arms = (c.ARM_JOINTS_LEFT, c.ARM_JOINTS_RIGHT)
        self._arm_chain = [[k for k in fk.chain(b) if fk.tree.joint_index[k] >= 0 and c.BODY_JOINTS[fk.tree.joint_index[k]] in arm]
                           for b, arm in zip(c.WRIST_BODIES, arms)]
        self._arm_joints = [[int(fk.tree.joint_index[k]) for k in chain] for chain in self._arm_chain]
        self._leveller = FootLeveller(fk, self._lo, self._hi, cfg.level_iters, blend_frames=cfg.level_blend_frames)
        if cfg.refine not in ("wholebody", "arms", "none"):
            raise ValueError(f"PlannerConfig.refine must be 'wholebody', 'arms' or 'none', got {cfg.refine!r}")
        self._refiner = None  # the placo problem of the `wholebody` refinement, built on first use

    @classmethod
    def load(cls, checkpoint: str | os.PathLike = DEFAULT_CHECKPOINT, config: PlannerConfig | None = None,
             device: str = "cpu") -> "InpaintPlanner":
        return cls(load_inpaint_model(checkpoint, device), config, device, checkpoint=str(checkpoint))

    @property
    def fps(self) -> float:
        return float(self.model.cfg.fps)

    # -- one chunk -------------------------------------------------------------

    def _context(self, feats: torch.Tensor, root_w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw context features (N, 4, F) and root states (N, 4, 4) -> model context (N, 4, F + 5), chunk frame (N, 3)."""
        st = self.model.stats
        frame = frame_of(root_w[:, -1])
        ctx_root = (root_in_frame(root_w, frame) - st.root_mean) / st.root_std
        return torch.cat([(feats - st.feat_mean) / st.feat_std, ctx_root], -1), frame

    def decode_tokens(self, ctx: torch.Tensor, cond: torch.Tensor, known: torch.Tensor, num_tokens: int,
                      gen: torch.Generator | None) -> torch.Tensor:
        """MaskGIT decoding: all tokens masked, then `decode_steps` passes; after pass s the
        floor(L cos(pi/2 (s+1)/S)) least confident tokens are masked again. -> (N, L, H)."""
        pose = self.model.pose
        N, L, H = ctx.shape[0], num_tokens, pose.num_heads
        tokens = torch.full((N, L, H), pose.mask_id, dtype=torch.long, device=ctx.device)
        masked = torch.ones(N, L, dtype=torch.bool, device=ctx.device)
        steps = self.config.decode_steps
        for s in range(steps):
            logits = pose(ctx, cond, known, tokens).float()  # (N, L, H, K)
            logp = torch.log_softmax(logits, -1)
            if self.config.temperature > 0:
                probs = torch.softmax(logits / self.config.temperature, -1)
                pick = torch.multinomial(probs.reshape(-1, probs.shape[-1]).cpu(), 1, generator=gen).reshape(N, L, H).to(ctx.device)
            else:
                pick = logp.argmax(-1)
            conf = torch.take_along_dim(logp, pick[..., None], -1)[..., 0].sum(-1)  # (N, L) joint log-prob of the heads
            tokens = torch.where(masked[..., None], pick, tokens)
            n_next = int(math.floor(L * math.cos(0.5 * math.pi * (s + 1) / steps)))
            if n_next <= 0:
                break
            conf = torch.where(masked, conf, torch.full_like(conf, float("inf")))  # decided tokens stay
            remask = torch.zeros_like(masked)
            remask.scatter_(1, conf.argsort(-1)[:, :n_next], True)
            tokens = torch.where(remask[..., None], torch.full_like(tokens, pose.mask_id), tokens)
            masked = remask
        return tokens

    def generate_chunk(self, ctx_feats: torch.Tensor, ctx_root_w: torch.Tensor, wrist_pos_w: torch.Tensor,
                       wrist_rot_w: torch.Tensor, known: torch.Tensor, gen: torch.Generator | None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """One chunk. ctx_feats (N, 4, F) raw, ctx_root_w (N, 4, 4), wrists (N, Tc, 2, 3) / (N, Tc, 2, 3, 3),
        known (N, Tc, 2); Tc = 4L. -> raw features (N, Tc, F), root states (N, Tc, 4)."""
        m, st = self.model, self.model.stats
        ctx, frame = self._context(ctx_feats, ctx_root_w)
        cond_c = (wrist_conditions(wrist_pos_w, wrist_rot_w, frame[:, None]) - st.chunk_cond_mean) / st.chunk_cond_std
        root_c = m.root.trajectory(ctx, cond_c, known) * st.root_std + st.root_mean
        root_w = root_to_world(root_c, frame)  # (N, Tc, 4)
        psi0 = ctx_root_w[:, -1:, 3]
        root_w = torch.cat([root_w[..., :3], (psi0 + wrap_angle(root_w[..., 3] - psi0))[..., None]], -1)  # unwrapped near psi0
        cond_h = (wrist_conditions(wrist_pos_w, wrist_rot_w, frame_of(root_w)) - st.cond_mean) / st.cond_std
        tokens = self.decode_tokens(ctx, cond_h, known, wrist_pos_w.shape[1] // FRAMES_PER_TOKEN, gen)
        feats = m.tokenizer.decode(tokens) * st.feat_std + st.feat_mean
        return feats, root_w

    # -- whole sequences -------------------------------------------------------

    @torch.inference_mode()
    def generate(self, wrist_pos_w: torch.Tensor, wrist_rot_w: torch.Tensor, known: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """Chunked generation (steps 1-4 of the module docstring).

        wrist_pos_w (N, T, 2, 3), wrist_rot_w (N, T, 2, 3, 3), known (N, T, 2) ->
        raw features (N, T, F) and root states (N, T, 4) before post-processing."""
        cfg = self.config
        N, T = wrist_pos_w.shape[:2]
        Lc = FRAMES_PER_TOKEN * cfg.chunk_tokens
        T_pad = max(Lc, -(-T // FRAMES_PER_TOKEN) * FRAMES_PER_TOKEN)
        hold = torch.minimum(torch.arange(T_pad, device=self.device), torch.tensor(T - 1, device=self.device))
        pos, rot, kn = wrist_pos_w[:, hold], wrist_rot_w[:, hold], known[:, hold]  # past the end: hold the last frame
        stride = FRAMES_PER_TOKEN * (cfg.chunk_tokens - cfg.overlap_tokens)
        starts = list(range(0, T_pad - Lc + 1, stride))
        if starts[-1] + Lc < T_pad:
            starts.append(T_pad - Lc)
        gen = torch.Generator().manual_seed(cfg.seed)
        feats = torch.zeros(N, T_pad, FEATURE_DIM, device=self.device)
        root = torch.zeros(N, T_pad, 4, device=self.device)
        ends = [s + Lc for s in starts]

        def read_later(j: int, a: int, b: int) -> bool:
            """Whether frames [a, b) are read after chunk j: by a later chunk's context or its overlap's old part."""
            return any((starts[i] - CONTEXT_FRAMES < b and a < starts[i]) or (starts[i] < b and a < ends[i - 1])
                       for i in range(j + 1, len(starts)))

        # The cross-fades that nothing later reads are done at the end in one call (each was ~1,000 small torch ops
        # for 8 frames: a fifth of the plan's); the blend is per frame, so batching them moves its values by float32
        # rounding only (<= 8e-7 on the demos).
        pending = []  # (start, done, f_old, r_old, f_new, r_new, w) of the deferred cross-fades
        done = 0  # frames [0, done) are written
        for j, start in enumerate(starts):
            if start == 0:
                ctx_f, ctx_r = self._stand_feats.expand(N, -1, -1), self._stand_root.expand(N, -1, -1)
            else:
                ctx_f, ctx_r = feats[:, start - CONTEXT_FRAMES : start], root[:, start - CONTEXT_FRAMES : start]
            win = slice(start, start + Lc)
            f_new, r_new = self.generate_chunk(ctx_f, ctx_r, pos[:, win], rot[:, win], kn[:, win], gen)
            overlap = done - start
            if overlap > 0:
                w = torch.arange(1, overlap + 1, device=self.device, dtype=torch.float32) / (overlap + 1)  # (O,) new chunk's weight
                old = (feats[:, start:done].clone(), root[:, start:done].clone(), f_new[:, :overlap], r_new[:, :overlap], w)
                if read_later(j, start, done):
                    feats[:, start:done], root[:, start:done] = blend_chunks(*old)
                else:
                    pending.append((start, done) + old)
            feats[:, max(done, start) : start + Lc] = f_new[:, max(overlap, 0):]
            root[:, max(done, start) : start + Lc] = r_new[:, max(overlap, 0):]
            done = start + Lc
        if pending:
            f_mix, r_mix = blend_chunks(*(torch.cat([p[k] for p in pending], 1 if k < 6 else 0) for k in range(2, 7)))
            at = 0
            for a, b, *_ in pending:
                feats[:, a:b], root[:, a:b] = f_mix[:, at : at + b - a], r_mix[:, at : at + b - a]
                at += b - a
        return feats[:, :T], root[:, :T]

    @torch.inference_mode()
    def postprocess(self, feats: torch.Tensor, root_w: torch.Tensor, wrist_pos_w: torch.Tensor, wrist_rot_w: torch.Tensor,
                    known: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Raw features (N, T, F) and root states (N, T, 4) -> root_pos (N, T, 3), root_rot (N, T, 3, 3),
        joint_pos (N, T, 29), post-processed as the module docstring says."""
        cfg = self.config
        sigma = cfg.smooth_sigma_frames
        root_w = gaussian_smooth(root_w, sigma)
        root_pos = root_w[..., :3].clone()
        tilt = gaussian_smooth(feats[..., feature_slice("root_tilt")], sigma)
        root_rot = rotz(root_w[..., 3]) @ rot6d_to_matrix(tilt)
        q = gaussian_smooth(feats[..., feature_slice("joint_pos")], sigma)
        q = torch.maximum(torch.minimum(q, self._hi), self._lo)
        contact = feats[..., feature_slice("foot_contact")] > 0.5  # (N, T, 2)
        if cfg.level_feet:  # before the height step: it has to see the levelled soles
            q = self._leveller(root_pos, root_rot, q, contact)
        if cfg.feet_on_ground or cfg.lock_feet:
            foot_pos, foot_rot = self._leveller.foot_poses(root_pos, root_rot, q)  # (N, T, 2, 3), (N, T, 2, 3, 3)
        if cfg.feet_on_ground:
            sole_z = sole_heights(foot_pos, foot_rot)  # (N, T, 2)
            ground = torch.where(contact, sole_z, torch.full_like(sole_z, float("inf"))).min(-1).values
            ground = torch.where(contact.any(-1), ground, torch.clamp(sole_z.min(-1).values, max=0.0))
            root_pos[..., 2] -= ground
        if cfg.lock_feet and root_pos.shape[1] > 1:
            foot_xy = foot_pos[..., :2]  # (N, T, 2, 2); a vertical root shift leaves them unchanged
            planted = (contact[:, 1:] & contact[:, :-1]).float()  # (N, T-1, 2)
            step = foot_xy[:, 1:] - foot_xy[:, :-1]  # (N, T-1, 2, 2)
            mean_step = (step * planted[..., None]).sum(-2) / planted.sum(-1, keepdim=True).clamp(min=1.0)
            shift = torch.cat([torch.zeros_like(mean_step[:, :1]), -torch.cumsum(mean_step, 1)], 1)  # (N, T, 2)
            root_pos[..., :2] += shift
        if cfg.refine == "arms":
            for _ in range(cfg.refine_iters):
                q = self._refine_arms(root_pos, root_rot, q, wrist_pos_w, wrist_rot_w, known)
        return root_pos, root_rot, q

    def refine_wholebody(self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor, contact: torch.Tensor,
                         wrist_pos_w: torch.Tensor, wrist_rot_w: torch.Tensor, known: torch.Tensor,
                         hand_joint_pos: np.ndarray | None = None, feet: Sequence[FootTrajectory | None] | None = None,
                         solve_frames: int | None = None, start_frame: int = 0
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[RefineReport]]:
        """The `wholebody` refinement (`wbm.motion.refine.WholeBodyRefiner`) of post-processed sequences, one per
        batch entry: root_pos (N, T, 3), root_rot (N, T, 3, 3), q (N, T, 29), contact (N, T, 2) the model's foot
        contact flags, wrist targets (N, T, 2, 3) / (N, T, 2, 3, 3), known (N, T, 2), hand_joint_pos optional
        (N, T, 14); `feet` optional per sequence: footsteps (T frames) the feet follow instead of the contact flags,
        with the network's pelvis carried along with them (module docstring, "Stepping"); `solve_frames`: only the first
        frames are solved (`WholeBodyRefiner.refine`; the caller drops the rest, the lead-out). -> root_pos (N, T, 3),
        root_quat (N, T, 4) wxyz, q (N, T, 29) float64 and a report per sequence."""
        if self._refiner is None:
            from wbm.motion.refine import WholeBodyRefiner

            try:
                self._refiner = WholeBodyRefiner(self.config.wholebody)
            except ImportError as e:  # placo is not installed on every machine (the GPU one lacks it)
                raise ImportError(f"PlannerConfig.refine='wholebody' needs placo ({e}); plan with refine='none' or "
                                  f"'arms' (`--refine none`) where it is missing") from e
        rp, rq, qq = (x.double().cpu().numpy() for x in (root_pos, matrix_to_quat(root_rot), q))
        tp = wrist_pos_w.double().cpu().numpy()
        tq = matrix_to_quat(wrist_rot_w).double().cpu().numpy()
        kn, ct = known.cpu().numpy(), contact.cpu().numpy()
        N, T = rp.shape[:2]
        out_p, out_q, out_j, reports = np.empty_like(rp), np.empty_like(rq), np.empty_like(qq), []
        for n in range(N):
            hand = None if hand_joint_pos is None else np.asarray(hand_joint_pos[n], dtype=np.float64)
            feet_n = None if feet is None else feet[n]
            prior_pos, prior_quat = rp[n], rq[n]
            if feet_n is not None:
                from wbm.motion.stepping import carry_with_body

                prior_pos, prior_quat = carry_with_body(prior_pos, prior_quat, feet_n.body)
            motion = Motion(fps=self.fps, root_pos=prior_pos, root_quat=prior_quat, joint_pos=qq[n], hand_joint_pos=hand)
            refined, report = self._refiner.refine(motion, tp[n], tq[n], kn[n], ct[n], feet=feet_n, solve_frames=solve_frames,
                                                   start_frame=start_frame)
            out_p[n], out_q[n], out_j[n] = refined.root_pos, refined.root_quat, refined.joint_pos
            reports.append(report)
        return out_p, out_q, out_j, reports

    def _step_where_needed(self, refined, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor,
                           contact: torch.Tensor, wrist_pos_w: torch.Tensor, wrist_rot_w: torch.Tensor,
                           known: torch.Tensor, hand_joint_pos: np.ndarray | None, n_lead: int, stop: int,
                           skip: Sequence[bool] | None = None):
        """`refined` (the output of `refine_wholebody` with the network's contacts, lead-in and lead-out included)
        with every sequence that must step refined again with footsteps (module docstring, "Stepping"). Inputs as
        `refine_wholebody`'s; frames [n_lead, stop) are the sequence's own (before: the lead-in, after: the lead-out);
        sequences marked in `skip` (they walk, `_walks`) are left as they are."""
        out_p, out_q, out_j, reports = refined
        cfg = self.config.stepping_config
        T = root_pos.shape[1]
        clip_contact = contact[:, n_lead:stop].cpu().numpy()  # (N, stop - n_lead, 2)
        clip_pos = wrist_pos_w[:, n_lead:stop].double().cpu().numpy()
        clip_known = known[:, n_lead:stop].cpu().numpy()
        start = None  # (feet, ankle height, COM) of the standing keyframe, computed where some sequence may step
        for n, report in enumerate(reports):
            if skip is not None and skip[n]:
                continue
            clip = report.sliced(n_lead, stop)
            if not (clip.unreachable.any() or clip.qp_failed.any()):
                continue  # reached with the network's feet: nothing to step for
            xy = footstep_targets_xy(clip_pos[n], clip_known[n])
            if xy is None:
                continue
            start = start or start_feet_and_com()
            feet0, ankle_z, com0 = start
            try:
                steps = plan_footsteps(xy, self.fps, feet0, cfg)
            except ValueError as e:  # the steps do not fit in the clip: the planted plan stays, with its residuals
                reports[n] = dataclasses.replace(report, stepping_note=f"no footsteps: {e}")
                continue
            if not steps:
                continue  # out of reach by height or orientation, not by distance: stepping does not help
            if not clip_contact[n].all():
                reports[n] = dataclasses.replace(report, stepping_note="the network steps itself; its steps are kept")
                continue
            feet = render_footsteps(shift_footsteps(steps, n_lead / self.fps), feet0, ankle_z, com0, T, self.fps,
                                    cfg.timing)
            sl = slice(n, n + 1)
            hand = None if hand_joint_pos is None else hand_joint_pos[sl]
            p, qt, j, (rep,) = self.refine_wholebody(root_pos[sl], root_rot[sl], q[sl], contact[sl], wrist_pos_w[sl],
                                                     wrist_rot_w[sl], known[sl], hand, feet=[feet], solve_frames=stop,
                                                     start_frame=n_lead)
            out_p[n], out_q[n], out_j[n] = p[0], qt[0], j[0]
            reports[n] = dataclasses.replace(rep, footsteps=tuple(steps))
        return out_p, out_q, out_j, reports

    def _walks(self, wrist_pos: np.ndarray, known: np.ndarray, n_lead: int, num_frames: int) -> list:
        """Per sequence, the walk its targets ask for (`wbm.motion.walking.plan_walk`; None: no walk): wrist_pos
        (N, T, 2, 3) and known (N, T, 2) the sequences' own frames; the feet are rendered on `num_frames` frames
        with the sequence's frame 0 at `n_lead` (module docstring, "Walking")."""
        if not (self.config.stepping and self.config.refine == "wholebody"):
            return [None] * wrist_pos.shape[0]
        walks = []
        for n in range(wrist_pos.shape[0]):
            xy = footstep_targets_xy(wrist_pos[n], known[n])
            walks.append(None if xy is None else plan_walk(xy, self.fps, self.config.stepping_config, self.config.walk_config,
                                                           num_frames, n_lead))
        return walks

    @staticmethod
    def _in_walking_frames(pos: torch.Tensor, rot: torch.Tensor, walks: Sequence) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's wrist targets: those of each walking sequence moved into its walking body's frame
        (`wbm.motion.walking.to_body_frame`), so the network plans the upper body in place; others as given."""
        if all(w is None for w in walks):
            return pos, rot

        pos, rot = pos.clone(), rot.clone()
        for n, w in enumerate(walks):
            if w is None:
                continue
            p, qt = to_body_frame(pos[n].double().cpu().numpy(), matrix_to_quat(rot[n]).double().cpu().numpy(), w.feet.body)
            pos[n] = torch.as_tensor(p, dtype=pos.dtype, device=pos.device)
            rot[n] = quat_to_matrix(torch.as_tensor(qt, dtype=pos.dtype, device=pos.device))
        return pos, rot

    def _refine_arms(self, root_pos, root_rot, q, target_pos, target_rot, known) -> torch.Tensor:
        """One damped-least-squares step of both arms toward the known wrist targets."""
        cfg, fk = self.config, self.model.fk
        body_pos, body_rot = fk(root_pos, root_rot, q)
        anchors, axes = fk.joint_frames(body_pos, body_rot)
        q = q.clone()
        for side in range(2):
            chain, joints = self._arm_chain[side], self._arm_joints[side]
            w = self._wrist_idx[side]
            p_w, R_w = body_pos[..., w, :], body_rot[..., w, :, :]
            e_pos = target_pos[..., side, :] - p_w  # (N, T, 3)
            e_rot = _quat_to_rotvec(matrix_to_quat(target_rot[..., side, :, :] @ R_w.transpose(-1, -2)))
            a = axes[..., chain, :]  # (N, T, 7, 3)
            J_pos = torch.cross(a, (p_w[..., None, :] - anchors[..., chain, :]), dim=-1)
            J = torch.cat([J_pos, cfg.refine_rot_weight * a], -1).transpose(-1, -2)  # (N, T, 6, 7)
            e = torch.cat([e_pos, cfg.refine_rot_weight * e_rot], -1)[..., None]  # (N, T, 6, 1)
            A = J.transpose(-1, -2) @ J + cfg.refine_damping * torch.eye(len(chain), device=q.device)
            dq = torch.linalg.solve(A, J.transpose(-1, -2) @ e)[..., 0]  # (N, T, 7)
            idx, dist = _nearest_known(known[..., side])
            fade = torch.exp(-dist / cfg.refine_fade_frames)  # 1 on known frames, 0 with none known
            dq = torch.take_along_dim(dq, idx[..., None], 1) * fade[..., None]
            q[..., joints] = q[..., joints] + gaussian_smooth(dq, cfg.smooth_sigma_frames)
        return torch.maximum(torch.minimum(q, self._hi), self._lo)

    def _lead_out(self, pos: torch.Tensor, rot: torch.Tensor, known: torch.Tensor):
        """Append `lead_out_frames` frames holding the last frame's targets (known where the last frame's are).
        -> pos, rot, known, frames added."""
        n = self.config.lead_out_frames
        if n <= 0:
            return pos, rot, known, 0
        N = pos.shape[0]
        return (torch.cat([pos, pos[:, -1:].expand(N, n, 2, 3)], 1), torch.cat([rot, rot[:, -1:].expand(N, n, 2, 3, 3)], 1),
                torch.cat([known, known[:, -1:].expand(N, n, 2)], 1), n)

    def _lead_in(self, pos: torch.Tensor, rot: torch.Tensor, known: torch.Tensor):
        """Prepend `lead_in_frames` frames of minimum-jerk motion from the standing wrists to the
        first frame's targets (known where the first frame's are). -> pos, rot, known, frames added."""
        n = self.config.lead_in_frames
        p0 = self._stand_wrist_pos.to(pos.dtype)
        far = ((pos[:, 0] - p0).norm(dim=-1) > self.config.lead_in_threshold_m) & known[:, 0]  # (N, 2)
        if n <= 0 or not bool(far.any()):
            return pos, rot, known, 0
        N = pos.shape[0]
        u = torch.arange(n, device=pos.device, dtype=pos.dtype) / n
        s = 10 * u**3 - 15 * u**4 + 6 * u**5  # (n,) minimum-jerk time scaling, 0 -> 1
        r0 = self._stand_wrist_rot.to(pos.dtype)
        lead_p = p0 + (pos[:, :1] - p0) * s[None, :, None, None]  # (N, n, 2, 3)
        lead_r = slerp_matrix(r0.expand(N, n, 2, 3, 3), rot[:, :1].expand(N, n, 2, 3, 3), s[None, :, None].expand(N, n, 2))
        lead_k = known[:, :1].expand(N, n, 2)
        return torch.cat([lead_p, pos], 1), torch.cat([lead_r, rot], 1), torch.cat([lead_k, known], 1), n

    def plan_batch(
        self,
        wrist_pos: np.ndarray,
        wrist_quat: np.ndarray,
        known_mask: np.ndarray | None = None,
        hand_joint_pos: np.ndarray | None = None,
        meta: dict | None = None,
    ) -> list[Motion]:
        """Plan N motions at the model's fps (robot frame).

        Args:
            wrist_pos: (N, T, 2, 3) `*_wrist_yaw_link` targets (left, right), m.
            wrist_quat: (N, T, 2, 4) wxyz.
            known_mask: (N, T, 2) bool, True = the (frame, wrist) target is given; default all True.
                Unknown targets' values are ignored (they may be anything finite).
            hand_joint_pos: optional (N, T, 14) Dex3 joints carried into the motions.
        """
        return self.plan_batch_with_reports(wrist_pos, wrist_quat, known_mask, hand_joint_pos, meta)[0]

    @torch.inference_mode()  # no autograd bookkeeping (the raw network 9 % faster than under no_grad)
    def plan_batch_with_reports(
        self,
        wrist_pos: np.ndarray,
        wrist_quat: np.ndarray,
        known_mask: np.ndarray | None = None,
        hand_joint_pos: np.ndarray | None = None,
        meta: dict | None = None,
    ) -> tuple[list[Motion], list[RefineReport | None]]:
        """`plan_batch` and, per sequence, the `wholebody` refinement's per-frame report (None with the
        other `refine` settings)."""
        wp = np.asarray(wrist_pos, dtype=np.float32)
        wq = np.asarray(wrist_quat, dtype=np.float32)
        if wp.ndim != 4 or wp.shape[2:] != (2, 3):
            raise ValueError(f"plan_batch: wrist_pos has shape {wp.shape}, expected (N, T, 2, 3)")
        N, T = wp.shape[:2]
        if wq.shape != (N, T, 2, 4):
            raise ValueError(f"plan_batch: wrist_quat has shape {wq.shape}, expected ({N}, {T}, 2, 4) wxyz")
        known = np.ones((N, T, 2), dtype=bool) if known_mask is None else np.asarray(known_mask, dtype=bool)
        if known.shape != (N, T, 2):
            raise ValueError(f"plan_batch: known_mask has shape {known.shape}, expected ({N}, {T}, 2)")
        if T < 1:
            raise ValueError("plan_batch: T must be at least 1 frame")
        wp = np.where(known[..., None], wp, 0.0)
        wq = np.where(known[..., None], wq, np.array([1.0, 0, 0, 0], dtype=np.float32))
        if not (np.isfinite(wp).all() and np.isfinite(wq).all()):
            raise ValueError("plan_batch: known wrist targets contain NaN/inf")
        if hand_joint_pos is not None and np.asarray(hand_joint_pos).shape != (N, T, c.NUM_HAND_JOINTS):
            raise ValueError(f"plan_batch: hand_joint_pos has shape {np.asarray(hand_joint_pos).shape}, expected ({N}, {T}, 14)")
        dev = self.device
        pos_t = torch.as_tensor(wp, device=dev)
        rot_t = quat_to_matrix(torch.as_tensor(wq, device=dev))
        known_t = torch.as_tensor(known, device=dev)
        with torch.inference_mode():
            pos_t, rot_t, known_t, n_lead = self._lead_in(pos_t, rot_t, known_t)
            pos_t, rot_t, known_t, n_out = self._lead_out(pos_t, rot_t, known_t)
            stop = n_lead + T  # frames [n_lead, stop) are the sequence's own
            walks = self._walks(wp, known, n_lead, pos_t.shape[1])
            net_pos, net_rot = self._in_walking_frames(pos_t, rot_t, walks)
            feats, root_w = self.generate(net_pos, net_rot, known_t)
            root_pos, root_rot, q = self.postprocess(feats, root_w, net_pos, net_rot, known_t)
            if self.config.refine == "wholebody":
                hand = None
                if hand_joint_pos is not None:
                    hand = np.asarray(hand_joint_pos, dtype=np.float64)
                    hand = np.concatenate([np.repeat(hand[:, :1], n_lead, 1), hand, np.repeat(hand[:, -1:], n_out, 1)], 1)
                contact = feats[..., feature_slice("foot_contact")] > 0.5  # (N, T', 2), as `postprocess`
                # The lead-in and lead-out frames are dropped below: not solved. The first frame the plan keeps is
                # solved as a first frame (converged from the prior's); solving the lead-in first instead took 15 %
                # more QPs on the five demos (0.925x refinement CPU time without them, in-process, load ~2) for
                # plans as good: wrist error mean 0.040-0.052 -> 0.039-0.051 cm, max, jerk (+-0.1 rad/s^3), foot
                # slide and velocity violations (0) unchanged; the joints differ in the posture's null space by
                # <= 0.041 rad on the first 10 frames, <= 0.006 rad after 60.
                refined = self.refine_wholebody(root_pos, root_rot, q, contact, pos_t, rot_t, known_t, hand,
                                                feet=[None if w is None else w.feet for w in walks], solve_frames=stop,
                                                start_frame=n_lead)
                if self.config.stepping:
                    refined = self._step_where_needed(refined, root_pos, root_rot, q, contact, pos_t, rot_t, known_t,
                                                      hand, n_lead, stop, skip=[w is not None for w in walks])
                root_pos, quat, q, reports = refined
                reports = [r if w is None else dataclasses.replace(r, footsteps=w.footsteps) for r, w in zip(reports, walks)]
                root_pos, quat, q = root_pos[:, n_lead:stop], quat[:, n_lead:stop], q[:, n_lead:stop]
                reports = [r.sliced(n_lead, stop) for r in reports]
            else:
                root_pos, root_rot, q = root_pos[:, n_lead:stop], root_rot[:, n_lead:stop], q[:, n_lead:stop]
                quat = matrix_to_quat(root_rot)
                root_pos, quat, q = (x.double().cpu().numpy() for x in (root_pos, quat, q))
                reports = [None] * N
        motions = []
        for n in range(N):
            qn = quat_sign_continuous(quat[n])
            hand = np.tile(self._stand_hand, (T, 1)) if hand_joint_pos is None else np.asarray(hand_joint_pos[n], dtype=np.float64)
            meta_n = {"planner": "inpaint", **(meta or {})}
            if reports[n] is not None and reports[n].footsteps:
                meta_n["footsteps"] = [s.to_json() for s in reports[n].footsteps]
            if reports[n] is not None and reports[n].stepping_note:
                meta_n["stepping_note"] = reports[n].stepping_note
            motions.append(Motion(fps=self.fps, root_pos=root_pos[n], root_quat=qn, joint_pos=q[n], hand_joint_pos=hand,
                                  meta=meta_n))
        return motions, reports

    def inbetween(self, context: Motion, target_pos: np.ndarray, target_quat: np.ndarray,
                  target_known: Sequence[bool] = (True, True)) -> tuple[Motion, int]:
        """MotionBricks-style in-betweening: from the last 4 frames of `context` to a wrist target
        (2, 3) / (2, 4) whose time is not given. The root module's duration head picks the
        length (6-16 tokens); returns the generated frames (after the context) and that length."""
        m, st = self.model, self.model.stats
        arr = motion_to_arrays(context, m.fk, self.fps)
        ctx_f = torch.as_tensor(arr.features[-CONTEXT_FRAMES:], device=self.device)[None]
        ctx_r = torch.as_tensor(arr.root_w[-CONTEXT_FRAMES:], device=self.device)[None]
        if ctx_f.shape[1] < CONTEXT_FRAMES:
            raise ValueError(f"inbetween: context has {ctx_f.shape[1]} frames, expected at least {CONTEXT_FRAMES}")
        tp = torch.as_tensor(np.asarray(target_pos, dtype=np.float32), device=self.device)[None, None]  # (1, 1, 2, 3)
        tr = quat_to_matrix(torch.as_tensor(np.asarray(target_quat, dtype=np.float32), device=self.device))[None, None]
        tk = torch.as_tensor(np.asarray(target_known, dtype=bool), device=self.device)[None]  # (1, 2)
        with torch.inference_mode():
            ctx, frame = self._context(ctx_f, ctx_r)
            cond_c = (wrist_conditions(tp, tr, frame[:, None]) - st.chunk_cond_mean) / st.chunk_cond_std
            L = int(m.root.predict_num_tokens(ctx, cond_c[:, 0], tk)[0])
            Tc = FRAMES_PER_TOKEN * L
            pos = tp.expand(1, Tc, 2, 3)
            rot = tr.expand(1, Tc, 2, 3, 3)
            known = torch.zeros(1, Tc, 2, dtype=torch.bool, device=self.device)
            known[:, -1] = tk
            gen = torch.Generator().manual_seed(self.config.seed)
            feats, root_w = self.generate_chunk(ctx_f, ctx_r, pos, rot, known, gen)
            root_pos, root_rot, q = self.postprocess(feats, root_w, pos, rot, known)
        hand = np.tile(self._stand_hand if context.hand_joint_pos is None else context.hand_joint_pos[-1], (Tc, 1))
        if self.config.refine == "wholebody":
            contact = feats[..., feature_slice("foot_contact")] > 0.5
            rp, quat, qj, _ = self.refine_wholebody(root_pos, root_rot, q, contact, pos, rot, known, hand[None])
            rp, quat, qj = rp[0], quat[0], qj[0]
        else:
            rp, quat, qj = (x[0].double().cpu().numpy() for x in (root_pos, matrix_to_quat(root_rot), q))
        motion = Motion(fps=self.fps, root_pos=rp, root_quat=quat, joint_pos=qj, hand_joint_pos=hand,
                        meta={"planner": "inpaint.inbetween"})
        return motion, L

    def wrist_errors(self, motion: Motion, target_pos: np.ndarray, target_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame wrist position (m) and orientation (rad) errors `(T, 2)` of `motion` to its targets."""
        fk = self._wrist_fk
        dt = torch.float64
        with torch.inference_mode():
            pos, rot = fk(torch.as_tensor(motion.root_pos, dtype=dt, device=self.device),
                          quat_to_matrix(torch.as_tensor(motion.root_quat, dtype=dt, device=self.device)),
                          torch.as_tensor(motion.joint_pos, dtype=dt, device=self.device))
        wrists = [fk.tree.index(b) for b in c.WRIST_BODIES]
        p = pos[:, wrists].cpu().numpy()
        R = rot[:, wrists].cpu().numpy()
        Rt = quat_to_matrix(torch.as_tensor(np.asarray(target_quat), dtype=dt)).numpy()
        cos = np.clip((np.einsum("tkij,tkij->tk", R, Rt) - 1.0) / 2.0, -1.0, 1.0)
        return np.linalg.norm(p - np.asarray(target_pos), axis=-1), np.arccos(cos)


def blend_chunks(f_old: torch.Tensor, r_old: torch.Tensor, f_new: torch.Tensor, r_new: torch.Tensor, w: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-fade two chunks over their overlap: features (N, O, F) and root states (N, O, 4) with the
    new chunk's weight w (O,). Features and root position mix linearly; the root orientation
    Rz(psi) * tilt is slerped and split back into heading and tilt."""
    wf = w[None, :, None]
    f_mix = (1.0 - wf) * f_old + wf * f_new
    tilt = feature_slice("root_tilt")
    R_old = rotz(r_old[..., 3]) @ rot6d_to_matrix(f_old[..., tilt])
    R_new = rotz(r_new[..., 3]) @ rot6d_to_matrix(f_new[..., tilt])
    R_mix = slerp_matrix(R_old, R_new, w[None].expand(R_old.shape[:2]))
    psi = yaw_of_matrix(R_mix)
    psi = r_old[..., 3] + wrap_angle(psi - r_old[..., 3])  # keep the unwrapped heading
    f_mix[..., tilt] = matrix_to_rot6d(rotz(psi).transpose(-1, -2) @ R_mix)
    r_mix = torch.cat([(1.0 - wf) * r_old[..., :3] + wf * r_new[..., :3], psi[..., None]], -1)
    return f_mix, r_mix


# ---------------------------------------------------------------------------
# From a demo: the same targets as the IK planner (`wbm.motion.plan`)


def plan_from_demo(
    demo_path: str | os.PathLike,
    planner: InpaintPlanner | None = None,
    hand_ref: str | os.PathLike | None = None,
    standoff: float | None = None,
):
    """Plan a demo with the inpainting planner; returns a `wbm.motion.plan.Plan`.

    Targets come from the IK planner's code path: `robot_frame_from_demo` places the
    robot, the G1 `*_wrist_yaw_link` targets are the retargeted Dex3 wrists of
    `<demo>.dex3_ref.npz` when present (`hand_ref` or beside the demo), else
    `human_wrist_to_g1_wrist` of the demo's wrists, both moved into the robot frame by
    `world_to_robot`; hand joints come from the same Dex3 reference (else the open hand).
    The demo is resampled to the model's fps for planning and the motion back to the demo's.
    """
    planner = planner or InpaintPlanner.load()
    standoff = DEFAULT_STANDOFF if standoff is None else standoff
    demo_path = pathlib.Path(demo_path)
    demo = load_demo(demo_path)
    T = demo.num_frames
    if hand_ref is None:
        hand_ref = default_dex3_ref(demo_path)
    hand, g1_wrist, hand_reference = None, None, "open"
    if hand_ref is not None:
        hand, g1_wrist = load_dex3_hand_reference(pathlib.Path(hand_ref), T)
        hand_reference = "dex3_ref"
    robot_pos, robot_quat = robot_frame_from_demo(demo.wrist_pos, demo.object_pos, standoff)
    g1_pos_w, g1_quat_w = g1_wrist if g1_wrist is not None else human_wrist_to_g1_wrist(demo.wrist_pos, demo.wrist_quat)
    target_pos, target_quat = world_to_robot(g1_pos_w, g1_quat_w, robot_pos, robot_quat)
    target_pos, target_quat = np.asarray(target_pos), np.asarray(target_quat)
    if hand is None:
        hand = np.zeros((T, c.NUM_HAND_JOINTS))  # the open Dex3 hand, as the IK planner
    fps = float(demo.fps)
    tp, tq, th = target_pos, target_quat, hand
    if fps != planner.fps:
        tp = resample_linear(target_pos.reshape(T, -1), fps, planner.fps).reshape(-1, 2, 3)
        tq = np.stack([resample_quat(target_quat[:, k], fps, planner.fps) for k in range(2)], 1)
        th = resample_linear(hand, fps, planner.fps)
    motions, reports = planner.plan_batch_with_reports(tp[None], tq[None], None, th[None],
                                                       meta={"demo": str(demo_path), "standoff": standoff})
    motion, report = motions[0], reports[0]
    if fps != planner.fps:
        motion = resample_motion(motion, fps)
        motion = dataclasses.replace(motion, root_pos=motion.root_pos[:T], root_quat=motion.root_quat[:T],
                                     joint_pos=motion.joint_pos[:T], hand_joint_pos=hand)
    if report is not None and fps == planner.fps:  # the refinement's: the MuJoCo FK of these frames, these targets
        pos_err, rot_err = report.pos_err, report.rot_err
    else:
        pos_err, rot_err = planner.wrist_errors(motion, target_pos, target_quat)
    thresholds = ik_config()
    settings = dict(dataclasses.asdict(planner.config), checkpoint=planner.checkpoint, standoff=standoff)
    return Plan(
        motion=motion,
        target_pos=target_pos,
        target_quat=target_quat,
        target_frames=tuple(c.WRIST_BODIES),
        world_from_robot_pos=np.asarray(robot_pos),
        world_from_robot_quat=np.asarray(robot_quat),
        planner="inpaint",
        planner_settings=settings,
        wrist_pos_err=pos_err,
        wrist_rot_err=rot_err,
        unreachable=(pos_err > thresholds.unreachable_pos_m).any(1) | (rot_err > thresholds.unreachable_rot_rad).any(1),
        hand_reference=hand_reference,
        demo_path=str(demo_path),
        demo_sha256=file_sha256(demo_path),
    )
