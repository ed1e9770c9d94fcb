"""Footsteps for the whole-body IK: step sequences, foot and COM trajectories, and
planning with stepping when wrist targets leave the reach of planted feet.

A foot is its `*_ankle_roll_link` frame, flat on the ground: a position (x, y)
and a heading (yaw) at the standing keyframe's ankle height. A `Footstep` moves
one foot from one such pose to another:

* swing: the foot rises on a minimum-jerk profile to `clearance` over the first
  30 % of the swing, travels and turns (minimum jerk) over the middle 60 %
  (u = 0.2-0.8: it is then at least 79 % of the clearance up, so it never
  drags on the ground) and comes down over the last 30 %; the foot stays flat.
* double support before each swing: the COM's ground projection moves
  (minimum jerk) over the centre of the coming stance foot's sole and stays
  there until the swing foot lands; after the last step it goes back between the
  feet. The IK tracks it as a soft task (`WholeBodyIK.plan(com_xy=...)`) while
  its hard COM-in-support constraint switches to the stance foot's polygon as
  soon as the swing foot's sole leaves the ground (`ground_height`).

Frames: the plan's world = the robot frame of the standing keyframe (pelvis
above the origin facing +x, floor z = 0).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.math import min_jerk, min_jerk_segments, quat_from_axis_angle, quat_mul, quat_yaw
from wbm.motion.format import standing_motion
from wbm.motion.kinematics import body_poses, com_positions

LEFT, RIGHT = 0, 1
SOLE_CENTRE_X = 0.0375
"""m: centre of the sole in the ankle frame along x (heel spheres at -0.05, toes at 0.125: `wbm.motion.support`)."""


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """wxyz quaternions `(..., 4)` of rotations by `yaw (...)` rad about the world z axis."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return quat_from_axis_angle(np.broadcast_to([0.0, 0.0, 1.0], yaw.shape + (3,)), yaw)


def _rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def sole_centre_xy(foot_xy_yaw: np.ndarray) -> np.ndarray:
    """(2,) ground point under the middle of a foot's sole, foot pose (x, y, yaw)."""
    x, y, yaw = foot_xy_yaw
    return np.array([x, y]) + SOLE_CENTRE_X * np.array([math.cos(yaw), math.sin(yaw)])


