"""A synthetic G1 motion library: randomized wrist-target programs solved by the IK.

Each clip is one program of standing manipulation, in the robot frame
(pelvis above the origin facing +x, floor z = 0), from the standing keyframe's
wrist poses:

| program | what the wrists do |
|---|---|
| `reach` | one or both hands reach a point in front (0.55-1.15 m high), hold, maybe return |
| `lift` | both hands grasp a box side-on at table height, lift it 10-25 cm, put it back |
| `carry` | grasp a box at chest height and move/turn it in place through 2-3 waypoints |
| `squat_reach` | reach 0.2-0.45 m above the floor (squatting), hold, come back up |
| `torso_turn` | both hands to a point 40-80 deg to one side (waist yaw), back |
| `wave` | one hand up by the head, 2-3 side-to-side waves |
| `handover` | one hand brings an object to the middle, the other takes it |

Then the table-top programs (`TABLE_PROGRAMS`), clips numbered on after the
standing ones: the scene of the demonstrations (`wbm.demo.synth`: a person
facing a 0.70-0.80 m high table, wrists starting in the demos' ready pose,
forearms level and palms down 20-30 cm above the table), placed in the robot
frame the way `wbm plan` places a demo (`wbm.motion.plan.robot_frame_from_demo`),
so their wrist poses cover the demos' (which the standing programs miss: the
ready pose, grasps at table height turned up to ~40 deg when the objects sit
off to one side, a pitcher's roll, a lid's arc):

| program | what the wrists do |
|---|---|
| `table_lift` | both palms grasp a box on the table side-on, lift 8-20 cm, move/turn it, set it down elsewhere |
| `table_pick_place` | one hand picks a cylinder from its side, lifts it over, places it 6-30 cm away (mostly across the middle), carries it back; the other waits |
| `table_pour` | one hand holds a cup; the other lifts a pitcher beside it and tilts it 1.0-1.7 rad about its centre toward the cup, back |
| `table_handover` | one hand lifts an object to the middle, the other takes it over and sets it down on its side |
| `table_lid` | one hand steadies a box side-on; the other, palm down on the lid's front edge, opens it 0.8-1.35 rad about the hinge, closes it |

Then the coverage programs (`COVERAGE_PROGRAMS`), numbered on after the
table-top ones: the rest of the reachable wrist workspace, which the two blocks
above miss (T-pose wrists sat ~22 cm from the nearest frame of the first 420
clips, issue 19). Arm directions are drawn about the shoulder at a fraction of
the arm's reach (`ARM_REACH_M`), palms rolled about the fingers up to
120-180 deg either way; the feet stay planted except in `step` and `turn`:

| program | what the wrists (and feet) do |
|---|---|
| `arms_spread` | both arms out to the sides (a T-pose a third of the time, palms down), raised -35..50 deg, held; 1-2 poses |
| `side_reach` | one or both hands out to the side, hip to above-shoulder height, 75-97 % of full reach; 1-3 poses |
| `overhead` | one or both hands above the head (elevation 55-88 deg), palms any way |
| `behind_reach` | a hand (or both) beside and behind the hip, low to mid height |
| `cross_reach` | one hand across the midline, 5-32 cm to the other side, 0.6-1.35 m high (the waist turns) |
| `full_reach` | one hand at 90-100 % of full reach, 1-3 directions from low in front to high behind |
| `crouch_reach` | one or both hands 0.1-0.45 m above the floor, in front or to the side (squat) |
| `lunge_reach` | one hand low (0.2-0.65 m) and far (0.45-0.62 m out), in front or to the side |
| `step` | 2-4 alternating steps of 10-30 cm forward, back or diagonally (the feet pass), wrists carried with the body |
| `turn` | a turn in place of 20-90 deg in 2 or 4 steps, wrists carried with the body |

Then, when asked for (`num_locomotion_clips`, `num_fast_clips`, `num_cruise_clips`; 0 in the shipped library),
the walking programs (`LOCOMOTION_PROGRAMS`: walk, side_walk, pivot) and the fast-limb programs (`FAST_PROGRAMS`, issue 29:
the speeds of human motion: moves of 0.2-0.5 s at a pace drawn per clip, 2-4.5 m/s mean wrist speed and
8-18 rad/s mean turn, rendered at 60 fps (`SynthConfig.fast_fps`), kept only where the IK follows and the arms'
torques stay within the actuators' limits):

| program | what the wrists (and feet) do |
|---|---|
| `arm_swing` | one or both arms (in or out of phase) swing between forward-up and back-down, 3-8 half swings of 0.25-0.45 s |
| `punch` | fists up in a guard, 2-6 straight, hook or uppercut punches of 0.2-0.35 s, each pulled back |
| `fast_reach` | 2-5 quick reaches of 0.25-0.5 s anywhere in the arm's workspace, palms turning, short holds |
| `dance` | 6-14 figures on a 90-140 bpm beat (arms up, out, diagonal, across the body, a clap, a forearm twist) |
| `squat_pump` | 2-4 quick squats (or side lunges) reaching low, back up or to an overhead reach |
| `step_reach` | 2-4 steps (forward, back, sideways, turning up to 45 deg) while the wrists make quick reaches |

and last the cruise walks (`CRUISE_PROGRAMS`: `fast_walk` at 1.1-1.35 m/s for 2-4 s, `long_walk` cruising 10 s at
0.9-1.1 m/s; both from rest to rest, the planners' walks as the walking block's).

The stepping programs (`wbm.motion.stepping`) give the IK foot targets (min-jerk
swing, 3-6 cm clearance, double support in which the COM moves over the coming
stance foot, tracked as a soft COM task) and the clip's meta lists the
footsteps (the feet's trajectory itself is in the motion's root and joints).

Keyframes are joined by minimum-jerk segments (zero velocity and acceleration
at every keyframe), orientations by slerp on the same time scaling, so targets
are smooth; the IK then keeps the feet on their targets (planted, or the
footsteps) and the COM inside the support polygon (hard constraints: the
library's IK uses `com_constraint="hard"`, so no frame is solved with a soft COM). A clip is kept only if the IK tracks every frame
within `accept_pos_m` / `accept_rot_rad` (1 cm / 5 deg) with no infeasible QP;
otherwise its program is re-drawn (attempt k of clip i uses the generator
seeded with `(seed, i, k)`, so the library does not depend on the worker count).

Frame rate: 30 fps (LAFAN1's rate; the tracker resamples to 50 Hz with
`reference_from_motion(fps=50)`, exact enough for min-jerk targets, and the IK
costs 40 % less than at 50 fps).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import os
import pathlib
import time
from typing import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from robots.g1_dex3 import constants as c
from wbm.fileio import atomic_write_text
from wbm.math import min_jerk, min_jerk_segments
from wbm.motion import stepping, walking
from wbm.motion.format import Motion, save_motion, standing_motion
from wbm.motion.kinematics import UPPER_BODY_JOINTS, com_positions, stand_target_poses, upper_body_effort
from wbm.motion.loaders import INCOMPLETE_MARKER, is_held_out
from wbm.motion.plan import robot_frame_from_demo

SYNTH_FPS = 30.0
PROGRAMS = ("reach", "lift", "carry", "squat_reach", "torso_turn", "wave", "handover")
LIBRARY_FORMAT = "wbm.motion_library"
LIBRARY_VERSION = 1
MIN_DURATION, MAX_DURATION = 2.0, 8.0  # s
LEFT, RIGHT = 0, 1


# ---------------------------------------------------------------------------
# Poses and keyframes (numpy + scipy; Rotation is xyzw, converted explicitly)


def _to_wxyz(r: Rotation) -> np.ndarray:
    return np.roll(r.as_quat(), 1, axis=-1)


def _from_wxyz(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(np.asarray(q), -1, axis=-1))


def g1_wrist_quat(fingers_w: Sequence[float], palm_normal_w: Sequence[float], side: int) -> np.ndarray:
    """wxyz orientation of a G1 `*_wrist_yaw_link` with its x axis along `fingers_w`
    and its palm facing `palm_normal_w` (the palm normal is -y on the left hand,
    +y on the right: the side the Dex3 fingers close toward)."""
    x = np.asarray(fingers_w, dtype=np.float64)
    x = x / np.linalg.norm(x)
    n = np.asarray(palm_normal_w, dtype=np.float64)
    n = n - np.dot(n, x) * x
    n /= np.linalg.norm(n)
    y = -n if side == LEFT else n
    z = np.cross(x, y)
    return _to_wxyz(Rotation.from_matrix(np.stack([x, y, z], axis=1)))


@dataclasses.dataclass
class _Track:
    """Keyframes of both wrists and hands; `render` gives min-jerk trajectories.

    A segment is a straight min-jerk move (orientations slerped), or, when added
    with `add_arc`, a rigid rotation of some wrists about a pivot (a pitcher tilted
    about its centre, a lid about its hinge) on the same time scaling, so the
    wrist follows the arc the held object makes instead of its chord.
    """

    times: list[float]
    pos: list[np.ndarray]  # (2, 3) each
    quat: list[np.ndarray]  # (2, 4) each
    hand: list[np.ndarray]  # (14,) each
    arcs: list[tuple[np.ndarray, np.ndarray, tuple[int, ...]] | None] = dataclasses.field(default_factory=list)
    """Per segment (len(times) - 1 entries; `add` keeps them aligned): None, or (pivot (3,), rotation vector (3,), sides)."""
    steps: tuple | None = None
    """Stepping programs: (footsteps, `stepping.StepTiming`); the wrist keyframes are then in the
    body frame that the steps move (`stepping.FootTrajectory.body`), relative to the start."""
    walk: "WalkSpec | None" = None
    """Walking programs: the support path (`WalkSpec`) the body walks; the wrist keyframes are in its body frame."""

    def add(self, dt: float, pos=None, quat=None, hand=None) -> None:
        """A keyframe `dt` seconds after the last; None keeps the last value."""
        self.times.append(self.times[-1] + max(dt, 1e-3))
        self.pos.append(np.array(self.pos[-1] if pos is None else pos, dtype=np.float64))
        self.quat.append(np.array(self.quat[-1] if quat is None else quat, dtype=np.float64))
        self.hand.append(np.array(self.hand[-1] if hand is None else hand, dtype=np.float64))
        self.arcs.append(None)

    def add_arc(self, dt: float, sides: Sequence[int], pivot, rotvec, hand=None) -> None:
        """A keyframe `dt` s later where the wrists `sides` are the last ones rotated by
        `rotvec` (3,) about the point `pivot` (3,); the other wrist holds still."""
        pivot, rotvec = np.asarray(pivot, dtype=np.float64), np.asarray(rotvec, dtype=np.float64)
        rot = Rotation.from_rotvec(rotvec)
        pos, quat = self.pos[-1].copy(), self.quat[-1].copy()
        for k in sides:
            pos[k] = pivot + rot.apply(pos[k] - pivot)
            quat[k] = _to_wxyz(rot * _from_wxyz(quat[k]))
        self.add(dt, pos, quat, hand)
        self.arcs[-1] = (pivot, rotvec, tuple(int(k) for k in sides))

    def transformed(self, rot: Rotation, offset: np.ndarray) -> "_Track":
        """The same track in another frame: x -> rot x + offset."""
        arcs = [None if a is None else (rot.apply(a[0]) + offset, rot.apply(a[1]), a[2]) for a in self.arcs]
        return _Track(
            list(self.times),
            [rot.apply(p) + offset for p in self.pos],
            [np.stack([_to_wxyz(rot * _from_wxyz(q[k])) for k in range(2)]) for q in self.quat],
            [h.copy() for h in self.hand],
            arcs,
        )

    def extend(self, other: "_Track", dt: float) -> None:
        """Append `other`'s keyframes, its first one `dt` s after this track's last
        (a straight min-jerk move), the rest at their own spacing and segment kinds."""
        self.add(dt, other.pos[0], other.quat[0], other.hand[0])
        for i in range(1, len(other.times)):
            self.add(other.times[i] - other.times[i - 1], other.pos[i], other.quat[i], other.hand[i])
            self.arcs[-1] = other.arcs[i - 1]

    def render(self, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """pos (T, 2, 3), quat (T, 2, 4), hand (T, 14) at `fps` over the keyframes' span."""
        tk = np.asarray(self.times) - self.times[0]
        t = np.arange(int(math.floor(tk[-1] * fps + 1e-9)) + 1) / fps
        i0, i1, s = min_jerk_segments(tk, t)
        P, Q, H = np.stack(self.pos), np.stack(self.quat), np.stack(self.hand)
        pos = P[i0] + s[:, None, None] * (P[i1] - P[i0])
        hand = H[i0] + s[:, None] * (H[i1] - H[i0])
        quat = np.empty((len(t), 2, 4))
        for k in range(2):
            q0, q1 = Q[i0, k], Q[i1, k].copy()
            q1 *= np.sign(np.sum(q0 * q1, axis=-1, keepdims=True) + 1e-12)
            rel = (_from_wxyz(q0).inv() * _from_wxyz(q1)).as_rotvec()
            quat[:, k] = _to_wxyz(_from_wxyz(q0) * Rotation.from_rotvec(s[:, None] * rel))
        for seg, arc in enumerate(self.arcs):
            if arc is None:
                continue
            pivot, rotvec, sides = arc
            frames = np.nonzero(i1 == seg + 1)[0]
            if len(frames) == 0:
                continue
            rot = Rotation.from_rotvec(s[frames, None] * rotvec)  # (F,) partial rotations
            for k in sides:
                pos[frames, k] = pivot + rot.apply(P[seg, k] - pivot)
                quat[frames, k] = _to_wxyz(rot * _from_wxyz(Q[seg, k]))
        return pos, quat, hand


