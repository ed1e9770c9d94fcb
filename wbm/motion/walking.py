"""Walking from wrist targets that travel: footsteps along the targets' path, the COM of a linear
inverted pendulum over them, and the foot trajectories the whole-body solvers follow.

When the wrist targets travel (their midpoint moves faster than `WalkConfig.travel_speed_mps` while they leave
the reach of the planted feet, `wbm.motion.stepping.SteppingConfig`'s trigger, along a path that goes
`travel_min_m` or more; or the body they ask for turns more than `turn_trigger_rad`: the wrists' facing turning,
with both wrists carried around the feet, `body_turn`), the plan walks instead of shuffling toward them:

1. **Path** (`support_path`): the support centre (the ankles' midpoint and heading, as
   `stepping.feet_centre`) the targets ask for on every frame. The heading is the torso's facing read from the
   wrists (the normal of the right-to-left wrist line, which stays across the body when arms swing or carry), or
   the midpoint's direction of motion where the wrists are too close together to tell; it is taken relative to
   the first frame's. The centre keeps the wrists' midpoint where the first frame has it relative to the
   standing feet: centre(t) = midpoint(t) - R(yaw(t)) offset_0. Both are smoothed in time (`path_smooth_s`)
   so that arm swing and reaches do not move the feet.
2. **Footsteps** (`plan_walk_footsteps`): alternating steps whose timing follows the path's speed (period
   `period_slow_s` at rest to `period_fast_s` at `fast_speed_mps`, of which `double_support_fraction` in double
   support); each swing foot lands where it stands nominally about the path's pose half a period after
   landing, so the feet straddle the body as it passes (at constant speed the midpoint of the feet at each
   landing is the path's pose then). A step is taken only where a foot is more than `pos_tol_m` / `yaw_tol_rad`
   from that place: walking starts when the path starts (turning on the spot, side-stepping and backing are
   the same rule) and stops with both feet at their nominal places about the path's last pose. Each landing is
   kept within reach of the stance foot (`max_forward_m`, `max_backward_m`, `min_width_m`, `max_width_m`,
   `max_turn_out_rad`, `max_turn_in_rad`, in the stance foot's frame): the feet never cross.
3. **COM** (`lipm_com`): the zero-moment point (ZMP) moves from the standing COM over the first stance foot's
   sole, sits on each stance sole during its single support, moves linearly to the next in double support and
   returns between the feet when the walk stops; the COM is the linear inverted pendulum's
   (c - z/g c'' = p, height `z` = the standing COM's) trajectory for that ZMP with the COM at rest at both ends
   of the clip: the bounded (infinite-preview) solution of Kajita's ZMP preview control, solved as one banded
   linear system. The COM thus leaves the stance foot's polygon in single support as a walking COM does; the
   whole-body solvers track it as a soft task.
4. **Feet** (`render_walk`): each swing lifts the foot over the first 40 % of it to `clearance_m`, carries it
   (minimum jerk in position and heading) over u = 0.1-0.9 and sets it down flat; planted feet do not move. The
   result is a `stepping.FootTrajectory` whose `body` frame (the COM less its standing offset from the feet,
   with the feet's heading) carries the upper body.

One source of root motion per plan: the footsteps and this COM. The hybrid planner (`wbm.inpaint.planner`)
hands the network the wrist targets in the walking body's frame (`to_body_frame`), so its root module plans
the upper body in place (the network's library has almost no walking), and carries the network's pelvis along
the body frame (`stepping.carry_with_body`) before the whole-body refinement follows the footsteps. The IK
planner gets the same footsteps and COM (`stepping.plan_with_stepping`).

Frames: the robot frame of the standing keyframe (pelvis above the origin facing +x, floor z = 0), as
`wbm.motion.stepping`.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import scipy.linalg
import scipy.ndimage

from wbm.math import quat_mul
from wbm.motion.format import standing_motion
from wbm.motion.ik import _cached_solver
from wbm.motion.kinematics import com_positions
from wbm.motion.stepping import (
    FootTrajectory,
    Footstep,
    LEFT,
    RIGHT,
    SteppingConfig,
    out_of_reach_frames,
    _rot2,
    _wrap,
    _yaw_quat,
    feet_centre,
    nominal_feet,
    sole_centre_xy,
    start_feet_and_com,
    swing_foot_tracks,
)

GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class WalkConfig:
    """When and how a plan walks (build with `walk_config()`)."""

    travel_speed_mps: float = 0.15
    """Walk when the wrists' midpoint (smoothed by `path_smooth_s`) moves faster than this on some frame on which
    the targets are out of the planted feet's reach (`SteppingConfig`) and the path travels `travel_min_m`; other
    targets out of reach shuffle (`stepping.plan_footsteps`). The shipped table-top demos move the midpoint at up
    to 0.35 m/s but stay within reach; the library's slowest side walks at 0.15 m/s."""
    travel_min_m: float = 1.0
    """... and walk only if the support path (`support_path`) goes this far from the start, or the shuffle steps
    (`stepping.plan_footsteps`) do not fit in the clip: a reach that a few shuffle steps serve (the stepping tests'
    0.9 m reach: its path goes 0.8 m, at up to 0.36 m/s) keeps them."""
    turn_trigger_rad: float = 1.6
    """Also walk (turn on the spot) when the body the targets ask for (`body_turn`: the wrists' facing, as far as both
    wrists go around the feet with it) turns more than this from the first frame's: beyond what a person standing
    reaches by twisting (trunk and hips together, about 90 deg), so a plan steps where a person would. Below it
    the waist and arms take the turn with the feet planted (the G1's waist yaw alone spans +-2.62 rad). Measured
    facing ranges: the shipped table-top demos 0.72 rad at most (mug_pick_place: one hand reaches across); the
    library's planted-feet programs up to 1.53 (`table_pick_place`, 19 of 28 clips above 1 rad; `torso_turn` 1.38,
    21 of 40), which the earlier 1.0 turned on the spot (two held-out clips: COM outside support on 26-28 % of
    their frames, jerk ~285 rad/s^3 against the clips' ~22); the stepping `pivot` programs 1.58-3.26;
    `wbm.motion.probes`' `turn_spot` 3.14. One arm reaching across turns the facing up to 2.1 rad (`cross_reach`)
    but not the body (`body_turn` ~0)."""
    turn_agree_fraction: float = 0.3
    """A turn of the wrists' facing counts (`body_turn`) as far as each wrist's bearing from the feet turns at least
    this fraction of it. Measured at the facing's peak, bearing turn / facing turn (the smaller wrist): the
    library's pivots (23 clips, feet turning 1.6-3.2 rad) 0.60-1.00 (a pivot that also travels moves the wrists
    off their circle about the start feet); the waiting wrist of a one-arm `cross_reach` 0.00; so about half the
    smallest pivot's."""
    path_smooth_s: float = 0.3
    """Std (s) of the Gaussian over the path (position and heading): arm swing at a step's 1-2 Hz is left to the
    arms."""
    min_wrist_spread_m: float = 0.12
    """The wrists' horizontal spread below which their line gives no facing (the direction of motion does)."""
    period_slow_s: float = 0.8
    """Step period (lift to the next lift) when the path is at rest (turning on the spot, the first steps)."""
    period_fast_s: float = 0.45
    """... at `fast_speed_mps` (G1 at 1 m/s: 45 cm steps; its legs are 0.6 m) ..."""
    fast_speed_mps: float = 1.0
    period_min_s: float = 0.33
    """... and above it the period shrinks as 1 / speed, keeping the 45 cm steps (a quicker cadence, as a person's
    grows with speed), down to this at 1.36 m/s; faster, the steps lengthen to `max_forward_m` (0.5 m at 1.5 m/s).
    With the period held at 0.45 s the steps hit `max_forward_m` at 1.1 m/s and the wrists ran ahead of the feet: no
    draw of a 1.1-1.25 m/s walk (12 per clip) met the library's 1 cm acceptance."""
    turn_radius_m: float = 0.5
    """A turn at w rad/s sets the period as a walk at w * this m/s (0.3: the `turn_spot` probe's 180 deg in 4 s
    ended 23 deg short when the clip ended 1 s after the turn; 0.5: 7 deg short; the clip now ends 1.5 s after)."""
    double_support_fraction: float = 0.25
    """Of each period, the double support before the swing."""
    first_shift_s: float = 0.5
    """Double support before the first swing of a walk: the ZMP moves over the first stance foot."""
    settle_s: float = 0.5
    """After the last landing of a walk the ZMP returns between the feet."""
    clearance_m: float = 0.05
    """Swing height of the ankle."""
    max_forward_m: float = 0.5
    """Landing at most this far ahead of the stance foot, in its frame."""
    max_backward_m: float = 0.3
    min_width_m: float = 0.17
    """Landing at least this far to the side of the stance foot (its ankle frame; the soles are ~10 cm wide)."""
    max_width_m: float = 0.45
    max_turn_out_rad: float = 0.7
    """A landing foot turns at most this much away from the stance foot's heading (a left foot to the left)."""
    max_turn_in_rad: float = 0.3
    """... and at most this much toward it."""
    ik_com_soft_weight: float = 1.0
    """The IK walks with its COM-in-support constraint soft at this weight (`walking_ik`; the refinement's
    `com_weight` is 1 too): the pendulum's COM leaves the stance foot in single support. Measured on a side walk
    of the library (`side_walk`, seed (0, 1, 0); 1.1 m in 10 steps): the IK's default hard-then-soft constraint
    (soft weight 10) 10.2 cm max wrist error; soft at 10: 10.2 cm; soft at 1: 1.14 cm max, 0.12 cm mean."""
    pos_tol_m: float = 0.02
    """A foot steps only if its place is farther than this ..."""
    yaw_tol_rad: float = 0.06
    """... or turned more than this from where it stands."""


