"""Probe targets: wrist trajectories outside the table-top workspace, for `wbm eval plan --probes`.

Each probe is built deterministically in the robot frame (the standing G1's
pelvis above the origin, facing +x, floor z = 0): a designed body pose (legs as
the standing keyframe, feet planted) is reached from the standing keyframe by a
minimum-jerk move in joint space, then held or swept; the targets are the
`*_wrist_yaw_link` poses of that joint trajectory (MuJoCo FK). So every probe
starts at the standing wrists, every frame is a pose the G1 has (a planner may
still fail on it: the IK reports whether it reaches it with its feet fixed and
its COM in support), and the orientations are those of the arm pose. The joint
trajectory is only a construction: it is not the answer (another posture reaches
the same wrists), so the probes have no reference motion and no MPJPE.

| probe | pose | after the move |
|---|---|---|
| `tpose` | arms spread out to the sides at shoulder height, elbows almost straight | held 5 s |
| `overhead` | both arms straight up, hands ~9 cm above the head's top | held 4 s |
| `side_reach` | the right hand far out to the right (waist rolled 0.35 rad toward it) | the arm swept up and down (shoulder roll +-0.35 rad, 0.25 Hz) for 4 s |

Travelling probes (`TRAVEL_PROBES`, issue 32): targets that walk. The standing wrists are carried by a
designed support path (x, y, heading) with arm swing on top; a planner must walk to follow them (there is no
joint trajectory behind them, `probe_motion` refuses them):

| probe | path |
|---|---|
| `walk_curve` | 1 s still, 1 s speeding up to 1 m/s, 10 s at 1 m/s along a curve (the heading turns 0.25 rad/s, then -0.25 rad/s: an S of radius 4 m), 1 s slowing down, 1 s still; the hands swing +-5 cm fore and aft in antiphase at 0.9 Hz (walking's arm swing) |
| `turn_spot` | 1 s still, a turn on the spot of 180 deg in 4 s (minimum jerk), 1.5 s still; the hands carried as standing |
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.errors import UsageError
from wbm.math import min_jerk, quat_mul
from wbm.motion.format import Motion, standing_motion
from wbm.motion.kinematics import body_poses, stand_target_poses
from wbm.motion.stepping import _yaw_quat, feet_centre, stand_feet


@dataclasses.dataclass(frozen=True)
class ProbeSpec:
    """A probe: body joints (`constants.BODY_JOINTS` names, others as standing) reached in `move_s`
    (minimum jerk from the standing keyframe), then `hold_s` more seconds; with `sweep = (joint, amplitude_rad,
    frequency_hz)` that joint oscillates about the pose during the hold (a sine, ramped in over its first quarter period)."""

    name: str
    pose: tuple[tuple[str, float], ...]
    move_s: float = 1.5
    hold_s: float = 5.0
    sweep: tuple[str, float, float] | None = None


PROBES: dict[str, ProbeSpec] = {
    "tpose": ProbeSpec("tpose", (
        ("left_shoulder_pitch_joint", 0.0), ("left_shoulder_roll_joint", 1.5), ("left_elbow_joint", 1.5),
        ("right_shoulder_pitch_joint", 0.0), ("right_shoulder_roll_joint", -1.5), ("right_elbow_joint", 1.5)),
        hold_s=5.0),
    "overhead": ProbeSpec("overhead", (
        ("left_shoulder_pitch_joint", -2.8), ("left_shoulder_roll_joint", 0.45), ("left_elbow_joint", 1.4),
        ("right_shoulder_pitch_joint", -2.8), ("right_shoulder_roll_joint", -0.45), ("right_elbow_joint", 1.4)),
        hold_s=4.0),
    "side_reach": ProbeSpec("side_reach", (
        ("waist_roll_joint", 0.35), ("right_shoulder_pitch_joint", -0.4), ("right_shoulder_roll_joint", -1.4),
        ("right_elbow_joint", 1.5)),
        hold_s=4.0, sweep=("right_shoulder_roll_joint", 0.35, 0.25)),
}
PROBE_NAMES = tuple(PROBES)
TRAVEL_PROBE_NAMES = ("walk_curve", "turn_spot")
"""Probes whose targets travel (module docstring): scored by `wbm eval plan --probes walk_curve turn_spot`."""
ALL_PROBE_NAMES = PROBE_NAMES + TRAVEL_PROBE_NAMES


def _speed_profile(t: np.ndarray, still_s: float, ramp_s: float, cruise_s: float, speed: float) -> np.ndarray:
    """(T,) arc length (m) travelled by time t and (T,) speed (m/s): still, a minimum-jerk speed ramp to `speed`, cruise, ramp down, still."""
    u = t - still_s
    v = speed * (min_jerk(u / ramp_s) - min_jerk((u - ramp_s - cruise_s) / ramp_s))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return s, v


def travel_path(name: str, fps: float = 30.0) -> np.ndarray:
    """(T, 3) the support centre path (x, y, yaw) that carries a travelling probe's wrists (module docstring)."""
    if name == "walk_curve":
        T = int(round(14.0 * fps)) + 1
        t = np.arange(T) / fps
        s, v = _speed_profile(t, 1.0, 1.0, 10.0, 1.0)
        # Heading rate +-0.25 rad/s per metre travelled at 1 m/s: curvature 0.25 /m for the first half, -0.25 after.
        half = 0.5 * s[-1]
        kappa = np.where(s < half, 0.25, -0.25)
        yaw = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] * v[1:] + kappa[:-1] * v[:-1]) * np.diff(t))])
        ds = np.diff(s, prepend=0.0)
        xy = np.cumsum(np.stack([np.cos(yaw) * ds, np.sin(yaw) * ds], -1), axis=0)
        return np.concatenate([xy, yaw[:, None]], -1)
    if name == "turn_spot":
        T = int(round(6.5 * fps)) + 1
        t = np.arange(T) / fps
        yaw = math.pi * min_jerk((t - 1.0) / 4.0)
        return np.stack([np.zeros(T), np.zeros(T), yaw], -1)
    raise UsageError(f"unknown travelling probe {name!r}; expected one of {', '.join(TRAVEL_PROBE_NAMES)}")