# ---------------------------------------------------------------------------
# Hands


def hand_pose(closure: float) -> np.ndarray:
    """Dex3 joints `(14,)` from open (0) to a firm grip (1); left then right (mirrored signs)."""
    left = {"thumb_1": 0.35, "thumb_2": 0.9, "middle_0": -0.85, "middle_1": -0.85, "index_0": -0.85, "index_1": -0.85}
    out = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for j in c.HAND_JOINTS_LEFT:
            key = j.removeprefix("left_hand_").removesuffix("_joint")
            out.append(sign * closure * left.get(key, 0.0))
    return np.array(out)


def _relaxed_hand() -> np.ndarray:
    return np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.HAND_JOINTS])


def _set_hand(hand: np.ndarray, side: int, pose: np.ndarray) -> np.ndarray:
    out = hand.copy()
    sl = slice(0, 7) if side == LEFT else slice(7, 14)
    out[sl] = pose[sl]
    return out


# ---------------------------------------------------------------------------
# Programs: (rng, rest_pos (2,3), rest_quat (2,4)) -> _Track


def _start(rest_pos: np.ndarray, rest_quat: np.ndarray, rng: np.random.Generator) -> _Track:
    tr = _Track([0.0], [rest_pos.copy()], [rest_quat.copy()], [_relaxed_hand()])
    tr.add(rng.uniform(0.2, 0.5))  # hold still first: the tracker starts from rest
    return tr


def _mirror(p: np.ndarray) -> np.ndarray:
    return p * np.array([1.0, -1.0, 1.0])


def _perturb(q: np.ndarray, rng: np.random.Generator, deg: float) -> np.ndarray:
    return _to_wxyz(Rotation.from_rotvec(np.radians(deg) * rng.uniform(-1, 1, 3)) * _from_wxyz(q))


def _return(tr: _Track, rest_pos, rest_quat, rng, p_return: float = 1.0) -> None:
    if rng.uniform() < p_return:
        tr.add(rng.uniform(0.9, 1.5), rest_pos, rest_quat, _relaxed_hand())
        tr.add(rng.uniform(0.2, 0.5))