def walk_config(**overrides) -> WalkConfig:
    return dataclasses.replace(WalkConfig(), **overrides)


def _smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian along axis 0 (held at the ends)."""
    if sigma_frames <= 0 or x.shape[0] < 2:
        return x
    return scipy.ndimage.gaussian_filter1d(x, sigma_frames, axis=0, mode="nearest")


def midpoint_speed(target_pos: np.ndarray, fps: float, cfg: WalkConfig) -> np.ndarray:
    """(T,) horizontal speed (m/s) of the wrists' midpoint `target_pos (T, 2, 3)`, smoothed by `path_smooth_s`."""
    mid = _smooth(np.asarray(target_pos, dtype=np.float64)[:, :, :2].mean(axis=1), cfg.path_smooth_s * fps)
    if mid.shape[0] < 2:
        return np.zeros(mid.shape[0])
    return np.linalg.norm(np.gradient(mid, 1.0 / fps, axis=0), axis=-1)


def targets_travel(target_pos: np.ndarray, fps: float, start_feet: np.ndarray, step_cfg: SteppingConfig,
                   cfg: WalkConfig) -> bool:
    """Whether the targets `(T, 2, 3)` ask for a walk (module docstring): some frame out of the planted feet's
    reach (`SteppingConfig`'s trigger) while the midpoint moves faster than `travel_speed_mps` and the path goes
    `travel_min_m` from the start, or a body that turns more than `turn_trigger_rad` (`body_turn`)."""
    xy = np.asarray(target_pos, dtype=np.float64)[..., :2]
    path = support_path(target_pos, fps, start_feet, cfg)
    if np.abs(body_turn(target_pos, path, fps, cfg)).max() > cfg.turn_trigger_rad:
        return True
    if np.linalg.norm(path[:, :2] - path[0, :2], axis=-1).max() < cfg.travel_min_m:
        from wbm.motion.stepping import plan_footsteps

        try:
            plan_footsteps(target_pos, fps, start_feet, step_cfg)
            return False  # the shuffle serves it
        except ValueError:
            pass  # its shuffle steps do not fit in the clip: walk (a 0.9 m side walk of the library in 8 s)
    speed = midpoint_speed(target_pos, fps, cfg)
    centre = feet_centre(start_feet)
    return bool((out_of_reach_frames(xy, centre, step_cfg) & (speed > cfg.travel_speed_mps)).any())


