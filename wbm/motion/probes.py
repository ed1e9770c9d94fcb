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
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.errors import UsageError
from wbm.math import min_jerk
from wbm.motion.format import Motion, standing_motion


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
    """Wrist targets of probe `name`: pos (T, 2, 3), quat (T, 2, 4) wxyz of `*_wrist_yaw_link`, robot frame."""
    from wbm.motion.kinematics import body_poses

    return body_poses(probe_motion(name, fps), c.WRIST_BODIES)