def program_reach(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    which = rng.choice(["left", "right", "both"])
    pos, quat = rest_pos.copy(), rest_quat.copy()
    for side in (LEFT, RIGHT):
        if which == "both" or which == ("left", "right")[side]:
            sign = 1.0 if side == LEFT else -1.0
            p = np.array([rng.uniform(0.25, 0.42), sign * rng.uniform(0.05, 0.35), rng.uniform(0.55, 1.1)])
            if which == "both" and abs(p[1]) < 0.12:
                p[1] = sign * 0.12  # keep the hands apart
            palm = [0, -sign, 0] if rng.uniform() < 0.5 else [0, 0, -1]  # facing inward, or down
            fingers = p - np.array([0.0, sign * 0.15, 1.05])  # roughly away from the shoulder
            fingers[2] *= 0.5
            pos[side] = p
            quat[side] = _perturb(g1_wrist_quat(fingers, palm, side), rng, 12)
    tr.add(rng.uniform(0.8, 1.5), pos, quat)
    tr.add(rng.uniform(0.3, 1.0))
    _return(tr, rest_pos, rest_quat, rng, p_return=0.75)
    return tr


def _box_grasp(center: np.ndarray, half_width: float, yaw: float = 0.0):
    """Wrist poses (2, 3), (2, 4) holding a box side-on: palms facing its centre."""
    R = Rotation.from_euler("z", yaw)
    pos, quat = np.empty((2, 3)), np.empty((2, 4))
    for side, sign in ((LEFT, 1.0), (RIGHT, -1.0)):
        # wrist 8 cm behind the box's mid-depth, 3 cm out from its side
        local = np.array([-0.08, sign * (half_width + 0.03), 0.0])
        pos[side] = center + R.apply(local)
        quat[side] = g1_wrist_quat(R.apply([1.0, 0.0, 0.0]), R.apply([0.0, -sign, 0.0]), side)
    return pos, quat


def program_lift(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    center = np.array([rng.uniform(0.33, 0.42), rng.uniform(-0.06, 0.06), rng.uniform(0.6, 0.85)])
    half = rng.uniform(0.1, 0.18)
    grip = hand_pose(rng.uniform(0.5, 1.0))
    pre_pos, pre_quat = _box_grasp(center, half + 0.06)
    g_pos, g_quat = _box_grasp(center, half)
    tr.add(rng.uniform(0.8, 1.3), pre_pos, pre_quat, hand_pose(0.0))
    tr.add(rng.uniform(0.4, 0.7), g_pos, g_quat)
    tr.add(rng.uniform(0.3, 0.5), hand=grip)
    lift = np.array([0.0, 0.0, rng.uniform(0.1, 0.25)])
    tr.add(rng.uniform(0.7, 1.2), g_pos + lift)
    tr.add(rng.uniform(0.2, 0.8))
    tr.add(rng.uniform(0.7, 1.2), g_pos)
    tr.add(rng.uniform(0.3, 0.5), hand=hand_pose(0.0))
    tr.add(rng.uniform(0.4, 0.7), pre_pos, pre_quat)
    _return(tr, rest_pos, rest_quat, rng, p_return=0.8)
    return tr


def program_carry(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    center = np.array([rng.uniform(0.3, 0.38), 0.0, rng.uniform(0.8, 0.95)])
    half = rng.uniform(0.1, 0.16)
    grip = hand_pose(rng.uniform(0.6, 1.0))
    g_pos, g_quat = _box_grasp(center, half)
    pre_pos, pre_quat = _box_grasp(center, half + 0.06)
    tr.add(rng.uniform(0.8, 1.2), pre_pos, pre_quat, hand_pose(0.0))
    tr.add(rng.uniform(0.4, 0.6), g_pos, g_quat)
    tr.add(rng.uniform(0.3, 0.5), hand=grip)
    for _ in range(rng.integers(2, 4)):
        off = rng.uniform([-0.06, -0.1, -0.1], [0.06, 0.1, 0.12])
        yaw = math.radians(rng.uniform(-25, 25))
        p, q = _box_grasp(center + off, half, yaw)
        tr.add(rng.uniform(0.7, 1.2), p, q)
    tr.add(rng.uniform(0.7, 1.2), g_pos, g_quat)
    tr.add(rng.uniform(0.3, 0.5), hand=hand_pose(0.0))
    tr.add(rng.uniform(0.3, 0.5), pre_pos, pre_quat)
    _return(tr, rest_pos, rest_quat, rng, p_return=0.6)
    return tr


def program_squat_reach(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    which = rng.choice(["left", "right", "both"], p=[0.25, 0.25, 0.5])
    z = rng.uniform(0.2, 0.45)
    x = rng.uniform(0.3, 0.42)
    pitch = math.radians(rng.uniform(30, 70))  # fingers toward the floor
    pos, quat = rest_pos.copy(), rest_quat.copy()
    for side, sign in ((LEFT, 1.0), (RIGHT, -1.0)):
        if which == "both" or which == ("left", "right")[side]:
            pos[side] = [x + rng.uniform(-0.03, 0.03), sign * rng.uniform(0.17, 0.26), z + rng.uniform(-0.02, 0.02)]
            fingers = [math.cos(pitch), 0.0, -math.sin(pitch)]
            palm = [0.0, -sign, 0.0] if rng.uniform() < 0.5 else [-math.sin(pitch), 0.0, -math.cos(pitch)]
            quat[side] = _perturb(g1_wrist_quat(fingers, palm, side), rng, 8)
    tr.add(rng.uniform(1.3, 2.0), pos, quat, hand_pose(rng.uniform(0.0, 0.3)))
    if rng.uniform() < 0.5:
        tr.add(rng.uniform(0.3, 0.5), hand=hand_pose(rng.uniform(0.5, 1.0)))
    tr.add(rng.uniform(0.3, 0.8))
    tr.add(rng.uniform(1.3, 2.0), rest_pos, rest_quat, _relaxed_hand())
    tr.add(rng.uniform(0.2, 0.5))
    return tr


def program_torso_turn(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    sign = rng.choice([-1.0, 1.0])
    phi = sign * math.radians(rng.uniform(40, 80))
    r = rng.uniform(0.3, 0.4)
    z = rng.uniform(0.7, 1.0)
    half = rng.uniform(0.1, 0.16)
    center = np.array([r * math.cos(phi), r * math.sin(phi), z])
    pos, quat = _box_grasp(center, half, yaw=phi)
    quat = np.stack([_perturb(quat[k], rng, 8) for k in range(2)])
    tr.add(rng.uniform(1.0, 1.6), pos, quat, hand_pose(rng.uniform(0.0, 0.3)))
    tr.add(rng.uniform(0.3, 0.8))
    _return(tr, rest_pos, rest_quat, rng, p_return=0.85)
    return tr


def program_wave(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    side = int(rng.integers(0, 2))
    sign = 1.0 if side == LEFT else -1.0
    base = np.array([rng.uniform(0.1, 0.2), sign * rng.uniform(0.28, 0.36), rng.uniform(1.05, 1.2)])
    quat = rest_quat.copy()
    up = g1_wrist_quat([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], side)  # fingers up, palm forward
    quat[side] = up
    pos = rest_pos.copy()
    pos[side] = base
    tr.add(rng.uniform(0.9, 1.3), pos, quat, hand_pose(0.0))
    amp = rng.uniform(0.05, 0.1)
    half_period = rng.uniform(0.25, 0.4)
    for k in range(int(rng.integers(4, 7))):  # 2-3 waves
        p = pos.copy()
        p[side] = base + np.array([0.0, amp * (1 if k % 2 == 0 else -1), 0.0])
        q = quat.copy()
        q[side] = _to_wxyz(Rotation.from_rotvec([math.radians(15) * (1 if k % 2 == 0 else -1), 0, 0]) * _from_wxyz(up))
        tr.add(half_period, p, q)
    tr.add(half_period, pos, quat)
    _return(tr, rest_pos, rest_quat, rng, p_return=0.9)
    return tr


def program_handover(rng, rest_pos, rest_quat) -> _Track:
    tr = _start(rest_pos, rest_quat, rng)
    giver = int(rng.integers(0, 2))
    taker = 1 - giver
    gsign = 1.0 if giver == LEFT else -1.0
    meet = np.array([rng.uniform(0.3, 0.4), rng.uniform(-0.04, 0.04), rng.uniform(0.85, 1.0)])
    gap = rng.uniform(0.1, 0.14)  # between the palms
    pos, quat = rest_pos.copy(), rest_quat.copy()
    hand = _set_hand(_relaxed_hand(), giver, hand_pose(rng.uniform(0.5, 0.9)))
    tr.add(0.4, hand=hand)
    # giver to the middle, palm facing the taker's side
    pos[giver] = meet + np.array([-0.08, gsign * gap / 2, 0.0])
    quat[giver] = g1_wrist_quat([1.0, 0.0, 0.0], [0.0, -gsign, 0.0], giver)
    tr.add(rng.uniform(0.9, 1.3), pos, quat)
    # taker approaches, facing the giver
    p_pre, p_take = pos.copy(), pos.copy()
    q_take = quat.copy()
    p_take[taker] = meet + np.array([-0.08, -gsign * gap / 2, 0.0])
    p_pre[taker] = p_take[taker] + np.array([-0.05, -gsign * 0.06, 0.0])
    q_take[taker] = g1_wrist_quat([1.0, 0.0, 0.0], [0.0, gsign, 0.0], taker)
    tr.add(rng.uniform(0.8, 1.2), p_pre, q_take, _set_hand(hand, taker, hand_pose(0.0)))
    tr.add(rng.uniform(0.3, 0.5), p_take)
    hand = _set_hand(tr.hand[-1], taker, hand_pose(rng.uniform(0.5, 0.9)))
    tr.add(0.4, hand=hand)
    hand = _set_hand(hand, giver, hand_pose(0.0))
    tr.add(0.4, hand=hand)
    p_back = p_take.copy()
    p_back[giver] = rest_pos[giver]
    q_back = q_take.copy()
    q_back[giver] = rest_quat[giver]
    tr.add(rng.uniform(0.8, 1.2), p_back, q_back, _set_hand(hand, giver, _relaxed_hand()))
    p_end = p_back.copy()
    p_end[taker] = rest_pos[taker] + np.array([rng.uniform(0.05, 0.15), 0.0, rng.uniform(0.05, 0.15)])
    tr.add(rng.uniform(0.8, 1.2), p_end)
    tr.add(rng.uniform(0.2, 0.5))
    return tr


# ---------------------------------------------------------------------------
# Table-top programs: the scene of the demonstrations (`wbm.demo.synth`).
#
# Built in a demonstration's scene frame (a person at the origin facing +x, a
# table top at height H in front of them; the wrists start in the demos' ready
# pose: forearms level, palms down, 20-30 cm above the table), then placed in
# the robot frame exactly as `wbm plan` places a demo
# (`wbm.motion.plan.robot_frame_from_demo`: the robot faces along the line from
# the ready wrists' midpoint to the objects' centroid, its pelvis `standoff`
# before the centroid). Objects off to one side therefore turn the whole scene
# (hands, grasps, ready pose) by up to ~40 deg about z in the robot frame, as
# they do in the demos. Grasps follow the demo generator's: palm on a part's
# side, fingers along its +x, the wrist 6.5-10 cm behind its centre, approached
# along the palm normal over the last `PREGRASP_M`.

TABLE_PROGRAMS = ("table_lift", "table_pick_place", "table_pour", "table_handover", "table_lid")
TABLE_HEIGHT_RANGE = (0.70, 0.80)  # m; the demos' table top is at 0.75 (wbm.demo.synth.TABLE_HEIGHT)
PALM_OFFSET_RANGE = (0.012, 0.03)  # m from a held surface to the wrist origin (demos: the 0.016 human palm half thickness)
PREGRASP_M = 0.06  # m; the demos approach the last 6 cm along the palm normal (wbm.demo.synth.PREGRASP_OFFSET)
STANDOFF_RANGE = (0.32, 0.38)  # m, pelvis to the objects' centroid, around `wbm plan`'s default 0.35


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _rz(deg: float) -> Rotation:
    return Rotation.from_euler("z", deg, degrees=True)


def palm_normal(quat: np.ndarray, side: int) -> np.ndarray:
    """(3,) direction the palm of a G1 `*_wrist_yaw_link` with orientation `quat` (wxyz) faces."""
    y = _from_wxyz(quat).as_matrix()[:, 1]
    return -y if side == LEFT else y


def _scene_ready(rng: np.random.Generator, table_z: float) -> tuple[np.ndarray, np.ndarray]:
    """The demos' ready pose of both wrists (scene frame): (2, 3), (2, 4)."""
    pos, quat = np.empty((2, 3)), np.empty((2, 4))
    for side, sign in ((LEFT, 1.0), (RIGHT, -1.0)):
        pos[side] = [_u(rng, 0.17, 0.27), sign * _u(rng, 0.18, 0.26), table_z + _u(rng, 0.2, 0.3)]
        quat[side] = _perturb(g1_wrist_quat(_rz(_u(rng, -10, 10)).apply([1.0, 0.0, 0.0]), [0.0, 0.0, -1.0], side), rng, 6)
    return pos, quat


def _side_grasp(center, yaw_deg: float, half_width: float, side: int, back: float, up: float, palm: float):
    """Wrist pose (3,), (4,) holding a part by its side: fingers along the part's +x
    (yawed by `yaw_deg`), the palm on its +y face (left hand) or -y face (right),
    `palm` m off that face, `back` m behind the part's centre and `up` m above it."""
    sign = 1.0 if side == LEFT else -1.0
    rot = _rz(yaw_deg)
    pos = np.asarray(center, dtype=np.float64) + rot.apply([-back, sign * (half_width + palm), up])
    return pos, g1_wrist_quat(rot.apply([1.0, 0.0, 0.0]), rot.apply([0.0, -sign, 0.0]), side)


def _pregrasp(pos: np.ndarray, quat: np.ndarray, side: int) -> np.ndarray:
    return pos - PREGRASP_M * palm_normal(quat, side)


def _scene_track(ready_pos: np.ndarray, ready_quat: np.ndarray) -> _Track:
    return _Track([0.0], [ready_pos.copy()], [ready_quat.copy()], [_relaxed_hand()])


def _move(tr: _Track, dt: float, sides: dict[int, tuple[np.ndarray, np.ndarray | None]], hand=None) -> None:
    """A keyframe moving the wrists in `sides` ({side: (pos, quat or None)}); the others hold."""
    pos, quat = tr.pos[-1].copy(), tr.quat[-1].copy()
    for k, (p, q) in sides.items():
        pos[k] = p
        if q is not None:
            quat[k] = q
    tr.add(dt, pos, quat, hand)


def _hands(base: np.ndarray, closures: dict[int, float]) -> np.ndarray:
    """Hand joints `base` (14,) with each hand in `closures` ({side: closure}) set to `hand_pose(closure)`."""
    out = base.copy()
    for k, closure in closures.items():
        out = _set_hand(out, k, hand_pose(closure))
    return out


def _place_scene(tr_scene: _Track, objects0, rest_pos, rest_quat, rng, p_return: float, idle: int | None = None) -> _Track:
    """Robot-frame clip of a scene-frame track: stand still, move to its first (ready)
    keyframe, play it, hold, maybe return to the standing pose. `objects0` (K, 3):
    the objects' first positions (they choose the robot frame); `idle`: a wrist that
    stays at the standing pose instead."""
    robot_pos_w, robot_quat_w = robot_frame_from_demo(
        tr_scene.pos[0][None], np.asarray(objects0, dtype=np.float64)[None], _u(rng, *STANDOFF_RANGE)
    )
    to_robot = _from_wxyz(robot_quat_w).inv()
    tr_robot = tr_scene.transformed(to_robot, -to_robot.apply(robot_pos_w))
    if idle is not None:
        for p, q in zip(tr_robot.pos, tr_robot.quat):
            p[idle], q[idle] = rest_pos[idle], rest_quat[idle]
    tr = _start(rest_pos, rest_quat, rng)
    tr.extend(tr_robot, _u(rng, 0.7, 1.0))
    tr.add(_u(rng, 0.2, 0.4))
    _return(tr, rest_pos, rest_quat, rng, p_return)
    return tr


def program_table_lift(rng, rest_pos, rest_quat) -> _Track:
    table_z = _u(rng, *TABLE_HEIGHT_RANGE)
    ready_pos, ready_quat = _scene_ready(rng, table_z)
    half_w, half_z = _u(rng, 0.08, 0.15), _u(rng, 0.05, 0.09)
    c0 = np.array([_u(rng, 0.48, 0.6), _u(rng, -0.1, 0.1), table_z + half_z])
    c1 = c0 + [_u(rng, -0.04, 0.06), _u(rng, -0.1, 0.1), 0.0]
    yaw0 = _u(rng, -15, 15)
    yaw1 = yaw0 + _u(rng, -15, 15)
    back, up, palm = _u(rng, 0.07, 0.1), _u(rng, -0.03, 0.0), _u(rng, *PALM_OFFSET_RANGE)

    def grasp(center, yaw):
        return {k: _side_grasp(center, yaw, half_w, k, back, up, palm) for k in (LEFT, RIGHT)}

    lift = np.array([0.0, 0.0, _u(rng, 0.08, 0.2)])
    g0, g_up, g1 = grasp(c0, yaw0), grasp(c0 + lift, yaw0), grasp(c1 + lift, yaw1)
    g_down = grasp(c1, yaw1)
    closure = _u(rng, 0.6, 1.0)
    tr = _scene_track(ready_pos, ready_quat)
    _move(tr, _u(rng, 0.65, 0.9), {k: (_pregrasp(*g0[k], k), g0[k][1]) for k in g0}, hand_pose(0.0))
    _move(tr, _u(rng, 0.3, 0.45), g0)
    tr.add(_u(rng, 0.25, 0.4), hand=hand_pose(closure))
    _move(tr, _u(rng, 0.5, 0.8), g_up)
    _move(tr, _u(rng, 0.5, 0.8), g1)
    _move(tr, _u(rng, 0.5, 0.8), g_down)
    tr.add(_u(rng, 0.25, 0.4), hand=hand_pose(0.0))
    _move(tr, _u(rng, 0.3, 0.45), {k: (_pregrasp(*g_down[k], k), None) for k in g_down})
    tr.add(_u(rng, 0.65, 0.9), ready_pos, ready_quat, _relaxed_hand())
    return _place_scene(tr, [c0], rest_pos, rest_quat, rng, p_return=0.3)


def program_table_pick_place(rng, rest_pos, rest_quat) -> _Track:
    side = RIGHT if rng.uniform() < 0.6 else LEFT
    sign = 1.0 if side == LEFT else -1.0
    table_z = _u(rng, *TABLE_HEIGHT_RANGE)
    ready_pos, ready_quat = _scene_ready(rng, table_z)
    radius, half_h = _u(rng, 0.03, 0.06), _u(rng, 0.04, 0.08)
    back, up, palm = _u(rng, 0.065, 0.09), _u(rng, -0.03, 0.03), _u(rng, *PALM_OFFSET_RANGE)
    # Mostly toward and past the middle, as the mug demo (its hand ends across the body at table height),
    # then back: two transfers a clip (a hand across the body low in front is the rarest pose otherwise).
    toward = -sign if rng.uniform() < 0.8 else sign
    stops = [np.array([_u(rng, 0.45, 0.58), sign * _u(rng, -0.08, 0.2), table_z + half_h])]
    yaws = [_u(rng, -20, 20)]
    for k in range(2):
        y = stops[-1][1] + (toward if k == 0 else -toward) * _u(rng, 0.06, 0.3)
        stops.append(np.array([_u(rng, 0.45, 0.6), float(np.clip(y, -0.25, 0.25)), stops[0][2]]))
        yaws.append(yaws[-1] + _u(rng, -10, 10))
    grasps = [_side_grasp(p, yaw, radius, side, back, up, palm) for p, yaw in zip(stops, yaws)]
    tr = _scene_track(ready_pos, ready_quat)
    _move(tr, _u(rng, 0.65, 0.9), {side: (_pregrasp(*grasps[0], side), grasps[0][1])}, _hands(_relaxed_hand(), {side: 0.0}))
    for k in range(len(stops) - 1):
        _move(tr, _u(rng, 0.3, 0.45), {side: grasps[k]})
        tr.add(_u(rng, 0.25, 0.4), hand=_hands(tr.hand[-1], {side: _u(rng, 0.6, 1.0)}))
        lifted = 0.5 * (stops[k] + stops[k + 1]) + [0.0, 0.0, _u(rng, 0.06, 0.15)]
        _move(tr, _u(rng, 0.45, 0.75), {side: _side_grasp(lifted, 0.5 * (yaws[k] + yaws[k + 1]), radius, side, back, up, palm)})
        _move(tr, _u(rng, 0.45, 0.75), {side: grasps[k + 1]})
        tr.add(_u(rng, 0.25, 0.4), hand=_hands(tr.hand[-1], {side: 0.0}))
        _move(tr, _u(rng, 0.3, 0.45), {side: (_pregrasp(*grasps[k + 1], side), None)})
    _move(tr, _u(rng, 0.65, 0.9), {side: (ready_pos[side], ready_quat[side])}, _relaxed_hand())
    idle = 1 - side if rng.uniform() < 0.2 else None  # the other hand mostly waits in the ready pose, as in the demos
    return _place_scene(tr, stops[:1], rest_pos, rest_quat, rng, p_return=0.0, idle=idle)


def program_table_pour(rng, rest_pos, rest_quat) -> _Track:
    pour = RIGHT if rng.uniform() < 0.7 else LEFT
    hold = 1 - pour
    sign = 1.0 if pour == LEFT else -1.0
    table_z = _u(rng, *TABLE_HEIGHT_RANGE)
    ready_pos, ready_quat = _scene_ready(rng, table_z)
    r_pitcher, h_pitcher = _u(rng, 0.035, 0.05), _u(rng, 0.06, 0.09)
    r_cup, h_cup = _u(rng, 0.03, 0.045), _u(rng, 0.035, 0.055)
    pitcher0 = np.array([_u(rng, 0.46, 0.55), sign * _u(rng, 0.1, 0.2), table_z + h_pitcher])
    cup = np.array([_u(rng, 0.5, 0.6), -sign * _u(rng, 0.03, 0.12), table_z + h_cup])
    pitcher1 = np.array([cup[0] + _u(rng, -0.03, 0.02), cup[1] + sign * _u(rng, 0.08, 0.13), table_z + _u(rng, 0.2, 0.28)])
    palm = _u(rng, *PALM_OFFSET_RANGE)
    g_pour = _side_grasp(pitcher0, _u(rng, -10, 10), r_pitcher, pour, _u(rng, 0.07, 0.09), _u(rng, 0.0, 0.04), palm)
    g_hold = _side_grasp(cup, _u(rng, -10, 10), r_cup, hold, _u(rng, 0.065, 0.085), _u(rng, -0.02, 0.01), palm)
    g_up = (g_pour[0] + pitcher1 - pitcher0, g_pour[1])
    # Tilt the pitcher's top toward the cup: about +x for the left hand (top to -y), -x for the right.
    tilt = np.array([sign * _u(rng, 1.0, 1.7), 0.0, 0.0])
    tr = _scene_track(ready_pos, ready_quat)
    _move(tr, _u(rng, 0.65, 0.9), {pour: (_pregrasp(*g_pour, pour), g_pour[1]), hold: (_pregrasp(*g_hold, hold), g_hold[1])},
          hand_pose(0.0))
    _move(tr, _u(rng, 0.3, 0.45), {pour: g_pour, hold: g_hold})
    tr.add(_u(rng, 0.25, 0.4), hand=hand_pose(_u(rng, 0.6, 1.0)))
    _move(tr, _u(rng, 0.6, 0.9), {pour: g_up})
    tr.add_arc(_u(rng, 0.8, 1.1), [pour], pitcher1, tilt)
    tr.add(_u(rng, 0.3, 0.7))
    tr.add_arc(_u(rng, 0.7, 1.0), [pour], pitcher1, -tilt)
    _move(tr, _u(rng, 0.5, 0.8), {pour: g_pour})
    tr.add(_u(rng, 0.25, 0.4), hand=hand_pose(0.0))
    _move(tr, _u(rng, 0.3, 0.45), {pour: (_pregrasp(*g_pour, pour), None), hold: (_pregrasp(*g_hold, hold), None)})
    tr.add(_u(rng, 0.65, 0.9), ready_pos, ready_quat, _relaxed_hand())
    return _place_scene(tr, [pitcher0, cup], rest_pos, rest_quat, rng, p_return=0.2)


def program_table_handover(rng, rest_pos, rest_quat) -> _Track:
    giver = RIGHT if rng.uniform() < 0.6 else LEFT
    taker = 1 - giver
    gsign = 1.0 if giver == LEFT else -1.0
    table_z = _u(rng, *TABLE_HEIGHT_RANGE)
    ready_pos, ready_quat = _scene_ready(rng, table_z)
    radius, half_h = _u(rng, 0.05, 0.09), _u(rng, 0.02, 0.05)
    p0 = np.array([_u(rng, 0.46, 0.56), gsign * _u(rng, 0.1, 0.2), table_z + half_h])
    p_mid = np.array([_u(rng, 0.46, 0.56), _u(rng, -0.04, 0.04), table_z + half_h + _u(rng, 0.08, 0.18)])
    p1 = np.array([_u(rng, 0.46, 0.58), -gsign * _u(rng, 0.1, 0.2), table_z + half_h])
    palm = _u(rng, *PALM_OFFSET_RANGE)
    giver_grip = (_u(rng, -10, 10), radius, giver, _u(rng, 0.07, 0.095), _u(rng, -0.02, 0.01), palm)
    taker_grip = (_u(rng, -10, 10), radius, taker, _u(rng, 0.07, 0.095), _u(rng, -0.02, 0.01), palm)
    g0, g_mid = _side_grasp(p0, *giver_grip), _side_grasp(p_mid, *giver_grip)
    t_mid, t1 = _side_grasp(p_mid, *taker_grip), _side_grasp(p1, *taker_grip)
    tr = _scene_track(ready_pos, ready_quat)
    _move(tr, _u(rng, 0.65, 0.9), {giver: (_pregrasp(*g0, giver), g0[1])}, _hands(_relaxed_hand(), {giver: 0.0}))
    _move(tr, _u(rng, 0.3, 0.45), {giver: g0})
    tr.add(_u(rng, 0.25, 0.4), hand=_hands(tr.hand[-1], {giver: _u(rng, 0.6, 1.0)}))
    _move(tr, _u(rng, 0.7, 1.0), {giver: g_mid, taker: (_pregrasp(*t_mid, taker), t_mid[1])}, _hands(tr.hand[-1], {taker: 0.0}))
    _move(tr, _u(rng, 0.3, 0.45), {taker: t_mid})
    tr.add(_u(rng, 0.25, 0.4), hand=_hands(tr.hand[-1], {taker: _u(rng, 0.6, 1.0)}))
    tr.add(_u(rng, 0.25, 0.4), hand=_hands(tr.hand[-1], {giver: 0.0}))
    _move(tr, _u(rng, 0.3, 0.45), {giver: (_pregrasp(*g_mid, giver), None)})
    _move(tr, _u(rng, 0.7, 1.0), {giver: (ready_pos[giver], ready_quat[giver]), taker: t1}, _set_hand(tr.hand[-1], giver, _relaxed_hand()))
    tr.add(_u(rng, 0.25, 0.4), hand=_hands(tr.hand[-1], {taker: 0.0}))
    _move(tr, _u(rng, 0.3, 0.45), {taker: (_pregrasp(*t1, taker), None)})
    _move(tr, _u(rng, 0.65, 0.9), {taker: (ready_pos[taker], ready_quat[taker])}, _relaxed_hand())
    return _place_scene(tr, [p0], rest_pos, rest_quat, rng, p_return=0.2)


def program_table_lid(rng, rest_pos, rest_quat) -> _Track:
    opener = RIGHT if rng.uniform() < 0.7 else LEFT
    steady = 1 - opener
    osign = 1.0 if opener == LEFT else -1.0
    table_z = _u(rng, *TABLE_HEIGHT_RANGE)
    ready_pos, ready_quat = _scene_ready(rng, table_z)
    hx, hy, hz, lid_half = _u(rng, 0.07, 0.11), _u(rng, 0.09, 0.14), _u(rng, 0.04, 0.08), _u(rng, 0.008, 0.015)
    base = np.array([_u(rng, 0.5, 0.6), _u(rng, -0.05, 0.05), table_z + hz])
    yaw = _u(rng, -10, 10)
    rot = _rz(yaw)
    palm = _u(rng, *PALM_OFFSET_RANGE)
    g_steady = _side_grasp(base, yaw, hy, steady, _u(rng, 0.07, 0.095), -_u(rng, 0.0, 0.04), palm)
    # Opener: palm down on the lid's front edge, the fingers along +x over its top.
    top = hz + 2.0 * lid_half + palm + 0.003
    g_open = (base + rot.apply([-hx - _u(rng, 0.09, 0.12), osign * _u(rng, 0.0, 0.05), top]),
              g1_wrist_quat(rot.apply([1.0, 0.0, 0.0]), [0.0, 0.0, -1.0], opener))
    hinge = base + rot.apply([hx, 0.0, hz])  # along the back top edge; +angle about +y lifts the front
    opening = _u(rng, 0.8, 1.35) * rot.apply([0.0, 1.0, 0.0])
    tr = _scene_track(ready_pos, ready_quat)
    _move(tr, _u(rng, 0.65, 0.9), {opener: (_pregrasp(*g_open, opener), g_open[1]), steady: (_pregrasp(*g_steady, steady), g_steady[1])},
          hand_pose(0.0))
    _move(tr, _u(rng, 0.3, 0.45), {opener: g_open, steady: g_steady})
    tr.add(_u(rng, 0.25, 0.4), hand=hand_pose(_u(rng, 0.5, 0.9)))
    tr.add_arc(_u(rng, 0.9, 1.3), [opener], hinge, opening)
    tr.add(_u(rng, 0.3, 0.6))
    tr.add_arc(_u(rng, 0.9, 1.3), [opener], hinge, -opening)
    tr.add(_u(rng, 0.25, 0.4), hand=hand_pose(0.0))
    _move(tr, _u(rng, 0.3, 0.45), {opener: (_pregrasp(*g_open, opener), None), steady: (_pregrasp(*g_steady, steady), None)})
    tr.add(_u(rng, 0.65, 0.9), ready_pos, ready_quat, _relaxed_hand())
    lid = base + [0.0, 0.0, hz + lid_half]
    return _place_scene(tr, [base, lid], rest_pos, rest_quat, rng, p_return=0.3)


# ---------------------------------------------------------------------------
# Coverage programs: the rest of the reachable wrist workspace (arms raised, out
# to the side, overhead, behind the torso, across the midline, full extension,
# crouches and lunges) and stepping/turning in place, with the palms turned
# every way the wrist allows. Feet stay planted except in `step` and `turn`.
#
# Arm directions are drawn about the shoulder (`SHOULDER_POS`, the
# `*_shoulder_roll_link` at the standing keyframe) as an azimuth from +x toward
# the arm's own side (90 deg = straight out sideways, > 90 behind) and an
# elevation above horizontal, at a fraction of `ARM_REACH_M` (shoulder roll link
# to `*_wrist_yaw_link` with the elbow straight, measured by FK: 0.37 m); the
# waist and legs carry the rest of a reach.

COVERAGE_PROGRAMS = (
    "arms_spread",
    "side_reach",
    "overhead",
    "behind_reach",
    "cross_reach",
    "full_reach",
    "crouch_reach",
    "lunge_reach",
    "step",
    "turn",
)
SHOULDER_POS = np.array([0.0, 0.141, 1.046])  # m, left; the right is the mirror in y
ARM_REACH_M = 0.37


def _shoulder(side: int) -> np.ndarray:
    return SHOULDER_POS if side == LEFT else _mirror(SHOULDER_POS)


def _arm_dir(side: int, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit direction (3,): `azimuth_deg` from +x toward the arm's side, `elevation_deg` up."""
    sign = 1.0 if side == LEFT else -1.0
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), sign * math.cos(e) * math.sin(a), math.sin(e)])


def _palm_about(fingers: np.ndarray, side: int, roll_deg: float) -> np.ndarray:
    """Wrist quat with fingers along `fingers`, the palm turned `roll_deg` about them
    from facing down (or, for fingers near vertical, from facing forward)."""
    f = np.asarray(fingers, dtype=np.float64) / np.linalg.norm(fingers)
    ref = np.array([0.0, 0.0, -1.0]) if abs(f[2]) < 0.8 else np.array([1.0, 0.0, 0.0])
    n = ref - np.dot(ref, f) * f
    n = Rotation.from_rotvec(math.radians(roll_deg) * f).apply(n / np.linalg.norm(n))
    return g1_wrist_quat(f, n, side)


def _arm_pose(rng, side: int, azimuth_deg: float, elevation_deg: float, frac: float, roll_range=(-150.0, 150.0)):
    """Wrist pose (3,), (4,) at `frac` of the arm's reach in a direction, fingers roughly along
    the arm (perturbed 15 deg), the palm rolled uniformly in `roll_range`."""
    d = _arm_dir(side, azimuth_deg, elevation_deg)
    pos = _shoulder(side) + frac * ARM_REACH_M * d
    fingers = Rotation.from_rotvec(math.radians(15.0) * rng.uniform(-1, 1, 3)).apply(d)
    return pos, _palm_about(fingers, side, _u(rng, *roll_range))


MAX_MEAN_SPEED_M_S = 0.7
"""Coverage moves last at least distance / this (a min-jerk peak is 1.875 x the mean: 1.3 m/s)."""
MAX_MEAN_TURN_RAD_S = 2.5
"""... and at least angle / this (peak 4.7 rad/s = 9 deg per frame at 30 fps)."""


@dataclasses.dataclass(frozen=True)
class _Pace:
    """Speed limits of a clip's moves: mean wrist speed (m/s), mean wrist turn (rad/s), shortest move (s)."""

    speed: float
    turn: float
    min_s: float = 0.0

    def move_time(self, rng, tr: "_Track", pos: np.ndarray, quat: np.ndarray, lo: float, hi: float) -> float:
        """A duration drawn in [lo, hi] s, stretched so that no wrist moves from the track's last keyframe to
        (pos (2, 3), quat (2, 4)) faster than this pace."""
        dist = float(np.linalg.norm(pos - tr.pos[-1], axis=-1).max())
        angle = max(float((_from_wxyz(tr.quat[-1][k]).inv() * _from_wxyz(quat[k])).magnitude()) for k in range(2))
        return max(_u(rng, lo, hi), self.min_s, dist / self.speed, angle / self.turn)


def _move_time(rng, tr: _Track, pos: np.ndarray, quat: np.ndarray, lo: float, hi: float) -> float:
    """A duration drawn in [lo, hi] s, stretched so that no wrist moves from the track's last
    keyframe to (pos (2, 3), quat (2, 4)) faster than the mean speed limits above."""
    return _Pace(MAX_MEAN_SPEED_M_S, MAX_MEAN_TURN_RAD_S).move_time(rng, tr, pos, quat, lo, hi)


def _sides(rng, p_both: float = 0.4) -> list[int]:
    if rng.uniform() < p_both:
        return [LEFT, RIGHT]
    return [int(rng.integers(0, 2))]


def _pose_sequence(rng, tr: _Track, rest_pos, rest_quat, poses_fn, num_poses: int, p_return: float) -> _Track:
    """Move through `num_poses` poses {side: (pos, quat)} from `poses_fn(k)`, holding each."""
    pos, quat = rest_pos.copy(), rest_quat.copy()
    for k in range(num_poses):
        for side, (p, q) in poses_fn(k).items():
            pos[side], quat[side] = p, q
        tr.add(_move_time(rng, tr, pos, quat, 0.9, 1.5), pos.copy(), quat.copy(), _hands(tr.hand[-1], {s: _u(rng, 0.0, 0.6) for s in (LEFT, RIGHT)}))
        tr.add(_u(rng, 0.3, 1.2))  # hold
    if rng.uniform() < p_return:
        tr.add(_move_time(rng, tr, rest_pos, rest_quat, 0.9, 1.5), rest_pos, rest_quat, _relaxed_hand())
        tr.add(_u(rng, 0.2, 0.5))
    return tr


def program_arms_spread(rng, rest_pos, rest_quat) -> _Track:
    """Both arms out to the sides (a T-pose a third of the time), raised or lowered, held."""
    tr = _start(rest_pos, rest_quat, rng)

    def poses(k):
        if k == 0 and rng.uniform() < 0.35:  # the T-pose: arms straight out, palms down
            return {s: (_shoulder(s) + 0.97 * ARM_REACH_M * _arm_dir(s, 90.0, 0.0), _palm_about(_arm_dir(s, 90.0, 0.0), s, 0.0)) for s in (LEFT, RIGHT)}
        az, el, frac = _u(rng, 55, 100), _u(rng, -35, 50), _u(rng, 0.8, 0.97)
        return {s: _arm_pose(rng, s, az + _u(rng, -10, 10), el + _u(rng, -10, 10), frac, (-120.0, 120.0)) for s in (LEFT, RIGHT)}

    return _pose_sequence(rng, tr, rest_pos, rest_quat, poses, int(rng.integers(1, 3)), p_return=0.7)


def program_side_reach(rng, rest_pos, rest_quat) -> _Track:
    """One or both hands out to the side, from hip to above-shoulder height."""
    tr = _start(rest_pos, rest_quat, rng)
    sides = _sides(rng, 0.3)

    def poses(k):
        return {s: _arm_pose(rng, s, _u(rng, 60, 115), _u(rng, -55, 45), _u(rng, 0.75, 0.97)) for s in sides}

    return _pose_sequence(rng, tr, rest_pos, rest_quat, poses, int(rng.integers(1, 4)), p_return=0.7)


def program_overhead(rng, rest_pos, rest_quat) -> _Track:
    """One or both hands above the head, palms forward, inward, up or back."""
    tr = _start(rest_pos, rest_quat, rng)
    sides = _sides(rng, 0.5)

    def poses(k):
        return {s: _arm_pose(rng, s, _u(rng, -10, 100), _u(rng, 55, 88), _u(rng, 0.75, 0.97), (-180.0, 180.0)) for s in sides}

    return _pose_sequence(rng, tr, rest_pos, rest_quat, poses, int(rng.integers(1, 3)), p_return=0.7)


def program_behind_reach(rng, rest_pos, rest_quat) -> _Track:
    """A hand (or both) behind the torso: beside and behind the hip, low to mid height."""
    tr = _start(rest_pos, rest_quat, rng)
    sides = _sides(rng, 0.3)

    def poses(k):
        return {s: _arm_pose(rng, s, _u(rng, 105, 150), _u(rng, -75, 10), _u(rng, 0.7, 0.95)) for s in sides}

    return _pose_sequence(rng, tr, rest_pos, rest_quat, poses, int(rng.integers(1, 3)), p_return=0.8)


def program_cross_reach(rng, rest_pos, rest_quat) -> _Track:
    """One hand reaches across the midline to the other side (the waist turns with it)."""
    tr = _start(rest_pos, rest_quat, rng)
    side = int(rng.integers(0, 2))
    sign = 1.0 if side == LEFT else -1.0

    def poses(k):
        p = np.array([_u(rng, 0.2, 0.42), -sign * _u(rng, 0.05, 0.32), _u(rng, 0.6, 1.35)])
        fingers = p - _shoulder(side)
        fingers = Rotation.from_rotvec(math.radians(15.0) * rng.uniform(-1, 1, 3)).apply(fingers)
        return {side: (p, _palm_about(fingers, side, _u(rng, -150, 150)))}

    return _pose_sequence(rng, tr, rest_pos, rest_quat, poses, int(rng.integers(1, 3)), p_return=0.8)


def program_full_reach(rng, rest_pos, rest_quat) -> _Track:
    """One hand at (nearly) full extension, 1-3 directions from low in front to high behind."""
    tr = _start(rest_pos, rest_quat, rng)
    side = int(rng.integers(0, 2))

    def poses(k):
        return {side: _arm_pose(rng, side, _u(rng, -40, 135), _u(rng, -60, 80), _u(rng, 0.9, 1.0))}

    return _pose_sequence(rng, tr, rest_pos, rest_quat, poses, int(rng.integers(1, 4)), p_return=0.7)


def program_crouch_reach(rng, rest_pos, rest_quat) -> _Track:
    """Crouch: one or both hands 0.1-0.45 m above the floor, in front or to the side."""
    tr = _start(rest_pos, rest_quat, rng)
    sides = _sides(rng, 0.5)
    pos, quat = rest_pos.copy(), rest_quat.copy()
    x, z = _u(rng, 0.25, 0.5), _u(rng, 0.1, 0.45)
    for s in sides:
        sign = 1.0 if s == LEFT else -1.0
        pos[s] = [x + _u(rng, -0.04, 0.04), sign * _u(rng, 0.12, 0.4) if len(sides) == 2 else sign * _u(rng, -0.1, 0.4), z + _u(rng, -0.03, 0.03)]
        pitch = math.radians(_u(rng, 20, 80))
        fingers = _rz(_u(rng, -30, 30) * sign).apply([math.cos(pitch), 0.0, -math.sin(pitch)])
        quat[s] = _palm_about(fingers, s, _u(rng, -120, 120))
    tr.add(_move_time(rng, tr, pos, quat, 1.4, 2.0), pos, quat, _hands(tr.hand[-1], {s: _u(rng, 0.0, 0.8) for s in sides}))
    tr.add(_u(rng, 0.3, 1.0))
    tr.add(_move_time(rng, tr, rest_pos, rest_quat, 1.4, 2.0), rest_pos, rest_quat, _relaxed_hand())
    tr.add(_u(rng, 0.2, 0.5))
    return tr


def program_lunge_reach(rng, rest_pos, rest_quat) -> _Track:
    """One hand low and far, in front or out to the side (feet planted: the hips drop and lean)."""
    tr = _start(rest_pos, rest_quat, rng)
    side = int(rng.integers(0, 2))
    sign = 1.0 if side == LEFT else -1.0
    pos, quat = rest_pos.copy(), rest_quat.copy()
    az = math.radians(_u(rng, -20, 80))  # from straight ahead toward the hand's side
    r, z = _u(rng, 0.45, 0.62), _u(rng, 0.2, 0.65)
    pos[side] = [r * math.cos(az), sign * r * math.sin(az), z]
    fingers = pos[side] - _shoulder(side)
    quat[side] = _palm_about(fingers, side, _u(rng, -120, 120))
    tr.add(_move_time(rng, tr, pos, quat, 1.3, 2.0), pos, quat, _hands(tr.hand[-1], {side: _u(rng, 0.0, 0.8)}))
    tr.add(_u(rng, 0.3, 1.0))
    tr.add(_move_time(rng, tr, rest_pos, rest_quat, 1.3, 2.0), rest_pos, rest_quat, _relaxed_hand())
    tr.add(_u(rng, 0.2, 0.5))
    return tr


def _carried_pose(rng, rest_pos, rest_quat):
    """Wrists (2, 3), (2, 4) held while stepping: at rest, a box in front, or a hand raised."""
    kind = rng.choice(["rest", "box", "raised"], p=[0.4, 0.35, 0.25])
    if kind == "box":
        center = np.array([_u(rng, 0.28, 0.38), 0.0, _u(rng, 0.8, 1.0)])
        return _box_grasp(center, _u(rng, 0.1, 0.16), _u(rng, -0.3, 0.3))
    pos, quat = rest_pos.copy(), np.stack([_perturb(rest_quat[k], rng, 10) for k in range(2)])
    if kind == "raised":
        s = int(rng.integers(0, 2))
        pos[s], quat[s] = _arm_pose(rng, s, _u(rng, 0, 90), _u(rng, -20, 60), _u(rng, 0.75, 0.9), (-90.0, 90.0))
    return pos, quat


def _stepping_track(rng, rest_pos, rest_quat, goal_centre, num_steps: int, lead: int, gait: str) -> _Track:
    """Wrists (in the body frame that `stepping.render_footsteps` moves) take a carried pose,
    then the feet take `num_steps` steps to `goal_centre` (x, y, yaw relative to the start)."""
    tr = _start(rest_pos, rest_quat, rng)
    pos, quat = _carried_pose(rng, rest_pos, rest_quat)
    tr.add(_move_time(rng, tr, pos, quat, 0.8, 1.2), pos, quat, _hands(tr.hand[-1], {s: _u(rng, 0.0, 0.7) for s in (LEFT, RIGHT)}))
    feet, _ = stepping.stand_feet()
    timing = stepping.StepTiming(
        shift_s=_u(rng, 0.5, 0.7), swing_s=_u(rng, 0.45, 0.7), settle_s=_u(rng, 0.5, 0.8), clearance_m=_u(rng, 0.03, 0.06)
    )
    goal = stepping.feet_centre(feet) + np.asarray(goal_centre)
    targets = stepping.step_targets(feet, goal, num_steps, lead, gait)
    steps = stepping.schedule_footsteps(targets, feet, tr.times[-1], timing)
    end = stepping.steps_end_time(steps, timing)
    tr.add(end - tr.times[-1])  # the carried pose holds (in the body frame) while stepping
    if rng.uniform() < 0.6:
        tr.add(_move_time(rng, tr, rest_pos, rest_quat, 0.9, 1.3), rest_pos, rest_quat, _relaxed_hand())
    tr.add(_u(rng, 0.2, 0.5))
    tr.steps = (tuple(steps), timing)
    return tr


def program_step(rng, rest_pos, rest_quat) -> _Track:
    """2-4 alternating steps of 10-30 cm forward, back or diagonally (walking: the feet pass)."""
    num_steps = int(rng.integers(2, 5))
    step_len = _u(rng, 0.1, 0.3)
    distance = step_len if num_steps == 2 else step_len * (num_steps - 1) / 2.0
    heading = math.radians(rng.choice([0.0, 180.0, 30.0, -30.0, 150.0, -150.0]) + _u(rng, -15, 15))
    goal = [distance * math.cos(heading), distance * math.sin(heading), math.radians(_u(rng, -10, 10))]
    lead = LEFT if math.sin(heading) > 0 else RIGHT if math.sin(heading) < 0 else int(rng.integers(0, 2))
    return _stepping_track(rng, rest_pos, rest_quat, goal, num_steps, lead, "walk")


def program_turn(rng, rest_pos, rest_quat) -> _Track:
    """Turn in place by 20-90 deg in 2 or 4 steps (the foot on the turn's side opens first)."""
    angle = _u(rng, 20, 90) * rng.choice([-1.0, 1.0])
    num_steps = 2 if abs(angle) < 45 and rng.uniform() < 0.6 else 4
    goal = [_u(rng, -0.03, 0.03), _u(rng, -0.03, 0.03), math.radians(angle)]
    return _stepping_track(rng, rest_pos, rest_quat, goal, num_steps, LEFT if angle > 0 else RIGHT, "shuffle")


# ---------------------------------------------------------------------------
# Locomotion programs (issue 32): the body walks a designed path (`WalkSpec`) with the wrists in a carried pose;
# the footsteps and COM come from `wbm.motion.walking` (the planners' own walk), so the library shows the
# network the walks the planners make.

LOCOMOTION_PROGRAMS = ("walk", "side_walk", "pivot")
EXTRA_WALKING_PROGRAMS = ("long_walk", "fast_walk")
"""Walks longer or faster than the library's (issue 29: 10 s at 1 m/s; 1.1-1.35 m/s), in neither the shipped
library nor its walking block: `wbm data motions --num-clips 0 --num-table-clips 0 --num-coverage-clips 0
--num-locomotion-clips N --locomotion-programs long_walk pivot` makes a locomotion set the tracker never trained
on; the cruise block (`SynthConfig.num_cruise_clips`) trains on them."""
HARD_TO_ACCEPT_WALKS = ("fast_walk",)
"""Walks drawn up to `SynthConfig.max_fast_attempts` times: above ~1.2 m/s the IK's wrist error nears the 1 cm
acceptance (0.99 cm on a straight 1.2 m/s walk, 1.29 at 1.4): the 24 `fast_walk` clips of data/motions_cruise took
5.5 draws each on average, up to 20 (12 draws left clip 738 without a clip; the rejected draws' errors 1.0-6.7 cm,
at the swing's fastest frames)."""
CRUISE_PROGRAMS = ("fast_walk", "long_walk", "fast_walk")
"""The cruise block's cycle: two fast walks to each long one (the installment-4 tracker held every 10-s walk at
1 m/s of the held-out locomotion set, 20 of 20, and 7 of 8 fast walks: the one it lost drifted out at 1.3 m/s)."""
WALKING_PROGRAMS = LOCOMOTION_PROGRAMS + EXTRA_WALKING_PROGRAMS
DURATION_LIMITS_S: dict[str, tuple[float, float]] = {"long_walk": (MIN_DURATION, 18.0), "fast_walk": (MIN_DURATION, 12.0)}
"""Programs whose clips may pass `MAX_DURATION` (s): `make_program` fits the others into 2-8 s."""


@dataclasses.dataclass(frozen=True)
class WalkSpec:
    """A support path relative to the start (robot frame): still until `t0_s`, then a minimum-jerk speed ramp of
    `ramp_s` to `speed_mps`, `cruise_s` at it, a ramp down, still; travelling at `direction_rad` from the heading
    (0 forward, +-pi/2 sideways, pi back) while the heading turns at `curvature_per_m` per metre travelled, plus a
    turn on the spot of `turn_rad` (minimum jerk over the whole span)."""

    t0_s: float
    ramp_s: float
    cruise_s: float
    speed_mps: float
    direction_rad: float = 0.0
    curvature_per_m: float = 0.0
    turn_rad: float = 0.0

    @property
    def end_s(self) -> float:
        return self.t0_s + 2.0 * self.ramp_s + self.cruise_s

    def scaled(self, k: float) -> "WalkSpec":
        """The same path with time stretched by `k`."""
        return dataclasses.replace(self, t0_s=self.t0_s * k, ramp_s=self.ramp_s * k, cruise_s=self.cruise_s * k,
                                   speed_mps=self.speed_mps / k)

    def render(self, t: np.ndarray) -> np.ndarray:
        """(T, 3) path poses (x, y, yaw) at times `t (T,)` s."""
        u = t - self.t0_s
        v = self.speed_mps * (min_jerk(u / self.ramp_s) - min_jerk((u - self.ramp_s - self.cruise_s) / self.ramp_s))
        dt = np.diff(t, prepend=t[0])
        ds = v * dt
        yaw = np.cumsum(self.curvature_per_m * ds) + self.turn_rad * min_jerk(u / max(self.end_s - self.t0_s, 1e-3))
        heading = yaw + self.direction_rad
        xy = np.cumsum(np.stack([np.cos(heading) * ds, np.sin(heading) * ds], -1), axis=0)
        return np.concatenate([xy, yaw[:, None]], -1)


def _walking_track(rng, rest_pos, rest_quat, spec_fn) -> _Track:
    """Wrists take a carried pose (in the walking body's frame), then the body walks `spec_fn(t0)` and stands."""
    tr = _start(rest_pos, rest_quat, rng)
    pos, quat = _carried_pose(rng, rest_pos, rest_quat)
    tr.add(_move_time(rng, tr, pos, quat, 0.8, 1.2), pos, quat, _hands(tr.hand[-1], {s: _u(rng, 0.0, 0.7) for s in (LEFT, RIGHT)}))
    spec = spec_fn(tr.times[-1] - tr.times[0])
    tr.add(spec.end_s - (tr.times[-1] - tr.times[0]) + _u(rng, 1.3, 1.8))  # the walk, then the feet settle
    tr.walk = spec
    return tr


def program_walk(rng, rest_pos, rest_quat) -> _Track:
    """Walk forward 1.5-4 m at 0.4-1.0 m/s, straight or along a curve (up to 0.4 rad per metre either way)."""
    speed = _u(rng, 0.4, 1.0)
    ramp = _u(rng, 0.8, 1.3)
    cruise = min(max(_u(rng, 1.5, 4.0) / speed - ramp, 0.3), 3.0)
    curvature = _u(rng, -0.4, 0.4) if rng.uniform() < 0.6 else 0.0
    return _walking_track(rng, rest_pos, rest_quat, lambda t0: WalkSpec(t0, ramp, cruise, speed, 0.0, curvature))


def program_side_walk(rng, rest_pos, rest_quat) -> _Track:
    """Side-step (left or right) or back up 1.1-1.6 m at 0.2-0.35 m/s, facing kept."""
    direction = float(rng.choice([math.pi / 2, -math.pi / 2, math.pi]))
    speed = _u(rng, 0.2, 0.35)
    ramp = _u(rng, 0.8, 1.2)
    cruise = max(_u(rng, 1.1, 1.6) / speed - ramp, 0.2)  # up to 7 s: the clip may pass 8 s and be sped up a little
    return _walking_track(rng, rest_pos, rest_quat, lambda t0: WalkSpec(t0, ramp, cruise, speed, direction))


def program_long_walk(rng, rest_pos, rest_quat) -> _Track:
    """Walk forward 10 s at 0.9-1.1 m/s (plus the ramps: ~11-12 m), straight or along an arc (up to 0.25 rad per
    metre either way: a circle of 4 m or more), starting and ending at rest."""
    speed = _u(rng, 0.9, 1.1)
    ramp = _u(rng, 0.9, 1.2)
    curvature = _u(rng, -0.25, 0.25) if rng.uniform() < 0.6 else 0.0
    return _walking_track(rng, rest_pos, rest_quat, lambda t0: WalkSpec(t0, ramp, 10.0, speed, 0.0, curvature))


def program_fast_walk(rng, rest_pos, rest_quat) -> _Track:
    """Walk forward 2-4 s at 1.1-1.35 m/s (a brisk human walk; the planners step at up to ~1.4 m/s,
    `wbm.motion.walking.WalkConfig.period_min_s`), straight or along an arc of up to 0.15 rad per metre."""
    speed = _u(rng, 1.1, 1.35)
    ramp = _u(rng, 1.0, 1.4)
    cruise = _u(rng, 2.0, 4.0)
    curvature = _u(rng, -0.15, 0.15) if rng.uniform() < 0.5 else 0.0
    return _walking_track(rng, rest_pos, rest_quat, lambda t0: WalkSpec(t0, ramp, cruise, speed, 0.0, curvature))


def program_pivot(rng, rest_pos, rest_quat) -> _Track:
    """Turn on the spot by 90-180 deg either way in 2.5-4 s."""
    angle = math.radians(_u(rng, 90, 180)) * float(rng.choice([-1.0, 1.0]))
    span = _u(rng, 2.5, 4.0)
    return _walking_track(rng, rest_pos, rest_quat, lambda t0: WalkSpec(t0, 0.5 * span, 0.0, 0.0, turn_rad=angle))


# ---------------------------------------------------------------------------
# Fast-limb programs (issue 29): the speeds of human motion. The programs above move a wrist at most 0.7 m/s on
# average (`MAX_MEAN_SPEED_M_S`), so no joint of the shipped library passes 8.8 rad/s; real human clips retargeted
# to the G1 peak at 10-27 rad/s at their fastest joints. These move the wrists like a person swinging, punching,
# dancing: moves of 0.2-0.5 s between poses (min-jerk, so every keyframe is a stop, as at a swing's ends) at a
# pace each clip draws (`_Pace`: mean wrist speed and turn); the IK keeps its URDF joint velocity limits (arms
# 37 rad/s, wrist pitch/yaw 22), the feet planted (or on their footsteps) and the COM over the support polygon as
# a hard constraint; a clip is kept only within the acceptance thresholds and only if its arms' torques (inverse
# dynamics) are within the actuators' limits, so a pace the G1 cannot make is re-drawn rather than shipped.

FAST_PROGRAMS = ("arm_swing", "punch", "fast_reach", "dance", "squat_pump", "step_reach")
FAST_MEAN_SPEED_RANGE_M_S = (2.0, 4.5)
"""Each fast clip draws its pace: moves last at least distance / a mean wrist speed drawn here (min-jerk peak
1.875 x: 3.8-8.4 m/s; a person's arm swing peaks at 3-6 m/s, a punch higher) ..."""
FAST_MEAN_TURN_RANGE_RAD_S = (8.0, 18.0)
"""... and at least angle / a mean turn drawn here (peak 15-34 rad/s: a forearm's roll, light to turn). A pace the
arms cannot make (the IK lags past the acceptance, or a joint needs more than its torque,
`SynthConfig.max_arm_effort`) is re-drawn. (At 1.5-3.5 m/s and 6-14 rad/s, 12 of 96 clips had a joint at
10 rad/s and the draws were seldom refused: the pace, not the arms, was the limit.)"""
FAST_MIN_MOVE_S = 0.2
"""Shortest move: 6 frames at 30 fps, so the IK (one solve per frame) still sees the min-jerk profile."""
_ARM_COLUMNS = [i for i, j in enumerate(UPPER_BODY_JOINTS) if not j.startswith("waist_")]
FAST_SPAN_S = 7.0
"""Fast programs stop adding moves past this, so `make_program` never speeds them up to fit `MAX_DURATION`."""


def _fast_pace(rng, speed=FAST_MEAN_SPEED_RANGE_M_S, turn=FAST_MEAN_TURN_RANGE_RAD_S) -> _Pace:
    """A fast clip's pace, drawn in the ranges above."""
    return _Pace(_u(rng, *speed), _u(rng, *turn), FAST_MIN_MOVE_S)


def _fast_to(rng, tr: _Track, pace: _Pace, poses: dict[int, tuple[np.ndarray, np.ndarray]], lo: float, hi: float,
             hold=(0.0, 0.15), hand=None) -> None:
    """A fast move of the wrists in `poses` ({side: (pos, quat)}; the others hold), then a short hold."""
    pos, quat = tr.pos[-1].copy(), tr.quat[-1].copy()
    for k, (p, q) in poses.items():
        pos[k], quat[k] = p, q
    tr.add(pace.move_time(rng, tr, pos, quat, lo, hi), pos, quat, hand)
    if hold[1] > 0:
        tr.add(_u(rng, *hold))


def _fast_return(rng, tr: _Track, rest_pos, rest_quat) -> None:
    tr.add(_move_time(rng, tr, rest_pos, rest_quat, 0.5, 0.8), rest_pos, rest_quat, _relaxed_hand())
    tr.add(_u(rng, 0.2, 0.4))


def _time_left(tr: _Track, reserve_s: float = 1.0) -> bool:
    """Room for another move before `FAST_SPAN_S`, `reserve_s` kept for the way back to rest."""
    return tr.times[-1] - tr.times[0] < FAST_SPAN_S - reserve_s


def program_arm_swing(rng, rest_pos, rest_quat) -> _Track:
    """Arms swung fast between a forward-up and a back-down pose, 3-8 half swings of 0.25-0.45 s; both arms in
    phase, in anti-phase (as in running) or one arm alone."""
    tr, pace = _start(rest_pos, rest_quat, rng), _fast_pace(rng)
    mode = rng.choice(["one", "same", "opposite"], p=[0.3, 0.3, 0.4])
    sides = [int(rng.integers(0, 2))] if mode == "one" else [LEFT, RIGHT]
    front = (_u(rng, -10, 35), _u(rng, 10, 75), _u(rng, 0.75, 0.95))
    back = (_u(rng, 100, 150), _u(rng, -70, -30), _u(rng, 0.75, 0.95))
    half = _u(rng, 0.2, 0.35)
    rolls = {s: (_u(rng, -90, 90), _u(rng, -90, 90)) for s in sides}  # the forearms turn as they swing
    for k in range(int(rng.integers(3, 9))):
        poses = {}
        for i, s in enumerate(sides):
            forward = (k % 2 == 0) != (mode == "opposite" and i == 1)
            az, el, frac = front if forward else back
            d = _arm_dir(s, az, el)
            poses[s] = (_shoulder(s) + frac * ARM_REACH_M * d, _palm_about(d, s, rolls[s][0 if forward else 1]))
        _fast_to(rng, tr, pace, poses, half * 0.9, half * 1.1, hold=(0.0, 0.05))
        if not _time_left(tr):
            break
    _fast_return(rng, tr, rest_pos, rest_quat)
    return tr


def program_punch(rng, rest_pos, rest_quat) -> _Track:
    """A guard (fists by the chin), then 2-6 punches of 0.2-0.35 s out to 85-100 % of reach in front (straight,
    a hook across, or an uppercut), each pulled back to the guard; fists closed."""
    tr, pace = _start(rest_pos, rest_quat, rng), _fast_pace(rng)
    fist = hand_pose(_u(rng, 0.8, 1.0))
    guard = {}
    for s in (LEFT, RIGHT):
        sign = 1.0 if s == LEFT else -1.0
        p = np.array([_u(rng, 0.18, 0.26), sign * _u(rng, 0.08, 0.16), _u(rng, 1.1, 1.25)])
        guard[s] = (p, _palm_about([0.2, -sign * 0.3, 1.0], s, _u(rng, -30, 30)))
    _fast_to(rng, tr, pace, guard, 0.6, 0.9, hold=(0.2, 0.4), hand=fist)
    side = int(rng.integers(0, 2))
    for _ in range(int(rng.integers(2, 7))):
        side = 1 - side if rng.uniform() < 0.7 else side
        sign = 1.0 if side == LEFT else -1.0
        kind = rng.choice(["straight", "hook", "uppercut"], p=[0.5, 0.25, 0.25])
        if kind == "straight":
            d = _arm_dir(side, _u(rng, -15, 10), _u(rng, -10, 15))
        elif kind == "hook":
            d = _arm_dir(side, _u(rng, -45, -25), _u(rng, -5, 15))
        else:
            d = _arm_dir(side, _u(rng, -10, 10), _u(rng, 30, 55))
        target = _shoulder(side) + _u(rng, 0.85, 1.0) * ARM_REACH_M * d
        _fast_to(rng, tr, pace, {side: (target, _palm_about(d, side, _u(rng, -150, -80) * sign))}, 0.2, 0.28, hold=(0.0, 0.1))
        _fast_to(rng, tr, pace, {side: guard[side]}, 0.2, 0.32, hold=(0.05, 0.25))
        if not _time_left(tr):
            break
    _fast_return(rng, tr, rest_pos, rest_quat)
    return tr


def program_fast_reach(rng, rest_pos, rest_quat) -> _Track:
    """2-5 quick reaches of 0.25-0.5 s anywhere in the arm's workspace (in front, out, up, across, low), palms
    turned on the way, each held 0.1-0.3 s; one hand, or both to their own targets."""
    tr, pace = _start(rest_pos, rest_quat, rng), _fast_pace(rng)
    sides = _sides(rng, 0.4)
    for _ in range(int(rng.integers(2, 6))):
        poses = {s: _arm_pose(rng, s, _u(rng, -40, 130), _u(rng, -60, 75), _u(rng, 0.7, 0.97), (-180.0, 180.0)) for s in sides}
        _fast_to(rng, tr, pace, poses, 0.2, 0.35, hold=(0.1, 0.3), hand=_hands(tr.hand[-1], {s: _u(rng, 0.0, 0.9) for s in sides}))
        if not _time_left(tr):
            break
    _fast_return(rng, tr, rest_pos, rest_quat)
    return tr


def _dance_pose(rng, name: str, flip: bool) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Both wrists' poses of one figure of the dance vocabulary (`flip` mirrors the asymmetric ones)."""
    first, second = (RIGHT, LEFT) if flip else (LEFT, RIGHT)
    if name == "up":  # arms up in a V
        return {s: _arm_pose(rng, s, _u(rng, 20, 70), _u(rng, 55, 80), _u(rng, 0.85, 0.97), (-60.0, 60.0)) for s in (LEFT, RIGHT)}
    if name == "out":  # arms out to the sides
        return {s: _arm_pose(rng, s, _u(rng, 80, 100), _u(rng, -10, 20), _u(rng, 0.85, 0.97), (-90.0, 90.0)) for s in (LEFT, RIGHT)}
    if name == "diagonal":  # one arm up, the other down
        return {first: _arm_pose(rng, first, _u(rng, 30, 80), _u(rng, 50, 75), 0.95, (-60.0, 60.0)),
                second: _arm_pose(rng, second, _u(rng, 30, 80), _u(rng, -65, -40), 0.95, (-60.0, 60.0))}
    if name == "cross":  # one arm across the body at chest height: the waist turns
        sign = 1.0 if first == LEFT else -1.0
        p = np.array([_u(rng, 0.25, 0.38), -sign * _u(rng, 0.1, 0.3), _u(rng, 0.85, 1.2)])
        return {first: (p, _palm_about(p - _shoulder(first), first, _u(rng, -90, 90))),
                second: _arm_pose(rng, second, _u(rng, 90, 130), _u(rng, -40, 0), 0.9, (-90.0, 90.0))}
    if name == "clap":  # hands together overhead or in front
        high = rng.uniform() < 0.5
        # within reach of both shoulders (z 1.05, 0.14 m out, `ARM_REACH_M` 0.37)
        c0 = np.array([_u(rng, 0.08, 0.16), 0.0, _u(rng, 1.28, 1.36)]) if high else np.array([_u(rng, 0.24, 0.3), 0.0, _u(rng, 0.95, 1.1)])
        out = {}
        for s in (LEFT, RIGHT):
            sign = 1.0 if s == LEFT else -1.0
            fingers = [0.0, 0.0, 1.0] if high else [1.0, 0.0, 0.3]
            out[s] = (c0 + np.array([0.0, sign * 0.06, 0.0]), g1_wrist_quat(fingers, [0.0, -sign, 0.0], s))
        return out
    raise ValueError(f"unknown dance figure {name!r}")


def _twisted(tr: _Track, rng) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The last wrist poses with both palms rolled 120-180 deg about the fingers (a forearm twist: the wrist roll
    joints, light to move, turn fastest)."""
    out = {}
    for s in (LEFT, RIGHT):
        roll = Rotation.from_rotvec([math.radians(_u(rng, 120, 180)) * float(rng.choice([-1.0, 1.0])), 0.0, 0.0])
        out[s] = (tr.pos[-1][s].copy(), _to_wxyz(_from_wxyz(tr.quat[-1][s]) * roll))
    return out


DANCE_FIGURES = ("up", "out", "diagonal", "cross", "clap", "twist")


def program_dance(rng, rest_pos, rest_quat) -> _Track:
    """A phrase of 6-14 figures on the beat of a 90-140 bpm tune (a figure per beat or per half beat, the move
    taking 45-85 % of it): arms up, out, diagonal, across the body (the waist turns), a clap, a forearm twist;
    asymmetric figures mirrored at random. (Hands to the knees at this pace failed the IK too often: `squat_pump`
    has the squats.)"""
    # Figure after figure of whole-arm moves at a swing's pace needs more than the arms' torques (measured: 1.2-2.0 x
    # the limits on 8 of 8 draws) or than the IK can follow: a dance keeps to a slower pace and lets a stretched
    # move eat into its beat.
    tr, pace = _start(rest_pos, rest_quat, rng), _fast_pace(rng, (1.0, 1.8), (8.0, 16.0))
    beat = 60.0 / _u(rng, 90, 140)
    names = list(DANCE_FIGURES)
    prev = None
    for _ in range(int(rng.integers(6, 15))):
        name = str(rng.choice([n for n in names if n != prev]))
        prev = name
        step = beat * (0.5 if rng.uniform() < 0.25 else 1.0)
        move = step * _u(rng, 0.45, 0.85)
        t0 = tr.times[-1]
        poses = _twisted(tr, rng) if name == "twist" else _dance_pose(rng, name, rng.uniform() < 0.5)
        _fast_to(rng, tr, pace, poses, move, move, hold=(0.0, 0.0), hand=hand_pose(_u(rng, 0.0, 0.6)))
        rest = step - (tr.times[-1] - t0)
        if rest > 1e-3:
            tr.add(rest)  # the rest of the beat (a stretched move leaves less)
        if not _time_left(tr):
            break
    _fast_return(rng, tr, rest_pos, rest_quat)
    return tr


def program_squat_pump(rng, rest_pos, rest_quat) -> _Track:
    """2-4 quick squats with reaching (0.35-0.6 s down to hands 0.2-0.5 m above the floor, in front or out to one
    side as in a lunge, 0.3-0.55 s back up, sometimes to an overhead reach)."""
    tr, pace = _start(rest_pos, rest_quat, rng), _fast_pace(rng)
    for _ in range(int(rng.integers(2, 5))):
        sides = _sides(rng, 0.6)
        lunge = len(sides) == 1 and rng.uniform() < 0.5
        poses = {}
        for s in sides:
            sign = 1.0 if s == LEFT else -1.0
            if lunge:  # low and far out to the side
                az = math.radians(_u(rng, 30, 80))
                r = _u(rng, 0.45, 0.6)
                p = np.array([r * math.cos(az), sign * r * math.sin(az), _u(rng, 0.25, 0.5)])
            else:
                p = np.array([_u(rng, 0.28, 0.45), sign * _u(rng, 0.1, 0.3), _u(rng, 0.2, 0.45)])
            poses[s] = (p, _palm_about(p - _shoulder(s), s, _u(rng, -90, 90)))
        _fast_to(rng, tr, pace, poses, 0.3, 0.5, hold=(0.05, 0.25), hand=_hands(tr.hand[-1], {s: _u(rng, 0.0, 0.8) for s in sides}))
        if rng.uniform() < 0.4:
            up = {s: _arm_pose(rng, s, _u(rng, 0, 60), _u(rng, 55, 80), _u(rng, 0.85, 0.97), (-60.0, 60.0)) for s in (LEFT, RIGHT)}
        else:
            up = {s: (rest_pos[s], rest_quat[s]) for s in (LEFT, RIGHT)}
        _fast_to(rng, tr, pace, up, 0.25, 0.45, hold=(0.05, 0.3))
        if not _time_left(tr, 1.5):
            break
    _fast_return(rng, tr, rest_pos, rest_quat)
    return tr


def program_step_reach(rng, rest_pos, rest_quat) -> _Track:
    """2-4 steps (forward, back, to the side or turning up to 45 deg) while the wrists make 2-4 quick reaches of
    0.3-0.6 s in the walking body's frame (a person stepping to grab something)."""
    tr, pace = _start(rest_pos, rest_quat, rng), _fast_pace(rng)
    feet, _ = stepping.stand_feet()
    timing = stepping.StepTiming(
        shift_s=_u(rng, 0.45, 0.65), swing_s=_u(rng, 0.45, 0.6), settle_s=_u(rng, 0.45, 0.7), clearance_m=_u(rng, 0.03, 0.06)
    )
    num_steps = int(rng.choice([2, 4]))
    heading = math.radians(rng.choice([0.0, 180.0, 90.0, -90.0, 30.0, -30.0]) + _u(rng, -10, 10))
    length = _u(rng, 0.1, 0.25)
    distance = length if num_steps == 2 else 1.5 * length
    yaw = math.radians(_u(rng, -45, 45)) if rng.uniform() < 0.4 else 0.0
    goal = stepping.feet_centre(feet) + np.array([distance * math.cos(heading), distance * math.sin(heading), yaw])
    lead = LEFT if math.sin(heading) > 0.1 or yaw > 0 else RIGHT if math.sin(heading) < -0.1 or yaw < 0 else int(rng.integers(0, 2))
    gait = "shuffle" if abs(math.sin(heading)) > 0.5 or abs(yaw) > 0 else "walk"
    targets = stepping.step_targets(feet, goal, num_steps, lead, gait)
    steps = stepping.schedule_footsteps(targets, feet, tr.times[-1], timing)
    end = stepping.steps_end_time(steps, timing)
    sides = _sides(rng, 0.3)
    while tr.times[-1] < end - 0.4:
        poses = {s: _arm_pose(rng, s, _u(rng, -30, 110), _u(rng, -45, 60), _u(rng, 0.75, 0.97), (-150.0, 150.0)) for s in sides}
        _fast_to(rng, tr, pace, poses, 0.25, 0.45, hold=(0.1, 0.4), hand=_hands(tr.hand[-1], {s: _u(rng, 0.0, 0.8) for s in sides}))
    if tr.times[-1] < end:
        tr.add(end - tr.times[-1])
    _fast_return(rng, tr, rest_pos, rest_quat)
    tr.steps = (tuple(steps), timing)
    return tr


PROGRAM_FUNCS: dict[str, Callable[..., _Track]] = {
    "reach": program_reach,
    "lift": program_lift,
    "carry": program_carry,
    "squat_reach": program_squat_reach,
    "torso_turn": program_torso_turn,
    "wave": program_wave,
    "handover": program_handover,
    "table_lift": program_table_lift,
    "table_pick_place": program_table_pick_place,
    "table_pour": program_table_pour,
    "table_handover": program_table_handover,
    "table_lid": program_table_lid,
    **{name: globals()[f"program_{name}"] for name in COVERAGE_PROGRAMS + WALKING_PROGRAMS + FAST_PROGRAMS},
}
ALL_PROGRAMS = PROGRAMS + TABLE_PROGRAMS + COVERAGE_PROGRAMS + WALKING_PROGRAMS + FAST_PROGRAMS


@dataclasses.dataclass(frozen=True, eq=False)
class WristProgram:
    """Rendered targets of one program (robot frame).

    Attributes:
        program: one of `ALL_PROGRAMS`.
        fps: frame rate.
        target_pos: (T, 2, 3) left/right `*_wrist_yaw_link` positions.
        target_quat: (T, 2, 4) their orientations, wxyz.
        hand_joint_pos: (T, 14) Dex3 joint references.
        foot_pos, foot_quat: (T, 2, 3), (T, 2, 4) `*_ankle_roll_link` targets of the stepping
            programs (`step`, `turn`), else None (the feet stay at the standing keyframe's).
        com_xy: (T, 2) COM ground-projection targets that go with them, else None.
        footsteps: the stepping programs' `stepping.Footstep`s (empty otherwise).
    """

    program: str
    fps: float
    target_pos: np.ndarray
    target_quat: np.ndarray
    hand_joint_pos: np.ndarray
    foot_pos: np.ndarray | None = None
    foot_quat: np.ndarray | None = None
    com_xy: np.ndarray | None = None
    footsteps: tuple = ()


@functools.lru_cache(maxsize=1)
def _stand_com_xy() -> np.ndarray:
    return com_positions(standing_motion(1))[0, :2].copy()


def make_program(program: str, rng: np.random.Generator, fps: float = SYNTH_FPS) -> WristProgram:
    """Draw one randomized program and render it at `fps` (durations within 2-8 s, `DURATION_LIMITS_S` for the long
    walks)."""
    if program not in PROGRAM_FUNCS:
        raise ValueError(f"unknown program {program!r}; expected one of {ALL_PROGRAMS}")
    rest_pos, rest_quat = stand_target_poses(c.WRIST_BODIES)
    tr = PROGRAM_FUNCS[program](rng, rest_pos, rest_quat)
    span = tr.times[-1] - tr.times[0]
    # Scale time into [MIN_DURATION, MAX_DURATION]: slower stays smooth, faster only mildly.
    lo, hi = DURATION_LIMITS_S.get(program, (MIN_DURATION, MAX_DURATION))
    scale = min(max(span, lo), hi) / span
    tr.times = [t * scale for t in tr.times]
    pos, quat, hand = tr.render(fps)
    if tr.walk is not None:
        return _walking_program(program, fps, pos, quat, hand, tr.walk.scaled(scale))
    if tr.steps is None:
        return WristProgram(program, float(fps), pos, quat, hand)

    steps, timing = tr.steps
    t0 = tr.times[0]
    steps = tuple(dataclasses.replace(s, t_lift=(s.t_lift - t0) * scale, t_land=(s.t_land - t0) * scale) for s in steps)
    timing = dataclasses.replace(timing, shift_s=timing.shift_s * scale, swing_s=timing.swing_s * scale, settle_s=timing.settle_s * scale)
    feet, ankle_z = stepping.stand_feet()
    foot = stepping.render_footsteps(steps, feet, ankle_z, _stand_com_xy(), len(pos), fps, timing)
    # Carry the wrists with the body frame: x -> R(yaw_t - yaw_0) (x - c_0) + c_t (horizontal).
    b0 = foot.body[0]
    rot = Rotation.from_euler("z", (foot.body[:, 2] - b0[2])[:, None])  # (T,)
    offset = np.concatenate([foot.body[:, :2], np.zeros((len(pos), 1))], axis=-1)  # (T, 3)
    origin = np.array([b0[0], b0[1], 0.0])
    for k in range(2):
        pos[:, k] = rot.apply(pos[:, k] - origin) + offset
        quat[:, k] = _to_wxyz(rot * _from_wxyz(quat[:, k]))
    return WristProgram(program, float(fps), pos, quat, hand, foot.foot_pos, foot.foot_quat, foot.com_xy, steps)


def _carry(pos: np.ndarray, quat: np.ndarray, body: np.ndarray) -> None:
    """Wrists `pos (T, 2, 3)`, `quat (T, 2, 4)` (in place) carried with the body frame `body (T, 3)`:
    x -> R(yaw_t - yaw_0) (x - c_0) + c_t (horizontal)."""
    b0 = body[0]
    rot = Rotation.from_euler("z", (body[:, 2] - b0[2])[:, None])  # (T,)
    offset = np.concatenate([body[:, :2], np.zeros((len(pos), 1))], axis=-1)  # (T, 3)
    origin = np.array([b0[0], b0[1], 0.0])
    for k in range(2):
        pos[:, k] = rot.apply(pos[:, k] - origin) + offset
        quat[:, k] = _to_wxyz(rot * _from_wxyz(quat[:, k]))


def _walking_program(program: str, fps: float, pos: np.ndarray, quat: np.ndarray, hand: np.ndarray,
                     spec: WalkSpec) -> WristProgram:
    """A walking program's targets: the path's footsteps and pendulum COM (`wbm.motion.walking`), the wrists
    (body frame) carried along the path."""
    feet, ankle_z = stepping.stand_feet()
    cfg = walking.walk_config()
    t = np.arange(len(pos)) / fps
    path = spec.render(t) + stepping.feet_centre(feet)
    steps = walking.plan_walk_footsteps(path, fps, feet, cfg)
    foot = walking.render_walk(steps, feet, ankle_z, _stand_com_xy(), walking.standing_com_height(), len(pos), fps, cfg)
    # The wrists travel with the designed path (a person's torso), at rest until it starts, not with the
    # pendulum's COM (which sways, and moves a little from the first frame on: its preview of the first step).
    _carry(pos, quat, path)
    return WristProgram(program, float(fps), pos, quat, hand, foot.foot_pos, foot.foot_quat, foot.com_xy, tuple(steps))


# ---------------------------------------------------------------------------
# Library generation


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """Settings of `generate_library` (build with `synth_config()`)."""

    num_clips: int = 280
    """Clips 0 .. num_clips - 1 cycle over `programs`."""
    seed: int = 0
    fps: float = SYNTH_FPS
    programs: tuple[str, ...] = PROGRAMS
    num_table_clips: int = 140
    """Clips num_clips .. num_clips + num_table_clips - 1 (numbered on) cycle over `table_programs`."""
    table_programs: tuple[str, ...] = TABLE_PROGRAMS
    num_coverage_clips: int = 180
    """Clips num_clips + num_table_clips .. (+ num_coverage_clips - 1), numbered on, cycle over
    `coverage_programs` (18 of each: 8 MB, against 20 MB for the 420 clips before them)."""
    coverage_programs: tuple[str, ...] = COVERAGE_PROGRAMS
    num_locomotion_clips: int = 0
    """Clips after the coverage ones, numbered on, cycling over `locomotion_programs` (walks: issue 32). 0 by
    default, so the shipped 600-clip library is what this config makes; `wbm data motions --num-locomotion-clips N`
    adds them (~8 s each to solve on the 2-core CPU)."""
    locomotion_programs: tuple[str, ...] = LOCOMOTION_PROGRAMS
    num_fast_clips: int = 0
    """Clips after the locomotion ones, numbered on, cycling over `fast_programs` (arm swings, punches, fast
    reaches, dance phrases, squat pumps, stepping while reaching: issue 29). 0 by default, as the locomotion block."""
    fast_programs: tuple[str, ...] = FAST_PROGRAMS
    num_cruise_clips: int = 0
    """Clips after the fast-limb ones, numbered on, cycling over `cruise_programs`: walks held at speed or for long
    (`fast_walk` 1.1-1.35 m/s, `long_walk` 10 s at ~1 m/s; issue 29). 0 by default, as the blocks before it."""
    cruise_programs: tuple[str, ...] = CRUISE_PROGRAMS
    fast_fps: float = 60.0
    """Frame rate of the fast-limb clips: a 0.2 s move is 12 frames, so the IK (one solve a frame) follows its
    profile and a 5-frame average does not flatten its peak (measured on 12 clips: 7 with a joint at >= 10 rad/s
    at 60 fps, 2 at 30 fps)."""
    accept_pos_m: float = 0.01
    """Keep a clip only if every frame's wrist position error is below this (m)."""
    accept_rot_rad: float = math.radians(5.0)
    """... and every frame's wrist orientation error below this (rad)."""
    max_arm_effort: float = 1.0
    """Fast-limb clips only: keep a clip only if no arm joint needs more than this fraction of its actuator limit
    (`wbm.motion.kinematics.upper_body_effort`: inverse dynamics of the solved clip), so a move too quick for the
    G1's arms (25 N m at the shoulders and elbows, 5 N m at the wrists' pitch and yaw) is re-drawn. The waist is
    measured (`waist_effort_max` in the index) but not gated: its demand comes from the IK's posture as much as
    from the timing (the IK bends at the waist where a person bends at the hips: the slow shipped
    `0003_squat_reach` already needs 0.90 of the waist pitch's 35 N m, and a fast squat 1.7-2.6)."""
    max_attempts: int = 12
    """Re-draws of one clip's program before giving up ..."""
    max_fast_attempts: int = 36
    """... and of a fast-limb program's (a draw is 1-2 s; the measured acceptance of `dance` is 1 in 3-6 draws) or
    a `HARD_TO_ACCEPT_WALKS` one's."""
    held_out_fraction: float = 0.1


def synth_config(**overrides) -> SynthConfig:
    return dataclasses.replace(SynthConfig(), **overrides)


_WORKER_IK: dict[str, object] = {}


def _worker_ik(walking: bool = False):
    """The IK of this process. Hard COM: a clip is kept only if balance holds on every frame without softening;
    a walk's COM is the pendulum's, outside the stance foot in single support, so walking programs use the soft
    COM-in-support constraint at the planners' walking weight (`wbm.motion.walking.walking_ik`) and track the
    pendulum's COM (`com_xy`)."""
    key = "walk" if walking else "stand"
    if key not in _WORKER_IK:
        from wbm.motion.ik import WholeBodyIK, ik_config

        from wbm.motion.walking import walk_config

        cfg = ik_config(on_unreachable="report", com_constraint="hard")
        if walking:
            cfg = dataclasses.replace(cfg, com_constraint="soft", com_soft_weight=walk_config().ik_com_soft_weight)
        _WORKER_IK[key] = WholeBodyIK(cfg)
    return _WORKER_IK[key]


def num_library_clips(cfg: SynthConfig) -> int:
    """Clips in the library of `cfg`: the six blocks together."""
    return (
        cfg.num_clips + cfg.num_table_clips + cfg.num_coverage_clips + cfg.num_locomotion_clips + cfg.num_fast_clips
        + cfg.num_cruise_clips
    )


def clip_program(index: int, cfg: SynthConfig) -> str:
    """Program of clip `index`: `programs` cycle over the first `num_clips` clips, then
    `table_programs` over the next `num_table_clips`, then `coverage_programs` over the next
    `num_coverage_clips`, `locomotion_programs` over `num_locomotion_clips`, `fast_programs` over
    `num_fast_clips`, `cruise_programs` over `num_cruise_clips` (appending a block never renames a clip)."""
    if not 0 <= index < num_library_clips(cfg):
        raise IndexError(
            f"clip {index} is outside the library's {cfg.num_clips} + {cfg.num_table_clips} + {cfg.num_coverage_clips} + "
            f"{cfg.num_locomotion_clips} + {cfg.num_fast_clips} + {cfg.num_cruise_clips} clips"
        )
    if index < cfg.num_clips:
        return cfg.programs[index % len(cfg.programs)]
    index -= cfg.num_clips
    if index < cfg.num_table_clips:
        return cfg.table_programs[index % len(cfg.table_programs)]
    index -= cfg.num_table_clips
    if index < cfg.num_coverage_clips:
        return cfg.coverage_programs[index % len(cfg.coverage_programs)]
    index -= cfg.num_coverage_clips
    if index < cfg.num_locomotion_clips:
        return cfg.locomotion_programs[index % len(cfg.locomotion_programs)]
    index -= cfg.num_locomotion_clips
    if index < cfg.num_fast_clips:
        return cfg.fast_programs[index % len(cfg.fast_programs)]
    return cfg.cruise_programs[(index - cfg.num_fast_clips) % len(cfg.cruise_programs)]


def generate_clip(index: int, cfg: SynthConfig) -> tuple[Motion, dict]:
    """Clip `index` of the library (program `clip_program(index, cfg)`), re-drawn until
    the IK meets the acceptance thresholds. Returns the motion and its index entry."""
    program = clip_program(index, cfg)
    walks = program in WALKING_PROGRAMS
    ik = _worker_ik(walks)
    fast = program in FAST_PROGRAMS
    fps = cfg.fast_fps if fast else cfg.fps
    attempts = cfg.max_fast_attempts if fast or program in HARD_TO_ACCEPT_WALKS else cfg.max_attempts
    for attempt in range(attempts):
        rng = np.random.default_rng([cfg.seed, index, attempt])
        prog = make_program(program, rng, fps)
        res = ik.plan(
            prog.target_pos,
            prog.target_quat,
            fps,
            hand_joint_pos=prog.hand_joint_pos,
            foot_pos=prog.foot_pos,
            foot_quat=prog.foot_quat,
            com_xy=prog.com_xy,
        )
        rep = res.report
        if rep.qp_failed.any() or (rep.com_soft.any() and not walks) or rep.pos_err.max() > cfg.accept_pos_m or rep.rot_err.max() > cfg.accept_rot_rad:
            continue
        effort = upper_body_effort(res.motion) if fast else None
        if effort is not None and effort[:, _ARM_COLUMNS].max() > cfg.max_arm_effort:
            continue
        name = f"{index:04d}_{program}"
        meta = {
            "name": name,
            "program": program,
            "source": "wbm.motion.synth",
            "seed": [cfg.seed, index, attempt],
            "license": "generated (same license as wbm)",
            "ik_config": res.motion.meta["ik_config"],
        }
        if prog.footsteps:  # the feet's trajectory is in the motion (root + joints); the plan behind it here
            meta["footsteps"] = [s.to_json() for s in prog.footsteps]
        motion = dataclasses.replace(res.motion, meta=meta)
        entry = {
            "name": name,
            "file": f"{name}.npz",
            "program": program,
            "attempt": attempt,
            "num_frames": motion.num_frames,
            "duration_s": round(motion.duration, 4),
            "wrist_pos_err_max_m": float(rep.pos_err.max()),
            "wrist_rot_err_max_rad": float(rep.rot_err.max()),
            "com_margin_min_m": float(rep.com_margin.min()),
        }
        if prog.footsteps:
            entry["num_footsteps"] = len(prog.footsteps)
        if effort is not None:  # fast: its own rate; fractions of the actuator limits (the waist's measured, not gated)
            entry["fps"] = fps
            entry["arm_effort_max"] = round(float(effort[:, _ARM_COLUMNS].max()), 4)
            entry["waist_effort_max"] = round(float(np.delete(effort, _ARM_COLUMNS, axis=1).max()), 4)
        return motion, entry
    raise RuntimeError(
        f"synthetic clip {index} ({program}): no draw out of {attempts} met the IK acceptance "
        f"(< {100 * cfg.accept_pos_m:.1f} cm, < {math.degrees(cfg.accept_rot_rad):.0f} deg); widen the thresholds or fix the program"
    )


def _generate_and_save(args: tuple[int, SynthConfig, str]) -> dict:
    index, cfg, out_dir = args
    motion, entry = generate_clip(index, cfg)
    save_motion(pathlib.Path(out_dir) / entry["file"], motion)
    return entry


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _children_start_ignoring_sigint():
    """Processes spawned inside start with Ctrl-C ignored: an ignored SIGINT survives exec, and Python then installs
    no KeyboardInterrupt handler. A spawned worker imports this module (seconds on a loaded machine) before its
    initializer runs; a Ctrl-C in that window printed a traceback beside the command's one line (seen once in the
    suite, 2026-12-25). The parent ignores Ctrl-C only while it starts them (milliseconds); off the main thread,
    where no handler can be set, nothing changes."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def generate_library(
    out_dir: str | os.PathLike,
    cfg: SynthConfig | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    first_clip: int = 0,
) -> dict:
    """Generate the `num_library_clips(cfg)` clips into `out_dir` (one
    `motion.npz` each) and write `out_dir/index.json`. Returns the index (also with timing).

    `first_clip > 0` generates only clips `first_clip ..` (numbered, seeded and named as in the whole library):
    the blocks appended after a library that lives in another folder, e.g. the walking and fast-limb blocks
    after the shipped 600 clips of data/motions (train on both folders: `wbm train tracker --motions A B`).
    `workers > 1` spreads clips over processes (spawned: placo and JAX are not fork-safe).
    """
    cfg = cfg or synth_config()
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # Until index.json is written the folder carries the INCOMPLETE_MARKER, which
    # `load_motion_library` refuses: an interrupted run cannot pass for a whole library.

    atomic_write_text(out / INCOMPLETE_MARKER, "wbm data motions is writing this library; index.json comes last\n")
    (out / "index.json").unlink(missing_ok=True)
    start = time.perf_counter()
    if not 0 <= first_clip < num_library_clips(cfg):
        raise ValueError(f"generate_library: first_clip {first_clip} is outside the library's {num_library_clips(cfg)} clips")
    jobs = [(i, cfg, str(out)) for i in range(first_clip, num_library_clips(cfg))]
    entries: list[dict] = []
    if workers <= 1:
        for k, job in enumerate(jobs):
            entries.append(_generate_and_save(job))
            if progress:
                progress(k + 1, len(jobs))
    else:
        import concurrent.futures
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        # Ctrl-C reaches the whole process group: the workers ignore it and the parent alone
        # stops (one message, no traceback per worker), dropping the clips not yet started.
        # `map` submits every chunk at once, which spawns every worker inside the guard; the initializer covers what
        # the guard cannot: a call off the main thread (the guard does nothing there) or a worker started later.
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_sigint)
        try:
            with _children_start_ignoring_sigint():
                results = pool.map(_generate_and_save, jobs, chunksize=4)
            for k, entry in enumerate(results):
                entries.append(entry)
                if progress:
                    progress(k + 1, len(jobs))
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    for e in entries:
        e["held_out"] = is_held_out(e["name"], cfg.held_out_fraction)
    elapsed = time.perf_counter() - start
    index = {
        "format": LIBRARY_FORMAT,
        "version": LIBRARY_VERSION,
        "generator": "wbm.motion.synth",
        "config": dataclasses.asdict(cfg),
        "first_clip": first_clip,
        "fps": cfg.fps,
        "num_clips": len(entries),
        "num_frames": int(sum(e["num_frames"] for e in entries)),
        "generation_seconds": round(elapsed, 1),
        "workers": workers,
        "clips": entries,
    }
    index = json.loads(json.dumps(index))  # exactly what the file holds (tuples -> lists)
    _write_json_atomic(out / "index.json", index)
    (out / INCOMPLETE_MARKER).unlink()
    return index


def _write_json_atomic(path: pathlib.Path, obj: dict) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1) + "\n")