def support_path(target_pos: np.ndarray, fps: float, start_feet: np.ndarray, cfg: WalkConfig) -> np.ndarray:
    """(T, 3) support centre poses (x, y, yaw, yaw unwrapped) the wrist targets `(T, 2, 3)` ask for (module
    docstring, 1); frame 0 is the start feet's centre."""
    pos = np.asarray(target_pos, dtype=np.float64)
    c0 = feet_centre(start_feet)
    mid = pos[:, :, :2].mean(axis=1)  # (T, 2)
    across = pos[:, LEFT, :2] - pos[:, RIGHT, :2]  # (T, 2) right wrist -> left wrist
    facing = np.stack([across[:, 1], -across[:, 0]], -1)  # the across line turned -90 deg: forward
    spread = np.linalg.norm(across, axis=-1)
    sigma = cfg.path_smooth_s * fps
    vel = np.gradient(_smooth(mid, sigma), 1.0 / fps, axis=0) if len(mid) > 1 else np.zeros_like(mid)
    # Unit vectors, the wrists' facing where they are apart, else the direction of motion, else the last heading.
    ok_face = spread > cfg.min_wrist_spread_m
    ok_move = np.linalg.norm(vel, axis=-1) > cfg.travel_speed_mps
    direction = np.full(len(mid), np.nan)
    direction[ok_face] = np.arctan2(facing[ok_face, 1], facing[ok_face, 0])
    direction[~ok_face & ok_move] = np.arctan2(vel[~ok_face & ok_move, 1], vel[~ok_face & ok_move, 0])
    valid = np.flatnonzero(np.isfinite(direction))
    if valid.size == 0:
        yaw = np.full(len(mid), c0[2])
    else:
        t = np.arange(len(mid))
        # The wrists' line gives the facing only up to a half turn: when the arms cross (a reach across the
        # body) it flips by pi without the body turning. So the heading follows the branch nearest the last
        # frame's (period pi): a real turn moves it a little per frame and is followed through any angle.
        d = np.unwrap(direction[valid], period=np.pi)
        yaw = np.interp(t, valid, d)
        yaw = _smooth(yaw, sigma)
        yaw = c0[2] + yaw - yaw[0]
    offset0 = _rot2(c0[2]).T @ (mid[0] - c0[:2])  # (2,) the midpoint in the start centre's frame
    rot = np.stack([np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)], -1).reshape(-1, 2, 2)
    xy = _smooth(mid, sigma) - np.einsum("tij,j->ti", rot, offset0)
    xy = xy - xy[0] + c0[:2]  # the smoothing moved frame 0 a little: the path starts at the feet
    return np.concatenate([xy, yaw[:, None]], -1)