def travel_probe_targets(name: str, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Wrist targets of a travelling probe: pos (T, 2, 3), quat (T, 2, 4) wxyz, robot frame: the standing wrists
    (and for `walk_curve` the arm swing) carried by `travel_path`."""
    path = travel_path(name, fps)
    T = path.shape[0]
    rest_pos, rest_quat = stand_target_poses(c.WRIST_BODIES)
    local = np.repeat(rest_pos[None], T, 0).astype(np.float64)  # (T, 2, 3) in the start frame
    if name == "walk_curve":
        t = np.arange(T) / fps
        s, v = _speed_profile(t, 1.0, 1.0, 10.0, 1.0)
        swing = 0.05 * (v / 1.0) * np.sin(2.0 * math.pi * 0.9 * t)  # grows with the speed
        local[:, 0, 0] += swing
        local[:, 1, 0] -= swing
    c0 = feet_centre(stand_feet()[0])
    rel = local[..., :2] - c0[:2]
    cos, sin = np.cos(path[:, 2] - c0[2])[:, None], np.sin(path[:, 2] - c0[2])[:, None]
    xy = c0[:2] + path[:, None, :2] + np.stack([cos * rel[..., 0] - sin * rel[..., 1], sin * rel[..., 0] + cos * rel[..., 1]], -1)
    pos = np.concatenate([xy, local[..., 2:]], -1)
    quat = quat_mul(_yaw_quat(np.repeat(path[:, None, 2] - c0[2], 2, 1)), np.repeat(rest_quat[None], T, 0))
    return pos, quat


def probe_motion(name: str, fps: float = 30.0) -> Motion:
    """The joint trajectory a probe is built from (module docstring), robot frame, standing root."""
    if name not in PROBES:
        raise UsageError(f"unknown probe {name!r}; expected one of {', '.join(PROBE_NAMES)}")
    spec = PROBES[name]
    n_move = int(round(spec.move_s * fps))
    n_hold = int(round(spec.hold_s * fps))
    T = n_move + n_hold + 1
    motion = standing_motion(T, fps)
    q0 = motion.joint_pos[0].copy()
    q1 = q0.copy()
    for joint, value in spec.pose:
        q1[c.BODY_JOINTS.index(joint)] = value
    u = np.clip(np.arange(T) / max(n_move, 1), 0.0, 1.0)
    s = min_jerk(u)  # (T,) 0 -> 1, then held at 1
    q = q0 + s[:, None] * (q1 - q0)  # (T, 29)
    if spec.sweep is not None:
        joint, amplitude, freq = spec.sweep
        th = np.clip(np.arange(T) - n_move, 0, None) / fps  # s since the move ended
        ramp = min_jerk(4.0 * th * freq)  # ramped in over a quarter period
        q[:, c.BODY_JOINTS.index(joint)] += amplitude * ramp * np.sin(2.0 * math.pi * freq * th)
    return dataclasses.replace(motion, joint_pos=q, meta={"name": f"probe_{name}"})


def probe_targets(name: str, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Wrist targets of probe `name` (one of `ALL_PROBE_NAMES`): pos (T, 2, 3), quat (T, 2, 4) wxyz of
    `*_wrist_yaw_link`, robot frame."""
    if name in TRAVEL_PROBE_NAMES:
        return travel_probe_targets(name, fps)

    return body_poses(probe_motion(name, fps), c.WRIST_BODIES)