@dataclasses.dataclass(frozen=True)
class Footstep:
    """One swing of one foot.

    Attributes:
        side: LEFT (0) or RIGHT (1).
        t_lift, t_land: s from the start of the clip.
        start, end: (3,) foot poses (x, y, yaw) of the `*_ankle_roll_link`, robot frame.
        clearance: m the foot rises during the swing.
    """

    side: int
    t_lift: float
    t_land: float
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    clearance: float

    @property
    def length(self) -> float:
        """Horizontal distance the foot travels, m."""
        return float(math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    @property
    def turn(self) -> float:
        """Heading change of the foot, rad (wrapped to (-pi, pi])."""
        return float(_wrap(self.end[2] - self.start[2]))

    def to_json(self) -> dict:
        return {
            "side": ("left", "right")[self.side],
            "t_lift": round(self.t_lift, 4),
            "t_land": round(self.t_land, 4),
            "start": [round(float(v), 5) for v in self.start],
            "end": [round(float(v), 5) for v in self.end],
            "clearance": round(self.clearance, 4),
        }

    @classmethod
    def from_json(cls, d: dict) -> "Footstep":
        """The inverse of `to_json` (to its rounding)."""
        return cls(("left", "right").index(d["side"]), float(d["t_lift"]), float(d["t_land"]),
                   tuple(float(v) for v in d["start"]), tuple(float(v) for v in d["end"]), float(d["clearance"]))


def _wrap(a):
    """An angle (or an array of them) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def nominal_feet(centre: Sequence[float], half_width: float) -> np.ndarray:
    """(2, 3) left/right foot poses (x, y, yaw) standing `half_width` either side of
    a support centre pose `centre` (x, y, yaw) (the ankles' midpoint and heading)."""
    x, y, yaw = centre
    side = np.array([-math.sin(yaw), math.cos(yaw)])
    return np.array([[x + half_width * side[0], y + half_width * side[1], yaw], [x - half_width * side[0], y - half_width * side[1], yaw]])


def feet_centre(feet: np.ndarray) -> np.ndarray:
    """(3,) support centre pose (x, y, yaw) of feet (2, 3): the ankles' midpoint, the mean heading."""
    feet = np.asarray(feet, dtype=np.float64)
    yaw = feet[0, 2] + 0.5 * _wrap(feet[1, 2] - feet[0, 2])
    return np.array([0.5 * (feet[0, 0] + feet[1, 0]), 0.5 * (feet[0, 1] + feet[1, 1]), yaw])


def step_targets(start_feet: np.ndarray, goal_centre: Sequence[float], num_steps: int, lead: int, gait: str = "shuffle") -> list[tuple[int, np.ndarray]]:
    """Where each of `num_steps` alternating steps puts its foot, `lead` foot first.

    The support centre goes from the start feet's to `goal_centre` (x, y, yaw); step i
    puts its foot at its nominal place about the centre at fraction u_i of the way:
    `shuffle` (side steps and turns: the lead foot opens, the other closes up; even
    `num_steps`) u = 1/m, 1/m, 2/m, 2/m, ..., 1 with m = num_steps / 2; `walk` (forward and
    back: the feet pass each other) u = 1/(n-1), 2/(n-1), ..., 1, 1. Returns [(side, pose (3,))].
    """
    start_feet = np.asarray(start_feet, dtype=np.float64)
    c0 = feet_centre(start_feet)
    goal = np.asarray(goal_centre, dtype=np.float64)
    half_width = 0.5 * float(np.linalg.norm(start_feet[0, :2] - start_feet[1, :2]))
    if num_steps < 1:
        raise ValueError(f"step_targets: num_steps must be >= 1, got {num_steps}")
    if gait == "shuffle":
        if num_steps % 2:
            raise ValueError(f"step_targets: a shuffle takes an even number of steps, got {num_steps}")
        m = num_steps // 2
        fractions = [math.ceil((i + 1) / 2) / m for i in range(num_steps)]
    elif gait == "walk":
        fractions = [min(1.0, (i + 1) / max(num_steps - 1, 1)) for i in range(num_steps)]
    else:
        raise ValueError(f"step_targets: gait must be 'shuffle' or 'walk', got {gait!r}")
    dyaw = _wrap(goal[2] - c0[2])
    out = []
    for i, u in enumerate(fractions):
        side = lead if i % 2 == 0 else 1 - lead
        centre = np.array([c0[0] + u * (goal[0] - c0[0]), c0[1] + u * (goal[1] - c0[1]), c0[2] + u * dyaw])
        out.append((side, nominal_feet(centre, half_width)[side]))
    return out


@dataclasses.dataclass(frozen=True)
class StepTiming:
    """Phase durations of a step sequence, s."""

    shift_s: float = 0.5
    """Double support before each swing: the COM moves over the stance foot."""
    swing_s: float = 0.55
    """One swing, lift to landing."""
    settle_s: float = 0.6
    """After the last landing: the COM goes back between the feet."""
    clearance_m: float = 0.04
    """Swing height (3-6 cm in the synthetic programs)."""


def schedule_footsteps(targets: Sequence[tuple[int, np.ndarray]], start_feet: np.ndarray, t_start: float, timing: StepTiming) -> list[Footstep]:
    """Footsteps through `targets` [(side, pose (3,))] (from `step_targets`), the first
    double support starting at `t_start` s; each foot starts at `start_feet` (2, 3)."""
    feet = np.asarray(start_feet, dtype=np.float64).copy()
    t = t_start
    steps = []
    for side, pose in targets:
        t += timing.shift_s
        steps.append(Footstep(int(side), t, t + timing.swing_s, tuple(float(v) for v in feet[side]), tuple(float(v) for v in pose), timing.clearance_m))
        feet[side] = pose
        t += timing.swing_s
    return steps


def steps_end_time(steps: Sequence[Footstep], timing: StepTiming) -> float:
    """s at which the COM is back between the feet after the last step."""
    return steps[-1].t_land + timing.settle_s if steps else 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class FootTrajectory:
    """Per-frame foot and COM targets of a step sequence.

    Attributes:
        foot_pos: (T, 2, 3) `*_ankle_roll_link` positions, robot frame.
        foot_quat: (T, 2, 4) their orientations (yaw only), wxyz.
        com_xy: (T, 2) targets of the COM's ground projection.
        com_active: (T,) bool, frames on which `com_xy` is a target: from the first weight shift to the
            last step's settle. Outside it balance is left to the support-polygon constraint, so a
            COM target does not fight the lean of a reach once the feet have arrived (measured on the
            0.9 m chest-height reach of the stepping tests: mean wrist error over the last 30 frames
            0.17 -> 0.11 cm for the IK, 0.09 -> 0.06 cm for the hybrid, with the target on every frame
            -> only here; the error while walking, up to ~24 cm, comes from targets that leave reach
            before the steps do and is unchanged).
        swing: (T, 2) bool, frames in which each foot is in a swing (between lift and landing).
        centre: (T, 3) support centre pose (x, y, yaw) of the feet's targets (see `feet_centre`).
        body: (T, 3) the frame that carries the upper body (x, y, yaw): the COM target less its
            standing offset from the feet, with the feet's mean heading; wrist targets that move
            with the robot move with it (the feet's centre jumps with each swing, the COM does not).
        gait: "shuffle" (`render_footsteps`: slow steps, the COM over the stance foot) or "walk"
            (`wbm.motion.walking.render_walk`: a walking gait and the pendulum's COM); the refinement weighs
            swing feet by it (`RefineConfig.walk_swing_weight`).
    """

    foot_pos: np.ndarray
    foot_quat: np.ndarray
    com_xy: np.ndarray
    com_active: np.ndarray
    swing: np.ndarray
    centre: np.ndarray
    body: np.ndarray
    gait: str = "shuffle"


def _keyframes(times: Sequence[float], values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Minimum-jerk interpolation of keyframes `values (K, D)` at `times (K,)` onto `t (T,)`
    (held before the first and after the last)."""
    values = np.asarray(values, dtype=np.float64)
    i0, i1, s = min_jerk_segments(times, t)
    return values[i0] + s[:, None] * (values[i1] - values[i0])


def swing_foot_tracks(
    steps: Sequence[Footstep], start_feet: np.ndarray, ankle_z: float, t: np.ndarray,
    glide: tuple[float, float], lift_fraction: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The feet's ground poses, ankle heights and swing flags at times `t (T,)` while `steps` are taken.

    Each swing glides from its start to its end pose (minimum jerk over the fraction `glide = (begin, length)`
    of the swing) and lifts by its clearance (minimum jerk up over the first `lift_fraction` of the swing and
    down over the last); a foot not swinging stays where it last landed.

    Returns:
        pose `(T, 2, 3)` x, y, yaw per foot; z `(T, 2)` ankle heights (m); swing `(T, 2)` bool.
    """
    num_frames = len(t)
    pose = np.repeat(np.asarray(start_feet, dtype=np.float64)[None], num_frames, axis=0)  # (T, 2, 3) x, y, yaw
    z = np.full((num_frames, 2), float(ankle_z))
    swing = np.zeros((num_frames, 2), dtype=bool)
    g0, g_len = glide
    for step in steps:
        k = step.side
        start, end = np.array(step.start), np.array(step.end)
        end[2] = start[2] + _wrap(end[2] - start[2])
        u = (t - step.t_lift) / (step.t_land - step.t_lift)
        during = (u > 0.0) & (u < 1.0)
        pose[during, k] = start + min_jerk((u[during] - g0) / g_len)[:, None] * (end - start)
        pose[u >= 1.0, k] = end
        lift = np.minimum(min_jerk(u[during] / lift_fraction), min_jerk((1.0 - u[during]) / lift_fraction))
        z[during, k] = ankle_z + step.clearance * lift
        swing[during, k] = True
    return pose, z, swing


def render_footsteps(
    steps: Sequence[Footstep],
    start_feet: np.ndarray,
    ankle_z: float,
    com_start_xy: np.ndarray,
    num_frames: int,
    fps: float,
    timing: StepTiming,
) -> FootTrajectory:
    """Foot and COM targets of `steps` at `fps` over `num_frames` frames.

    Args:
        steps: footsteps in time order, alternating or not, never overlapping in time.
        start_feet: (2, 3) left/right foot poses (x, y, yaw) before the first step.
        ankle_z: height of the ankle frames of feet flat on the ground (m).
        com_start_xy: (2,) the COM's ground projection before the first step; it returns
            to the same place relative to the feet after the last.
    """
    t = np.arange(num_frames) / fps
    pose, z, swing = swing_foot_tracks(steps, start_feet, ankle_z, t, glide=(0.2, 0.6), lift_fraction=0.3)
    feet = np.asarray(start_feet, dtype=np.float64).copy()
    c0 = feet_centre(feet)
    com_offset = _rot2(c0[2]).T @ (np.asarray(com_start_xy, dtype=np.float64) - c0[:2])  # in the centre's frame
    com_times, com_vals = [0.0], [np.asarray(com_start_xy, dtype=np.float64)]
    for step in steps:
        k = step.side
        end = np.array(step.end)
        end[2] = step.start[2] + _wrap(end[2] - step.start[2])
        # COM: over the stance foot's sole from shift start to landing.
        stance = sole_centre_xy(feet[1 - k])
        t_shift = max(step.t_lift - timing.shift_s, com_times[-1])
        com_times += [t_shift, step.t_lift]
        com_vals += [com_vals[-1], stance]
        com_times.append(step.t_land)
        com_vals.append(stance)
        feet[k] = end
    if steps:
        c1 = feet_centre(feet)
        com_times.append(steps[-1].t_land + timing.settle_s)
        com_vals.append(c1[:2] + _rot2(c1[2]) @ com_offset)
    # Drop repeated times (a shift that starts at the previous landing).
    times, vals = [com_times[0]], [com_vals[0]]
    for tk, v in zip(com_times[1:], com_vals[1:]):
        if tk <= times[-1] + 1e-9:
            vals[-1] = v
        else:
            times.append(tk)
            vals.append(v)
    com_xy = _keyframes(times, np.stack(vals), t)
    com_active = np.zeros(num_frames, dtype=bool)
    if steps:
        first_shift = max(steps[0].t_lift - timing.shift_s, 0.0)
        com_active = (t >= first_shift - 1e-9) & (t <= steps[-1].t_land + timing.settle_s + 1e-9)
    foot_pos = np.concatenate([pose[..., :2], z[..., None]], axis=-1)
    centre = np.stack([feet_centre(p) for p in pose])
    offset_w = np.einsum("tij,j->ti", np.stack([_rot2(a) for a in centre[:, 2]]), com_offset)
    body = np.concatenate([com_xy - offset_w, centre[:, 2:]], axis=-1)
    return FootTrajectory(foot_pos=foot_pos, foot_quat=_yaw_quat(pose[..., 2]), com_xy=com_xy, com_active=com_active,
                          swing=swing, centre=centre, body=body)


def stand_feet() -> tuple[np.ndarray, float]:
    """Foot poses (2, 3) (x, y, yaw) of the standing keyframe and its ankle height (m)."""
    pos, quat = body_poses(standing_motion(1), c.FOOT_BODIES)
    yaw = np.asarray(quat_yaw(quat[0]), dtype=np.float64)
    return np.concatenate([pos[0, :, :2], yaw[:, None]], axis=-1), float(pos[0, :, 2].mean())


# ---------------------------------------------------------------------------
# Planning with stepping: footsteps when the wrist targets leave the reach of planted feet


@dataclasses.dataclass(frozen=True)
class SteppingConfig:
    """When and how `plan_with_stepping` steps (build with `stepping_config()`)."""

    reach_radius_m: float = 0.55
    """Step when the targets' midpoint is farther than this, horizontally, from the support centre (the ankles'
    midpoint). Measured with planted feet at chest height (z = 1.0 m, both hands 0.4 m apart, straight ahead): the
    IK tracks within 1 cm out to a midpoint 0.55 m ahead (0.9 mm; 3.9 cm at 0.6 m, 33 cm at 0.9 m)."""
    hand_reach_radius_m: float = 0.60
    """... or either target farther than this, horizontally, from its own shoulder's ground point (the support
    centre moved `shoulder_offset_m` toward that hand's side). One hand reaches farther than the pair's midpoint:
    the torso leans and turns toward it. Measured with the planted IK, one wrist moved from standing in 2 s and
    held 1 s there, the other standing, at heights 0.40 / 0.55 / 0.70 / 1.00 m and directions -20 (across the body)
    / 0 / 30 / 60 / 90 deg from the heading: max error over the hold <= 0.72 cm at 0.60 m (1.0 m high, straight
    out to the side), <= 1.73 cm at 0.62 m, up to 5.1 cm at 0.66 m. (Before, either target counted out of reach
    beyond 0.55 m from the support centre: a `lunge_reach` and a `squat_pump` of the library, whose planted-feet
    reference reaches one hand 0.60 m out and low, walked.)"""
    shoulder_offset_m: float = 0.10
    """Lateral offset (m) of each shoulder's ground point from the support centre, toward its side: the standing
    G1's `*_shoulder_pitch_link` origins are 0.10 m either side of the pelvis."""
    comfort_m: float = 0.35
    """After stepping, the targets' midpoint is this far from the new support centre."""
    heading_tol_rad: float = math.radians(60.0)
    """When stepping, the new stance faces the targets if their direction is farther than this from the feet's
    heading (`_goal_centre`): the arms' comfortable reach about the torso's facing."""
    twist_reach_rad: float = math.radians(100.0)
    """Also step (turn toward the targets) when their midpoint's direction from the support centre is farther than
    this from the feet's heading and at least `min_turn_distance_m` away. The planted feet reach beyond the arms'
    `heading_tol_rad` by turning the waist (the G1's waist yaw spans +-2.62 rad): measured with the IK, feet
    planted, both hands grasping a box (`torso_turn`'s) 0.35 / 0.45 m from the pelvis at 0.85 m, moved there
    straight from the standing pose in 2 s: 100 deg off the heading max wrist error 0.13 / 0.23 cm (waist yaw
    1.03-1.07 rad), 120 deg 0.94 / 1.83 cm, 140 deg 3.5 / 6.8 cm on the way (0.05-0.08 cm once there), 180 deg
    27 / 31 cm. With the arms' 60 deg alone, 20 of the library's 40 planted-feet `torso_turn` clips (targets up to
    80 deg off, which the IK reached with waist yaw <= 0.88 rad) read as out of reach and walked."""
    min_turn_distance_m: float = 0.2
    max_step_m: float = 0.25
    """Largest horizontal move of one foot in one step."""
    max_turn_rad: float = math.radians(45.0)
    """Largest heading change of one foot in one step."""
    lookahead_s: float = 1.5
    """A new stance is chosen for the farthest targets within this window."""
    timing: StepTiming = StepTiming()


def stepping_config(**overrides) -> SteppingConfig:
    return dataclasses.replace(SteppingConfig(), **overrides)


def out_of_reach_frames(target_xy: np.ndarray, centre: np.ndarray, cfg: SteppingConfig) -> np.ndarray:
    """(T,) bool: the frames whose left/right wrist targets `target_xy (T, 2, 2)` are out of the reach of the support
    centre pose `centre (3,)` (`SteppingConfig.reach_radius_m` of the midpoint, `hand_reach_radius_m` of each
    target from its shoulder, `twist_reach_rad`: the arms' reach with the waist's twist); all frames at once, as the
    planners ask this of every frame of a clip."""
    rel = target_xy.mean(axis=1) - centre[:2]  # (T, 2)
    dist = np.linalg.norm(rel, axis=-1)
    left = np.array([-math.sin(centre[2]), math.cos(centre[2])])  # the support's +y axis, world
    shoulders = centre[:2] + cfg.shoulder_offset_m * np.array([1.0, -1.0])[:, None] * left  # (2, 2) left, right
    hand_far = np.linalg.norm(target_xy - shoulders, axis=-1).max(-1) > cfg.hand_reach_radius_m
    far = (dist > cfg.reach_radius_m) | hand_far
    off = np.abs(_wrap(np.arctan2(rel[:, 1], rel[:, 0]) - centre[2]))
    return far | ((dist > cfg.min_turn_distance_m) & (off > cfg.twist_reach_rad))


def _goal_centre(target_xy: np.ndarray, centre: np.ndarray, cfg: SteppingConfig) -> np.ndarray:
    """Support centre (3,) that puts the targets' midpoint `comfort_m` ahead, facing it
    when it is off the heading by more than the tolerance."""
    mid = target_xy.mean(axis=0)
    rel = mid - centre[:2]
    dist = max(float(np.linalg.norm(rel)), 1e-9)
    direction = math.atan2(rel[1], rel[0])
    yaw = centre[2] + _wrap(direction - centre[2]) if abs(_wrap(direction - centre[2])) > cfg.heading_tol_rad else centre[2]
    xy = mid - cfg.comfort_m * rel / dist if dist > cfg.comfort_m else centre[:2]
    return np.array([xy[0], xy[1], yaw])


def _num_steps(feet: np.ndarray, goal: np.ndarray, cfg: SteppingConfig) -> int:
    """Fewest (even) shuffle steps that keep each foot's move within the step limits."""
    for n in range(2, 41, 2):
        prev = np.asarray(feet, dtype=np.float64).copy()
        ok = True
        for side, pose in step_targets(feet, goal, n, LEFT):
            if math.hypot(*(pose[:2] - prev[side, :2])) > cfg.max_step_m + 1e-9 or abs(_wrap(pose[2] - prev[side, 2])) > cfg.max_turn_rad + 1e-9:
                ok = False
                break
            prev[side] = pose
        if ok:
            return n
    raise ValueError(f"plan_with_stepping: a goal {goal} is more than 20 steps away")


def plan_footsteps(target_pos: np.ndarray, fps: float, start_feet: np.ndarray, cfg: SteppingConfig) -> list[Footstep]:
    """Footsteps that keep the wrist targets (T, 2, 3) within reach of the support.

    Walks the trajectory; at the first frame whose targets are out of reach of the current
    stance (`out_of_reach_frames`), a new stance is chosen for the
    farthest targets within `lookahead_s`, and shuffle steps (alternating, the foot toward the
    goal first) are scheduled to end at that frame (earlier if the clip ends first; never
    before the previous steps end or the clip starts). Raises ValueError when the steps
    cannot fit in the clip.
    """
    timing = cfg.timing
    num_frames = target_pos.shape[0]
    duration = (num_frames - 1) / fps
    xy = np.asarray(target_pos, dtype=np.float64)[..., :2]
    feet = np.asarray(start_feet, dtype=np.float64).copy()
    steps: list[Footstep] = []
    t_free = 0.0
    t = 0
    window = max(1, int(round(cfg.lookahead_s * fps)))
    while t < num_frames:
        centre = feet_centre(feet)
        out = np.flatnonzero(out_of_reach_frames(xy[t:], centre, cfg))  # the stance holds until the first of these
        if out.size == 0:
            break
        t += int(out[0])
        ahead = xy[t : t + window]
        far = int(np.argmax(np.linalg.norm(ahead.mean(axis=1) - centre[:2], axis=-1)))
        goal = _goal_centre(ahead[far], centre, cfg)
        n = _num_steps(feet, goal, cfg)
        rel_local = _rot2(centre[2]).T @ (goal[:2] - centre[:2])
        turn = _wrap(goal[2] - centre[2])
        lead = LEFT if (rel_local[1] > 0.02 or (abs(rel_local[1]) <= 0.02 and turn >= 0)) else RIGHT
        targets = step_targets(feet, goal, n, lead, "shuffle")
        span = n * (timing.shift_s + timing.swing_s)
        t_start = min(max(t_free, t / fps - span), duration - span - timing.settle_s)
        if t_start < t_free - 1e-9:
            raise ValueError(
                f"plan_with_stepping: {n} steps ({span + timing.settle_s:.1f} s) toward the targets of frame {t} do not fit "
                f"in the clip ({duration:.1f} s); give the targets more time"
            )
        new = schedule_footsteps(targets, feet, t_start, timing)
        steps += new
        for s in new:
            feet[s.side] = s.end
        t_free = new[-1].t_land + timing.settle_s
        t = max(t + 1, int(math.ceil(new[-1].t_land * fps)))
    return steps


@dataclasses.dataclass(frozen=True, eq=False)
class SteppingPlan:
    """A plan with stepping: the IK's result, the footsteps and the foot/COM targets it tracked."""

    result: object  # wbm.motion.ik.IKResult
    footsteps: tuple[Footstep, ...]
    feet: FootTrajectory | None


def plan_with_stepping(
    ik,
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    fps: float,
    hand_joint_pos: np.ndarray | None = None,
    config: SteppingConfig | None = None,
    meta: dict | None = None,
    walk_config=None,
) -> SteppingPlan:
    """`ik.plan` (a `WholeBodyIK`) with footsteps planned by `plan_footsteps` and handed to
    it as foot and COM targets (the swing foot leaves the support polygon). Targets that travel
    (`wbm.motion.walking.targets_travel`) walk instead: the footsteps and COM of `wbm.motion.walking.plan_walk`
    (settings `walk_config`, a `WalkConfig`), the hybrid planner's. Without any
    out-of-reach target this is `ik.plan` with the feet planted. The footsteps are in the
    result's motion meta (`footsteps`) and in `SteppingPlan.footsteps`.
    """
    cfg = config or stepping_config()
    target_pos = np.asarray(target_pos, dtype=np.float64)
    meta = dict(meta or {})
    from wbm.motion.walking import plan_walk, walking_ik

    walk = plan_walk(target_pos, fps, cfg, walk_config)
    if walk is not None:  # the targets travel: the walk's footsteps and pendulum COM (`wbm.motion.walking`)
        meta["footsteps"] = [s.to_json() for s in walk.footsteps]
        feet = walk.feet
        result = walking_ik(ik, walk_config).plan(
            target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos,
            foot_pos=feet.foot_pos, foot_quat=feet.foot_quat, com_xy=feet.com_xy, com_active=feet.com_active, meta=meta,
        )
        return SteppingPlan(result, walk.footsteps, feet)
    feet0, ankle_z = stand_feet()
    steps = plan_footsteps(target_pos, fps, feet0, cfg)
    if not steps:
        return SteppingPlan(ik.plan(target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos, meta=meta), (), None)

    com0 = com_positions(standing_motion(1))[0, :2]
    feet = render_footsteps(steps, feet0, ankle_z, com0, target_pos.shape[0], fps, cfg.timing)
    meta["footsteps"] = [s.to_json() for s in steps]
    result = ik.plan(
        target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos,
        foot_pos=feet.foot_pos, foot_quat=feet.foot_quat, com_xy=feet.com_xy, com_active=feet.com_active, meta=meta,
    )
    return SteppingPlan(result, tuple(steps), feet)


# ---------------------------------------------------------------------------
# For planners that take a posture prior (the hybrid planner, `wbm.inpaint.planner`)


def describe_footsteps(steps: Sequence[Footstep]) -> str:
    """One line: how many footsteps, each foot's swing (side, lift-landing time, length, turn; past 8 steps the
    first 3 and the last 2), and where the support centre went."""
    if not steps:
        return "no footsteps"
    parts = [f"{'LR'[s.side]} {s.t_lift:.2f}-{s.t_land:.2f} s {100 * s.length:.0f} cm"
             + (f" {math.degrees(s.turn):+.0f} deg" if abs(s.turn) > 1e-6 else "") for s in steps]
    if len(parts) > 8:  # a walk: the first and last steps, the longest swing
        longest = max(s.length for s in steps)
        parts = parts[:3] + [f"... {len(parts) - 5} more (longest {100 * longest:.0f} cm) ..."] + parts[-2:]
    first = {s.side: s.start for s in reversed(steps)}  # each foot's pose before its first step
    last = {s.side: s.end for s in steps}
    move = ""
    if len(first) == 2:  # both feet stepped: where the support centre went
        c0 = feet_centre(np.array([first[LEFT], first[RIGHT]]))
        c1 = feet_centre(np.array([last[LEFT], last[RIGHT]]))
        move = f"; support centre moved {100 * math.hypot(*(c1[:2] - c0[:2])):.0f} cm, turned {math.degrees(_wrap(c1[2] - c0[2])):+.0f} deg"
    return f"{len(steps)} footsteps ({', '.join(parts)}){move}"


def stance_slide(foot_pos: np.ndarray, steps: Sequence[Footstep], fps: float) -> np.ndarray:
    """Largest horizontal displacement between consecutive frames of each foot while it stands `(2,)` (m).

    `foot_pos (T, 2, 3)`: the feet (`*_ankle_roll_link`, left, right) of a motion planned with `steps`;
    a frame step counts as stance when the foot is on the ground (outside every swing of that foot,
    `t_lift`..`t_land`) at both of its frames. A planted foot should not slide: this is ~0 for a good plan.
    """
    t = np.arange(foot_pos.shape[0]) / fps
    out = np.zeros(2)
    for side in (LEFT, RIGHT):
        swing = np.zeros(len(t), dtype=bool)
        for s in steps:
            if s.side == side:
                swing |= (t >= s.t_lift) & (t <= s.t_land)
        stance = ~swing[:-1] & ~swing[1:]
        slide = np.linalg.norm(np.diff(foot_pos[:, side, :2], axis=0), axis=-1)[stance]
        out[side] = float(slide.max()) if slide.size else 0.0
    return out


def shift_footsteps(steps: Sequence[Footstep], dt: float) -> list[Footstep]:
    """`steps` with their lift and landing times moved by `dt` s."""
    return [dataclasses.replace(s, t_lift=s.t_lift + dt, t_land=s.t_land + dt) for s in steps]


def carry_with_body(root_pos: np.ndarray, root_quat: np.ndarray, body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pelvis trajectory moved along with the feet: frame t is taken by the planar rigid motion (a turn about
    z and a horizontal shift) that carries `body[0]` to `body[t]` (`FootTrajectory.body`).

    Args:
        root_pos: (T, 3) pelvis positions, root_quat: (T, 4) wxyz, both in the frame of `body`.
        body: (T, 3) the frame carrying the upper body (x, y, yaw).
    Returns:
        (T, 3), (T, 4): the carried pelvis (heights unchanged).
    """
    root_pos = np.asarray(root_pos, dtype=np.float64)
    body = np.asarray(body, dtype=np.float64)
    dyaw = body[:, 2] - body[0, 2]  # (T,)
    cos, sin = np.cos(dyaw), np.sin(dyaw)
    rel = root_pos[:, :2] - body[0, :2]  # (T, 2)
    xy = body[:, :2] + np.stack([cos * rel[:, 0] - sin * rel[:, 1], sin * rel[:, 0] + cos * rel[:, 1]], -1)
    quat = quat_mul(_yaw_quat(dyaw), np.asarray(root_quat, dtype=np.float64))  # the turn (T, 4) wxyz, then the pelvis
    return np.concatenate([xy, root_pos[:, 2:]], -1), quat


def footstep_targets_xy(target_pos: np.ndarray, known: np.ndarray | None = None) -> np.ndarray | None:
    """Wrist targets `(T, 2, 3)` for `plan_footsteps` from targets with a `known (T, 2)` mask: unknown frames are
    filled between known ones (held before the first and after the last), a wrist never known takes the other's;
    None when nothing is known."""
    pos = np.asarray(target_pos, dtype=np.float64)
    if known is None:
        return pos
    known = np.asarray(known, dtype=bool)
    if not known.any():
        return None
    T = known.shape[0]
    out = pos.copy()
    t = np.arange(T)
    for k in range(2):
        if known[:, k].any():
            kt = t[known[:, k]]
            for d in range(3):
                out[:, k, d] = np.interp(t, kt, pos[kt, k, d])
    for k in range(2):
        if not known[:, k].any():
            out[:, k] = out[:, 1 - k]
    return out


def start_feet_and_com() -> tuple[np.ndarray, float, np.ndarray]:
    """The standing keyframe's foot poses (2, 3) (x, y, yaw), ankle height (m) and COM ground projection (2,)."""
    feet, ankle_z = stand_feet()
    return feet, ankle_z, com_positions(standing_motion(1))[0, :2]