def body_turn(target_pos: np.ndarray, path: np.ndarray, fps: float, cfg: WalkConfig) -> np.ndarray:
    """(T,) rad: how far the body turns from frame 0, as both arms agree: the turn of the wrists' facing (`path`'s
    heading, from `support_path`), as far as each wrist's bearing from the start feet's centre (`path[0]`) turns the
    same way by at least `turn_agree_fraction` of it (the line's turn capped at the smaller bearing turn over that
    fraction). A body that turns carries both wrists around its feet; one arm reaching across turns the wrists'
    line (by up to 2.1 rad in the library's `cross_reach`, the pelvis 0.45 rad at most) while the other wrist's
    bearing stays (within 0.01 rad there). Bearings are unwrapped in time and smoothed as the path
    (`path_smooth_s`); a wrist nearer the centre than `min_wrist_spread_m` gives none there (filled from its other
    frames; never farther: no say)."""
    pos = np.asarray(target_pos, dtype=np.float64)[:, :, :2]
    line = path[:, 2] - path[0, 2]  # (T,)
    sign = np.sign(line)
    agreed = np.abs(line)
    t = np.arange(len(pos))
    for k in (LEFT, RIGHT):
        rel = pos[:, k] - path[0, :2]  # (T, 2)
        ok = np.linalg.norm(rel, axis=-1) > cfg.min_wrist_spread_m
        if not ok.any():
            continue
        bearing = np.interp(t, t[ok], np.unwrap(np.arctan2(rel[ok, 1], rel[ok, 0])))
        bearing = _smooth(bearing, cfg.path_smooth_s * fps)
        agreed = np.minimum(agreed, np.maximum(sign * (bearing - bearing[0]), 0.0) / cfg.turn_agree_fraction)
    return sign * agreed


def _period(speed: float, turn_rate: float, cfg: WalkConfig) -> float:
    v = max(speed, abs(turn_rate) * cfg.turn_radius_m)
    if v > cfg.fast_speed_mps:
        return max(cfg.period_fast_s * cfg.fast_speed_mps / v, cfg.period_min_s)
    u = v / cfg.fast_speed_mps
    return cfg.period_slow_s + u * (cfg.period_fast_s - cfg.period_slow_s)


def _clamp_to_stance(target: np.ndarray, stance: np.ndarray, side: int, cfg: WalkConfig) -> np.ndarray:
    """The landing pose `target (3,)` of foot `side` moved into the reach of the stance foot `stance (3,)`."""
    rel = _rot2(stance[2]).T @ (target[:2] - stance[:2])  # in the stance foot's frame
    sign = 1.0 if side == LEFT else -1.0  # the swing foot's side of the stance foot
    rel[0] = np.clip(rel[0], -cfg.max_backward_m, cfg.max_forward_m)
    rel[1] = sign * np.clip(sign * rel[1], cfg.min_width_m, cfg.max_width_m)
    turn = _wrap(target[2] - stance[2])
    turn = sign * np.clip(sign * turn, -cfg.max_turn_in_rad, cfg.max_turn_out_rad)
    xy = stance[:2] + _rot2(stance[2]) @ rel
    return np.array([xy[0], xy[1], stance[2] + turn])


def plan_walk_footsteps(path: np.ndarray, fps: float, start_feet: np.ndarray, cfg: WalkConfig) -> list[Footstep]:
    """Footsteps along a support path `(T, 3)` (`support_path`), from `start_feet (2, 3)` (module docstring, 2).
    A step that would land after the clip's last frame is taken at `period_fast_s` if that fits, else not at all."""
    T = path.shape[0]
    duration = (T - 1) / fps
    feet = np.asarray(start_feet, dtype=np.float64).copy()
    half_width = 0.5 * float(np.linalg.norm(feet[0, :2] - feet[1, :2]))
    speed = np.linalg.norm(np.gradient(path[:, :2], 1.0 / fps, axis=0), axis=-1) if T > 1 else np.zeros(T)
    turn_rate = np.gradient(path[:, 2], 1.0 / fps) if T > 1 else np.zeros(T)
    times = np.arange(T) / fps

    def pose_at(t: float) -> np.ndarray:
        return np.array([np.interp(t, times, path[:, d]) for d in range(3)])

    def off_place(side: int, place: np.ndarray) -> bool:
        return (math.hypot(*(place[:2] - feet[side, :2])) > cfg.pos_tol_m
                or abs(_wrap(place[2] - feet[side, 2])) > cfg.yaw_tol_rad)

    steps: list[Footstep] = []
    t_free = 0.0  # the last landing: a step that starts here continues the walk
    continuing = False
    frame = 0
    while frame < T:
        t_s = t_free if continuing else max(frame / fps, t_free)
        i = min(int(round(t_s * fps)), T - 1)
        ahead = slice(i, min(i + int(round(cfg.period_slow_s * fps)) + 1, T))  # the speed over the coming step
        period = _period(float(speed[ahead].max()), float(np.abs(turn_rate[ahead]).max()), cfg)
        shift = cfg.double_support_fraction * period if continuing else cfg.first_shift_s
        if t_s + shift + (1.0 - cfg.double_support_fraction) * period > duration + 1e-9:
            period = cfg.period_fast_s  # near the clip's end: a quicker step may still fit
        t_lift = t_s + shift
        t_land = t_lift + (1.0 - cfg.double_support_fraction) * period
        if t_land > duration + 1e-9:
            break
        # Land where the foot stands nominally half a period later: the feet straddle the body as it passes.
        future = pose_at(t_land + 0.5 * period)
        places = nominal_feet(future, half_width)
        need = [off_place(k, places[k]) for k in (LEFT, RIGHT)]
        if not any(need):
            frame = max(frame + 1, int(math.floor(t_s * fps + 1e-9)) + 1)
            continuing = False
            continue
        if continuing and need[1 - steps[-1].side]:
            side = 1 - steps[-1].side
        elif all(need):  # starting: the foot on the side the path goes (or turns) to first
            centre = feet_centre(feet)
            rel = _rot2(centre[2]).T @ (future[:2] - centre[:2])
            turn = _wrap(future[2] - centre[2])
            side = LEFT if (rel[1] > 0.02 or (abs(rel[1]) <= 0.02 and turn >= 0)) else RIGHT
        else:
            side = LEFT if need[LEFT] else RIGHT
        place = _clamp_to_stance(places[side], feet[1 - side], side, cfg)
        steps.append(Footstep(side, t_lift, t_land, tuple(float(v) for v in feet[side]), tuple(float(v) for v in place),
                              cfg.clearance_m))
        feet[side] = place
        t_free = t_land
        continuing = True
    return steps


def _zmp_reference(steps: list[Footstep], start_feet: np.ndarray, com0: np.ndarray, t: np.ndarray,
                   cfg: WalkConfig) -> np.ndarray:
    """(T, 2) ZMP reference (module docstring, 3)."""
    feet = np.asarray(start_feet, dtype=np.float64).copy()
    c0 = feet_centre(feet)
    com_offset = _rot2(c0[2]).T @ (np.asarray(com0, dtype=np.float64) - c0[:2])

    def between(f: np.ndarray) -> np.ndarray:
        c = feet_centre(f)
        return c[:2] + _rot2(c[2]) @ com_offset

    keys_t, keys_p = [0.0], [np.asarray(com0, dtype=np.float64)]
    prev_land = None
    for s in steps:
        stance = sole_centre_xy(feet[1 - s.side])
        if prev_land is None or s.t_lift - prev_land > cfg.settle_s + cfg.first_shift_s + 1e-6:
            if prev_land is not None:  # a stop between walks: back between the feet, then over the new stance
                keys_t.append(prev_land + cfg.settle_s)
                keys_p.append(between(feet))
            keys_t.append(max(s.t_lift - cfg.first_shift_s, keys_t[-1]))
            keys_p.append(keys_p[-1])
        keys_t += [s.t_lift, s.t_land]
        keys_p += [stance, stance]
        feet[s.side] = s.end
        prev_land = s.t_land
    if steps:
        keys_t.append(prev_land + cfg.settle_s)
        keys_p.append(between(feet))
    kt = np.asarray(keys_t)
    kp = np.stack(keys_p)
    return np.stack([np.interp(t, kt, kp[:, d]) for d in range(2)], -1)


def lipm_com(zmp: np.ndarray, fps: float, com_height: float) -> np.ndarray:
    """(T, 2) COM ground projection of the linear inverted pendulum c - (z/g) c'' = p for the ZMP `zmp (T, 2)`,
    at rest on the ZMP at the first and last frames (central differences; one banded solve per axis)."""
    T = zmp.shape[0]
    if T < 3:
        return np.asarray(zmp, dtype=np.float64).copy()
    a = com_height / GRAVITY * fps * fps
    ab = np.zeros((3, T))
    ab[0, 2:] = -a  # super-diagonal
    ab[1, :] = 1.0 + 2.0 * a
    ab[2, :-2] = -a  # sub-diagonal
    ab[1, 0] = ab[1, -1] = 1.0  # the end frames: c = p
    ab[0, 1] = 0.0
    ab[2, -2] = 0.0
    return scipy.linalg.solve_banded((1, 1), ab, np.asarray(zmp, dtype=np.float64))


def render_walk(steps: list[Footstep], start_feet: np.ndarray, ankle_z: float, com0: np.ndarray, com_height: float,
                num_frames: int, fps: float, cfg: WalkConfig) -> FootTrajectory:
    """Foot and COM targets of walking `steps` over `num_frames` frames (module docstring, 3-4); `com0 (2,)` the
    standing COM's ground projection, `com_height` its height (m)."""
    t = np.arange(num_frames) / fps
    pose, z, swing = swing_foot_tracks(steps, start_feet, ankle_z, t, glide=(0.1, 0.8), lift_fraction=0.4)
    zmp = _zmp_reference(steps, start_feet, com0, t, cfg)
    com_xy = lipm_com(zmp, fps, com_height)
    c0 = feet_centre(start_feet)
    com_offset = _rot2(c0[2]).T @ (np.asarray(com0, dtype=np.float64) - c0[:2])
    centre = np.stack([feet_centre(p) for p in pose])
    centre[:, 2] = c0[2] + np.concatenate([[0.0], np.cumsum(_wrap(np.diff(centre[:, 2])))])  # unwrapped
    offset_w = np.einsum("tij,j->ti", np.stack([_rot2(a) for a in centre[:, 2]]), com_offset)
    body = np.concatenate([com_xy - offset_w, centre[:, 2:]], axis=-1)
    foot_pos = np.concatenate([pose[..., :2], z[..., None]], axis=-1)
    return FootTrajectory(foot_pos=foot_pos, foot_quat=_yaw_quat(pose[..., 2]), com_xy=com_xy,
                          com_active=np.ones(num_frames, dtype=bool), swing=swing, centre=centre, body=body,
                          gait="walk")


def to_body_frame(pos: np.ndarray, quat: np.ndarray, body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Targets `pos (T, K, 3)`, `quat (T, K, 4)` wxyz moved from the world into the frame that `body (T, 3)`
    carries (the inverse of `stepping.carry_with_body`: a target that moves with the body stands still)."""
    pos = np.asarray(pos, dtype=np.float64)
    body = np.asarray(body, dtype=np.float64)
    dyaw = body[:, 2] - body[0, 2]
    cos, sin = np.cos(-dyaw)[:, None], np.sin(-dyaw)[:, None]
    rel = pos[..., :2] - body[:, None, :2]  # (T, K, 2)
    xy = body[0, :2] + np.stack([cos * rel[..., 0] - sin * rel[..., 1], sin * rel[..., 0] + cos * rel[..., 1]], -1)
    turn = _yaw_quat(np.broadcast_to(-dyaw[:, None], pos.shape[:2]))
    return np.concatenate([xy, pos[..., 2:]], -1), quat_mul(turn, np.asarray(quat, dtype=np.float64))


def walking_ik(ik, cfg: WalkConfig | None = None):
    """The `WholeBodyIK` that plans a walk for `ik`: its config with the COM-in-support constraint soft at
    `ik_com_soft_weight` (cached per config)."""
    cfg = cfg or walk_config()
    walk_cfg = dataclasses.replace(ik.config, com_constraint="soft", com_soft_weight=cfg.ik_com_soft_weight)
    return ik if ik.config == walk_cfg else _cached_solver(walk_cfg)


@dataclasses.dataclass(frozen=True, eq=False)
class WalkPlan:
    """Footsteps of a walk and their foot/COM targets (`render_walk`) on the frames they were rendered for."""

    footsteps: tuple[Footstep, ...]
    feet: FootTrajectory


def plan_walk(target_pos: np.ndarray, fps: float, step_cfg: SteppingConfig, cfg: WalkConfig | None = None,
              num_frames: int | None = None, offset_frames: int = 0) -> WalkPlan | None:
    """The walk that wrist targets `(T, 2, 3)` ask for, from the standing feet; None when they do not travel
    (`targets_travel`) or no step is needed. The footsteps are in the targets' time; the feet are rendered on
    `num_frames` frames (default T) of which the targets' frame 0 is frame `offset_frames` (a planner's lead-in:
    the robot stands before it)."""
    cfg = cfg or walk_config()
    feet0, ankle_z, com0 = _standing()
    if not targets_travel(target_pos, fps, feet0, step_cfg, cfg):
        return None
    steps = plan_walk_footsteps(support_path(target_pos, fps, feet0, cfg), fps, feet0, cfg)
    if not steps:
        return None
    n = target_pos.shape[0] if num_frames is None else num_frames
    dt = offset_frames / fps
    shifted = [dataclasses.replace(s, t_lift=s.t_lift + dt, t_land=s.t_land + dt) for s in steps]
    feet = render_walk(shifted, feet0, ankle_z, com0, standing_com_height(), n, fps, cfg)
    return WalkPlan(tuple(steps), feet)


@functools.lru_cache(maxsize=1)
def _standing_cached() -> tuple[np.ndarray, float, np.ndarray]:
    return start_feet_and_com()


def _standing() -> tuple[np.ndarray, float, np.ndarray]:
    """`stepping.start_feet_and_com()`, computed once (it costs ~6 ms of FK, and every plan asks)."""
    feet, ankle_z, com = _standing_cached()
    return feet.copy(), ankle_z, com.copy()


@functools.lru_cache(maxsize=1)
def standing_com_height() -> float:
    """m: the standing keyframe's COM height (the pendulum's)."""
    return float(com_positions(standing_motion(1))[0, 2])
