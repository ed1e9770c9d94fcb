"""Retarget human hands to robot hands with placo: differential IK as a QP per frame.

Per frame and hand (paper appendix D): soft tasks on the robot wrist pose
(position and orientation) and on the robot fingertip positions, hard joint
position limits intersected with the velocity limits (`|q - q_prev| <=
v_max / fps`, set as per-frame joint bounds so every QP iteration respects
them), a weak posture task toward the previous frame's joints (the open hand
at the first frame) for the joints the tips leave free, warm-started from the
previous frame; up to 200 QP iterations, stopping
when the total task residual changes by less than 1e-6.

Robots (`ROBOTS`):
* **sharpa** — a Sharpa Wave hand per side (22 joints): wrist + 5 fingertips,
  human finger f -> robot finger f.
* **dex3** — the G1's Dex3 hand per side (7 joints), a hand-only model cut from
  the G1 URDF at `<side>_wrist_yaw_link`: wrist + 3 fingertips with the
  mapping thumb -> thumb, index -> index, mean(middle, ring, pinky) -> middle.
  Why: Dex3's two fingers are 5.7 cm apart, about the human index-to-ring
  span (4 cm) rather than index-to-middle (2 cm), and its "middle" finger
  sits on the ulnar side, where it opposes the thumb together with the
  index; averaging the three ulnar fingers keeps the centroid of that side
  of the grasp (and its opposition to the thumb) rather than following one
  finger that may be lifted.

Wrist alignment. Both the human wrist frame (`wbm.demo.format.Demo`) and each
robot's base frame are related through a *canonical hand frame*: x from the
wrist toward the fingers, z out of the back of the hand. For the human wrist
this is its own frame. For a robot it is measured from its forward kinematics
at the open pose: x = wrist -> centroid of the non-thumb fingertips, palm normal =
the direction the index tip moves when the index MCP flexes (z = -palm
normal, orthogonalized). The robot wrist target is then
`R_w_robot = R_w_human A^T` with `A` the canonical frame expressed in the
robot base frame (Sharpa: x_c = +z_r, z_c = -x_r; Dex3 right: x_c = +x_r,
z_c = -y_r).

Palm thickness. A robot palm thicker than the human's would sink into what
the human palm touches, so the robot wrist target moves out of the back of the
hand by the difference of the palm half thicknesses (robot collision model
vs `HUMAN_PALM_HALF_THICKNESS`); fingertip targets stay on the human tips.

Hand-size scale. Targets are scaled about the human palm centre (midway
between the wrist and the middle MCP), so palm contacts stay put:
`p_target = c + s (p_human - c)` for the wrist and fingertips, with `s` the
ratio of the robot's wrist-to-fingertip-centroid distance (open hand) to the
human's (the human's measured at the demo's first frame).

Contact placement (`contact_placement`, opt-in; meant for Dex3). A hand with fewer,
larger fingers than the human's cannot put its fingertips where the human's
five are: Dex3's mapped tips land at the far end of the human's contact patch
(box_lift: their centroid 4 cm ahead of the human contact centroid, at the
face's front edge, the thumb tip 2.5 cm under the top edge), and that grasp
pitches and slides out (docs/results.md, "Why the grasp does not hold"). So
while a hand touches a part (the demo's contacts of that hand, all parts), the
hand's targets (wrist and tips) move rigidly so that the centroid of the
robot's fingertip targets lands on the human's contact centroid, moved along
the surface toward the part's centre by up to the patch's RMS radius
(`_toward_part_centre`), the tips pressed `CONTACT_PRESS` along the mean
contact normal: the thumb opposes the two fingers about the middle of the
contact region, over the part's centre of mass on a face larger than the hand.
The shift is the per-frame one, held from the nearest contact frame outside
contact and faded in and out over `CONTACT_RAMP_FRAMES`. Measured on two
demos (docs/results.md, "A tripod on the human's contact region"): on
box_lift (two hands on faces larger than the hand) the scripted residual on
the frozen tracker then lifts the box and completes 8 of 8 noisy episodes
(none did before); on mug_pick_place (one hand wrapped around a cylinder) it
does not help: the hand knocks the mug, as with the human-tip placement. So it
is opt-in, and the shipped box_lift ref uses it.

Wrap placement (part of `contact_placement`, for robots with a `WrapGrasp`). A
hand whose contacts face several ways (`hand_contact_kinds`: the mean contact
normal shorter than `WRAP_NORMAL_MAX`) wraps the part instead: the tripod on
the contact centroid puts Dex3's thumb beside the palm (it leaves the palm at a
right angle), with nothing across the part from the fingers. So while it
touches, the wrist moves so that the part's axis lies in the hand's wrap pocket
(`wrap_placement`: against the palm face, the thumb behind the part, the
fingers curled around its front), coming in along the palm normal from
`WRAP_APPROACH_CLEARANCE` out, the fingertip targets at the wrap posture and
the joints the tips leave free held (`wrap_joint_holds`). box_lift's hands
press faces and keep the tripod. Measured on mug_pick_place (docs/results.md,
"The second demo"): the plan's grasp then touches the mug with the palm, the
thumb at its back and both fingers at its front; the scripted residual on the
frozen tracker still does not lift it (the wrists wander 5-8 cm).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from robots.g1_dex3 import constants as gc, placo_model
from robots.g1_dex3.constants import HAND_JOINTS
from robots.sharpa import constants as sc
from wbm.demo import robot_hands
from wbm.demo.format import FINGERTIPS, Demo
from wbm.demo.robot_hands import SIDES
from wbm.errors import WbmError
from wbm.fileio import atomic_savez, read_npz_of_format
from wbm.math import matrix_to_quat, quat_mul, quat_rotate, quat_to_matrix

FORMAT = "wbm.hand_ref"
VERSION = 1
MAX_ITERATIONS = 200  # facts: appendix D
RESIDUAL_TOL = 1e-6  # facts: appendix D

# Task weights of the soft QP. The wrist dominates so that the robot wrist
# follows the human wrist (the Sharpa wrists and the G1 planner consume it);
# fingertips then take the residual freedom; the posture term only breaks ties.
WRIST_POSITION_WEIGHT = 10.0
WRIST_ORIENTATION_WEIGHT = 1.0
FINGERTIP_WEIGHT = 1.0
HUMAN_PALM_HALF_THICKNESS = 0.016  # m, keypoint plane to palm skin (wbm.demo.hand_model; MANO hands are alike)
PENETRATION_MARGIN = 0.01  # m of capsule penetration tolerated before the wrist is pushed out
PENETRATION_PASSES = 4  # re-solves per frame at most
PENETRATION_RELAX = 0.9  # the push decays per frame once the hand is free
POSTURE_WEIGHT = 1e-3  # toward the previous frame's joints: redundant joints stay put (no jumps)
# m: tips targeted this far into the part along the human's mean contact normal. 0: the tip sites on the surface
# (their geoms 6-9 mm into it); the scripted residual's squeeze presses. Measured at 0 (box_lift lifted on the
# tracker); the ideal run fails at 0, 0.01 and 0.02 alike (docs/results.md, "A tripod on the human's contact region").
CONTACT_PRESS = 0.0
CONTACT_RAMP_FRAMES = 10  # the contact shift fades in and out over this many frames
CONTACT_TOWARD_CENTRE = True  # the tripod centred over the part's centre within the patch (`_toward_part_centre`)
# A hand whose mean contact normal (median over its contact frames) is shorter than this wraps a part (its
# contacts face several ways); longer, it presses a face. Measured on the shipped demos: box_lift's hands 1.00
# (flat on the faces), mug_pick_place's right hand 0.77 (palm and fingers around a cylinder), bowl_handover's
# 0.63 (both hands).
WRAP_NORMAL_MAX = 0.9
WRAP_APPROACH_FRAMES = 15  # the wrap placement blends in (and out) over this many frames before (after) the contact ramp
# m: before the contact the wrap placement holds the hand this far out along its palm normal, closing over the
# contact ramp, so that the hand comes in sideways with the thumb behind the part rather than over it. The
# shipped mug plan's hand came down from above past the mug (5 cm off it) and the tracker's 6-7 cm lag put the
# index onto it: it spun the mug past 40 deg at frame 26.
WRAP_APPROACH_CLEARANCE = 0.06


class HandRefError(WbmError, ValueError):
    """A hand reference file is malformed (names the file, the field and the expectation)."""


@dataclasses.dataclass(frozen=True)
class RobotHands:
    """What the retargeter needs to know about one robot's hands.

    Attributes:
      name: "sharpa" or "dex3".
      joint_names: per side, the finger joints in the robot's action order.
      base_frame: per side, the placo frame of the hand base (the wrist).
      tip_frames: per side, the F robot fingertip frames.
      human_sources: F tuples of MANO keypoint indices averaged into each robot tip target.
      flex_joint: per side, the index MCP joint used to find the palm normal (flexed
        toward the side of its range that has room from the open pose).
      palm_half_thickness: distance (m) from the base frame's palm plane to the palm
        collision surface, measured on the robot's collision model.
      wrap: how the hand wraps a part (`WrapGrasp`), or None (wrap contacts then get the tripod placement).
    """

    name: str
    joint_names: dict[str, tuple[str, ...]]
    base_frame: dict[str, str]
    tip_frames: dict[str, tuple[str, ...]]
    human_sources: tuple[tuple[int, ...], ...]
    flex_joint: dict[str, str]
    palm_half_thickness: float
    wrap: "WrapGrasp | None" = None


@dataclasses.dataclass(frozen=True)
class WrapGrasp:
    """Where a part sits in a hand that wraps it (contact placement of a wrap hand), in the hand's base frame.

    The part's axis goes through the pocket `corner + r * diagonal` (r: the part's radius about the base z axis,
    from the human's contacts): touching the palm face and the thumb's inner side, the fingers in front of it.

    Attributes:
      corner: per side, `(3,)` m: where the palm face meets the thumb's inner side (r = 0).
      diagonal: per side, `(3,)`: the pocket moves by this per metre of part radius (away from the palm face and
        from the thumb).
      palm_normal: per side, `(3,)` unit: out of the palm face (the approach comes in along it).
      posture: per side, the joints (`joint_names` order) that hold the part: fingertip targets are the tips there.
      held: names (without the side prefix) of joints that the fingertip targets do not determine, driven to their
        posture value at their velocity limit while the placement applies.
    """

    corner: dict[str, tuple[float, float, float]]
    diagonal: dict[str, tuple[float, float, float]]
    palm_normal: dict[str, tuple[float, float, float]]
    posture: dict[str, tuple[float, ...]]
    held: tuple[str, ...] = ()


def sharpa_hands() -> RobotHands:
    return RobotHands(
        name="sharpa",
        joint_names={s: sc.JOINT_NAMES[s] for s in SIDES},
        base_frame={s: sc.WRIST_SITES[s] for s in SIDES},
        tip_frames={s: sc.FINGERTIP_SITES[s] for s in SIDES},
        human_sources=tuple((t,) for t in FINGERTIPS),
        flex_joint={s: f"{s}_index_MCP_FE" for s in SIDES},
        # robots.sharpa palm capsules: axis 3 mm above the palm plane, radius 21 mm
        palm_half_thickness=0.024,
    )


def dex3_hands() -> RobotHands:
    return RobotHands(
        name="dex3",
        joint_names={"left": gc.HAND_JOINTS_LEFT, "right": gc.HAND_JOINTS_RIGHT},
        base_frame={s: f"{s}_wrist_yaw_link" for s in SIDES},
        tip_frames={"left": gc.FINGERTIP_SITES_LEFT, "right": gc.FINGERTIP_SITES_RIGHT},
        # thumb -> thumb, index -> index, mean(middle, ring, pinky) -> middle
        human_sources=((FINGERTIPS[0],), (FINGERTIPS[1],), (FINGERTIPS[2], FINGERTIPS[3], FINGERTIPS[4])),
        flex_joint={s: f"{s}_hand_index_0_joint" for s in SIDES},
        # robots.g1_dex3 palm box: centre 3 mm behind the palm plane, half thickness 20 mm
        palm_half_thickness=0.017,
        wrap=dex3_wrap(),
    )


def dex3_wrap() -> WrapGrasp:
    """The Dex3 wrap: the part against the palm face with the straight thumb behind it and the two fingers curled
    around its front (the thumb leaves the palm at a right angle, so it cannot oppose the fingers across the palm:
    in the mug's shipped ref it touched the mug beside the palm, 72 deg from the fingertips, and held the palm
    2.4 cm off). Measured on the collision model (`robots.g1_dex3`, base = `*_wrist_yaw_link`): the palm box's
    face at y = +-0.017 m (right / left), the thumb_1 capsule (r 12 mm) at x = 0.064 m, so its inner side at
    x = 0.076 m; the fingers' bases at x = 0.119 m. Posture: thumb straight but for 0.15 rad at its tip joint toward
    the part, fingers flexed 0.6 rad (curl toward +y right, -y left). thumb_0 rolls the thumb about its own axis
    and moves the tip of a near-straight thumb by millimetres, so the tip task leaves it where it was (-1 rad in the
    mug's ref, where the thumb's closing then sweeps its tip down the mug and drags the mug down: -5.9 N at the
    thumb against +4.6 N at the fingers, traced in MuJoCo C); it is held at 0."""
    return WrapGrasp(
        corner={"left": (0.076, -0.017, 0.0), "right": (0.076, 0.017, 0.0)},
        diagonal={"left": (1.0, -1.0, 0.0), "right": (1.0, 1.0, 0.0)},
        palm_normal={"left": (0.0, -1.0, 0.0), "right": (0.0, 1.0, 0.0)},
        # thumb_0, thumb_1, thumb_2, middle_0, middle_1, index_0, index_1 (constants.HAND_JOINTS_LEFT order)
        posture={"left": (0.0, 0.0, 0.15, -0.6, -0.6, -0.6, -0.6), "right": (0.0, 0.0, -0.15, 0.6, 0.6, 0.6, 0.6)},
        held=("hand_thumb_0_joint",),
    )


ROBOTS = {"sharpa": sharpa_hands, "dex3": dex3_hands}


def _dex3_hand_urdf(side: str) -> str:
    """The Dex3 hand of `side` alone: the G1 URDF (with its fingertip sites) cut at the wrist yaw link."""
    root = ET.fromstring(placo_model.placo_urdf_text())
    base = f"{side}_wrist_yaw_link"
    by_parent: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)
    keep_links, keep_joints, stack = {base}, [], [base]
    while stack:
        for j in by_parent.get(stack.pop(), []):
            child = j.find("child").get("link")
            keep_links.add(child)
            keep_joints.append(j)
            stack.append(child)
    hand = ET.Element("robot", name=f"dex3_{side}")
    for link in root.findall("link"):
        if link.get("name") in keep_links:
            hand.append(link)
    for j in keep_joints:
        hand.append(j)
    return ET.tostring(hand, encoding="unicode")


@functools.lru_cache(maxsize=8)
def load_hand_model(robot: str, side: str):
    """A placo `RobotWrapper` of one robot hand with a floating base at its wrist.

    Cached: building the URDF and loading it costs about a second; every user
    (`retarget_demo`, `measure_hand`) sets the state it needs and restores the
    joint limits it changes.
    """
    import placo

    if robot == "sharpa":
        from robots.sharpa.urdf import placo_robot

        return placo_robot(side)
    if robot == "dex3":
        directory = pathlib.Path(tempfile.mkdtemp(prefix="dex3_hand_"))
        path = directory / f"dex3_{side}.urdf"
        path.write_text(_dex3_hand_urdf(side))
        return placo.RobotWrapper(str(path), placo.Flags.ignore_collisions)
    raise ValueError(f"unknown robot '{robot}', expected one of {sorted(ROBOTS)}")


def _frame_pos(model, frame: str) -> np.ndarray:
    return np.asarray(model.get_T_world_frame(frame))[:3, 3].copy()


@dataclasses.dataclass(frozen=True)
class HandGeometry:
    """Measured at the open pose with the base at the origin.

    Attributes:
      canon_in_base: `(3, 3)` canonical hand frame axes (columns) in the robot base frame.
      reach: wrist -> fingertip-centroid distance (m).
      tips_base: `(F, 3)` fingertips in the base frame.
      lower, upper, vmax: `(J,)` joint position limits (rad) and velocity limits (rad/s).
      wrap_tips_base: `(F, 3)` fingertips in the base frame at the wrap posture (`RobotHands.wrap`), or None.
    """

    canon_in_base: np.ndarray
    reach: float
    tips_base: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    vmax: np.ndarray
    wrap_tips_base: np.ndarray | None = None


def measure_hand(model, hands: RobotHands, side: str) -> HandGeometry:
    joints = hands.joint_names[side]
    lower = np.array([model.model.lowerPositionLimit[model.get_joint_offset(j)] for j in joints])
    upper = np.array([model.model.upperPositionLimit[model.get_joint_offset(j)] for j in joints])
    vmax = np.array([model.model.velocityLimit[model.get_joint_v_offset(j)] for j in joints])
    q0 = np.clip(0.0, lower, upper)
    for j, v in zip(joints, q0):
        model.set_joint(j, float(v))
    model.set_T_world_fbase(np.eye(4))
    model.update_kinematics()
    base = np.asarray(model.get_T_world_frame(hands.base_frame[side]))
    inv = np.linalg.inv(base)
    tips = np.stack([(inv @ np.r_[_frame_pos(model, f), 1.0])[:3] for f in hands.tip_frames[side]])
    index_tip = hands.tip_frames[side][1]
    p0 = (inv @ np.r_[_frame_pos(model, index_tip), 1.0])[:3]
    j = hands.flex_joint[side]
    k = joints.index(j)
    # Flex toward the side of the range that has room (mirrored hands flip the sign).
    sign = 1.0 if upper[k] - q0[k] >= q0[k] - lower[k] else -1.0
    model.set_joint(j, float(q0[k] + 0.3 * sign))
    model.update_kinematics()
    p1 = (inv @ np.r_[_frame_pos(model, index_tip), 1.0])[:3]
    model.set_joint(j, float(q0[k]))
    model.update_kinematics()
    reach = float(np.linalg.norm(tips.mean(axis=0)))
    x = tips[1:].mean(axis=0)  # the fingers without the thumb give the hand's long axis
    x /= np.linalg.norm(x)
    palm = p1 - p0
    z = -(palm - np.dot(palm, x) * x)
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    wrap_tips = None
    if hands.wrap is not None:
        for jn, v in zip(joints, hands.wrap.posture[side]):
            model.set_joint(jn, float(v))
        model.update_kinematics()
        wrap_tips = np.stack([(inv @ np.r_[_frame_pos(model, f), 1.0])[:3] for f in hands.tip_frames[side]])
        for jn, v in zip(joints, q0):
            model.set_joint(jn, float(v))
        model.update_kinematics()
    return HandGeometry(np.stack([x, y, z], axis=1), reach, tips, lower, upper, vmax, wrap_tips)


def human_reach(demo: Demo, hands: RobotHands, side: int, frame: int = 0) -> float:
    """Human wrist -> mapped-fingertip-centroid distance (m) at `frame`."""
    kp = demo.keypoints[frame, side].astype(np.float64)
    targets = np.stack([kp[list(src)].mean(axis=0) for src in hands.human_sources])
    return float(np.linalg.norm(targets.mean(axis=0) - kp[0]))


@dataclasses.dataclass(frozen=True)
class HandRef:
    """Robot hand references retargeted from a demo (T frames, 2 hands, J joints, F tips).

    Attributes:
      robot: "sharpa" or "dex3".
      fps: frame rate (the demo's).
      joint_names: `(2, J)` names, left hand then right.
      wrist_pos: `(T, 2, 3)` robot hand base position, world.
      wrist_quat: `(T, 2, 4)` robot hand base orientation, world, wxyz.
      joint_pos: `(T, 2, J)` finger joint angles (rad).
      fingertip_pos: `(T, 2, F, 3)` robot fingertips reached, world.
      fingertip_target: `(T, 2, F, 3)` scaled human fingertip targets, world.
      wrist_target_pos: `(T, 2, 3)`, wrist_target_quat: `(T, 2, 4)` wrist targets.
      iterations: `(T, 2)` QP iterations used per frame (all passes).
      wrist_push: `(T, 2, 3)` displacement added to the wrist target to keep the
        robot hand out of the objects (world, m; zero without `avoid_penetration`).
      scale: hand-size scale applied to the human targets.
      canon_in_base: `(2, 3, 3)` the canonical hand frame in each robot base frame.
      demo: the demo file it came from.
    """

    robot: str
    fps: float
    joint_names: tuple[tuple[str, ...], tuple[str, ...]]
    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    joint_pos: np.ndarray
    fingertip_pos: np.ndarray
    fingertip_target: np.ndarray
    wrist_target_pos: np.ndarray
    wrist_target_quat: np.ndarray
    iterations: np.ndarray
    wrist_push: np.ndarray
    scale: float
    canon_in_base: np.ndarray
    demo: str = ""

    @property
    def fingertip_error(self) -> np.ndarray:
        """`(T, 2, F)` distance from each robot fingertip to its target (m)."""
        return np.linalg.norm(self.fingertip_pos - self.fingertip_target, axis=-1)

    @property
    def wrist_error(self) -> np.ndarray:
        """`(T, 2)` wrist position error (m) against the target including `wrist_push`."""
        return np.linalg.norm(self.wrist_pos - self.wrist_target_pos - self.wrist_push, axis=-1)


def retarget_targets(demo: Demo, hands: RobotHands, geoms: list[HandGeometry], scale: float, contact_placement: bool = False):
    """Scaled, aligned targets: wrist `(T, 2, 3)`, `(T, 2, 4)` and fingertips `(T, 2, F, 3)`, world; with
    `contact_placement`, moved onto the human's contact region while a hand touches a part (module docstring)."""
    kp = demo.keypoints.astype(np.float64)  # (T, 2, 21, 3)
    wrist_h = kp[:, :, 0]
    centre = 0.5 * (kp[:, :, 0] + kp[:, :, 9])  # palm centre: wrist .. middle MCP
    tips_h = np.stack([kp[:, :, list(src)].mean(axis=2) for src in hands.human_sources], axis=2)  # (T, 2, F, 3)
    wrist_t = centre + scale * (wrist_h - centre)
    tips_t = centre[:, :, None] + scale * (tips_h - centre[:, :, None])
    quat_t = np.zeros(demo.wrist_quat.shape)
    back = hands.palm_half_thickness - HUMAN_PALM_HALF_THICKNESS
    for h in range(2):
        a = matrix_to_quat(geoms[h].canon_in_base.T)  # A^T: R_w_robot = R_w_human A^T
        q_h = demo.wrist_quat[:, h].astype(np.float64)
        quat_t[:, h] = np.asarray(quat_mul(q_h, np.asarray(a)[None]))
        dorsal_w = np.asarray(quat_rotate(q_h, np.array([0.0, 0.0, 1.0])))  # (T, 3) human z = back of the hand
        wrist_t[:, h] += back * dorsal_w
    if contact_placement:
        shift, press = contact_shift(demo, tips_t)
        wrist_t = wrist_t + shift
        tips_t = tips_t + shift[:, :, None] + press[:, :, None]
        if hands.wrap is not None:
            for h, kind in enumerate(hand_contact_kinds(demo)):
                if kind == "wrap":  # replaces the tripod shift of this hand
                    wrist_t[:, h], tips_t[:, h] = wrap_placement(demo, hands, geoms[h], h, wrist_t[:, h] - shift[:, h], quat_t[:, h], tips_t[:, h] - shift[:, h, None] - press[:, h, None])
    return wrist_t, quat_t, tips_t


def hand_contact_kinds(demo: Demo) -> tuple[str | None, str | None]:
    """Per hand (left, right): None (it never touches a part), "face" (its contacts press one face: the mean contact
    normal, median over its contact frames, at least `WRAP_NORMAL_MAX` long) or "wrap" (they face several ways)."""
    mask = np.asarray(demo.contact_mask, bool)  # (T, 2, K, C)
    rot = np.asarray(quat_to_matrix(np.asarray(demo.object_quat, np.float64)))  # (T, K, 3, 3) part -> world
    nrm_w = np.einsum("tkij,thkcj->thkci", rot, np.asarray(demo.contact_normal, np.float64))
    kinds: list[str | None] = []
    for h in range(mask.shape[1]):
        frames = np.flatnonzero(mask[:, h].any(axis=(1, 2)))
        if frames.size == 0:
            kinds.append(None)
            continue
        mean_n = np.stack([nrm_w[t, h][mask[t, h]].mean(axis=0) for t in frames])  # (n, 3)
        kinds.append("face" if np.median(np.linalg.norm(mean_n, axis=-1)) >= WRAP_NORMAL_MAX else "wrap")
    return kinds[0], kinds[1]


def wrap_placement(demo: Demo, hands: RobotHands, geom: HandGeometry, h: int, wrist_t, quat_t, tips_t) -> tuple[np.ndarray, np.ndarray]:
    """Contact placement of a hand whose contacts wrap a part (`hand_contact_kinds`): `(T, 3)` wrist and `(T, F, 3)`
    fingertip targets (world) from the hand's unplaced ones `wrist_t (T, 3)`, `tips_t (T, F, 3)` and its wrist
    orientation targets `quat_t (T, 4)`.

    While the hand touches a part, the wrist moves so that the part's axis goes through the hand's wrap pocket
    (`RobotHands.wrap`: against the palm face, the thumb behind the part, the fingers in front), at the height (along
    the base z axis, across the fingers) of the human's contact centroid, and the fingertip targets are the tips at
    the wrap posture. The part's radius is the human contacts' mean distance from the part's centre across the base z
    axis. Before the contact the hand holds that placement `WRAP_APPROACH_CLEARANCE` out along its palm normal with
    the tips at the open posture, and closes in over `CONTACT_RAMP_FRAMES`; the whole placement blends in from the
    unplaced targets over `WRAP_APPROACH_FRAMES` before that (and out after the release, mirrored). Part-frame
    quantities are those of the nearest contact frame, carried by the part's pose of each frame.
    """
    side, wrap = SIDES[h], hands.wrap
    T = demo.num_frames
    mask = np.asarray(demo.contact_mask, bool)[:, h]  # (T, K, C)
    held = mask.any(axis=(1, 2))  # (T,)
    idx = np.flatnonzero(held)
    if idx.size == 0:
        return wrist_t, tips_t
    rot = np.asarray(quat_to_matrix(np.asarray(demo.object_quat, np.float64)))  # (T, K, 3, 3)
    part_pos = np.asarray(demo.object_pos, np.float64)  # (T, K, 3)
    base_rot = np.asarray(quat_to_matrix(np.asarray(quat_t, np.float64)))  # (T, 3, 3) base -> world
    nearest = idx[np.abs(np.arange(T)[:, None] - idx[None]).argmin(axis=1)]  # (T,) the nearest contact frame
    corner, diagonal = np.asarray(wrap.corner[side]), np.asarray(wrap.diagonal[side])
    normal = np.asarray(wrap.palm_normal[side])
    ramp = np.ones(CONTACT_RAMP_FRAMES) / CONTACT_RAMP_FRAMES
    gate = np.convolve(held.astype(np.float64), ramp, mode="same")  # (T,) the contact ramp: clearance and posture
    near = np.convolve(_wrap_window(held).astype(np.float64), ramp, mode="same")  # (T,) the placement's blend
    wrist_w, tips_w = np.array(wrist_t, np.float64), np.array(tips_t, np.float64)
    for t in np.flatnonzero(near > 0.0):
        n = nearest[t]
        k = int(mask[n].sum(axis=-1).argmax())  # the part most touched
        pts = np.asarray(demo.contact_pos[n, h, k], np.float64)[mask[n, k]]  # (c, 3) part frame
        z_p = rot[n, k].T @ base_rot[n][:, 2]  # the base z axis in the part frame (across the fingers)
        radius = float(np.mean(np.linalg.norm(pts - np.outer(pts @ z_p, z_p), axis=-1)))
        axis_point = part_pos[t, k] + rot[t, k] @ (float(pts.mean(axis=0) @ z_p) * z_p)  # at the contacts' height
        R = base_rot[t]
        placed = axis_point - R @ (corner + radius * diagonal) - WRAP_APPROACH_CLEARANCE * (1.0 - gate[t]) * (R @ normal)
        tips_base = (1.0 - gate[t]) * geom.tips_base + gate[t] * geom.wrap_tips_base  # (F, 3) open -> wrap posture
        wrist_w[t] = (1.0 - near[t]) * wrist_t[t] + near[t] * placed
        tips_w[t] = (1.0 - near[t]) * tips_t[t] + near[t] * (placed + tips_base @ R.T)
    return wrist_w, tips_w


def _toward_part_centre(demo: Demo, pos_w, w, centroid, normal) -> np.ndarray:
    """`(T, 2, 3)` the move of the contact centroid toward the touched part's centre (its origin, the centre of mass
    of the primitive parts), along the contact surface (across the mean normal) and by at most the patch's RMS
    radius, scaled by |mean normal| (1 on a face: centred on the face over the centre of mass; ~0 where the
    contacts wrap around a part, whose centroid is already near its axis). A grip centred on the centre of mass
    holds without a moment (docs/results.md: the shipped grasp, off-centre, pitches the box)."""
    count = w.sum(axis=(3, 4))  # (T, 2, K) contacts per part
    part = count.argmax(axis=-1)  # (T, 2) the part most touched
    centre = np.asarray(demo.object_pos, np.float64)[np.arange(part.shape[0])[:, None], part]  # (T, 2, 3)
    n_len = np.linalg.norm(normal, axis=-1, keepdims=True)
    n_hat = normal / np.maximum(n_len, 1e-9)
    to_centre = centre - centroid
    to_centre = to_centre - np.sum(to_centre * n_hat, -1, keepdims=True) * n_hat  # along the surface
    spread = np.sum(np.sum((pos_w - centroid[:, :, None, None]) ** 2, -1, keepdims=True) * w, axis=(2, 3))
    radius = np.sqrt(spread / np.maximum(w.sum(axis=(2, 3)), 1.0))  # (T, 2, 1) the patch's RMS radius
    dist = np.linalg.norm(to_centre, axis=-1, keepdims=True)
    return n_len * to_centre * np.minimum(1.0, radius / np.maximum(dist, 1e-9))


def contact_shift(demo: Demo, tips_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`(T, 2, 3)` rigid shifts of each hand's targets that put the centroid of `tips_t` `(T, 2, F, 3)` (world) on
    the human's contact centroid, and `(T, 2, 3)` the press of the tips along the mean contact normal (world,
    `CONTACT_PRESS` long), both faded over `CONTACT_RAMP_FRAMES` (module docstring, "Contact placement")."""
    T = demo.num_frames
    mask = np.asarray(demo.contact_mask, bool)  # (T, 2, K, C)
    rot = np.asarray(quat_to_matrix(np.asarray(demo.object_quat, np.float64)))  # (T, K, 3, 3) part -> world
    pos_w = np.einsum("tkij,thkcj->thkci", rot, np.asarray(demo.contact_pos, np.float64)) + np.asarray(demo.object_pos, np.float64)[:, None, :, None]
    nrm_w = np.einsum("tkij,thkcj->thkci", rot, np.asarray(demo.contact_normal, np.float64))
    w = mask[..., None].astype(np.float64)
    count = w.sum(axis=(2, 3))  # (T, 2, 1)
    held = count[..., 0] > 0  # (T, 2)
    centroid = (pos_w * w).sum(axis=(2, 3)) / np.maximum(count, 1.0)
    normal = (nrm_w * w).sum(axis=(2, 3)) / np.maximum(count, 1.0)
    if CONTACT_TOWARD_CENTRE:
        centroid = centroid + _toward_part_centre(demo, pos_w, w, centroid, normal)
    shift = np.where(held[..., None], centroid - tips_t.mean(axis=2), 0.0)  # (T, 2, 3)
    press = CONTACT_PRESS * normal  # |mean normal| < 1 where the contacts wrap around: a weaker press
    for h in range(2):
        idx = np.flatnonzero(held[:, h])
        if idx.size == 0:
            continue
        nearest = idx[np.abs(np.arange(T)[:, None] - idx[None]).argmin(axis=1)]  # (T,) the nearest contact frame
        shift[:, h], press[:, h] = shift[nearest, h], press[nearest, h]
    kernel = np.ones(CONTACT_RAMP_FRAMES) / CONTACT_RAMP_FRAMES
    gate = np.stack([np.convolve(held[:, h].astype(np.float64), kernel, mode="same") for h in range(2)], -1)  # (T, 2)
    return gate[..., None] * shift, gate[..., None] * press


def _wrap_window(held: np.ndarray) -> np.ndarray:
    """`(T,)` bool: the contact frames `held (T,)` widened by `WRAP_APPROACH_FRAMES` on each side (the wrap placement
    weighs half or more there)."""
    return np.convolve(held.astype(np.float64), np.ones(2 * WRAP_APPROACH_FRAMES + 1), mode="same") > 0


def wrap_joint_holds(demo: Demo, hands: RobotHands) -> np.ndarray:
    """`(T, 2, J)` rad: the value each joint is driven to (at its velocity limit) by the wrap placement
    (`WrapGrasp.held`, where the placement weighs half or more: `_wrap_window`), NaN where the joint is free."""
    T, J = demo.num_frames, len(hands.joint_names["left"])
    out = np.full((T, 2, J), np.nan)
    if hands.wrap is None:
        return out
    for h, kind in enumerate(hand_contact_kinds(demo)):
        if kind != "wrap":
            continue
        held = np.asarray(demo.contact_mask, bool)[:, h].any(axis=(1, 2))
        window = _wrap_window(held)
        names = hands.joint_names[SIDES[h]]
        for j, name in enumerate(names):
            if name.split("_", 1)[1] in hands.wrap.held:
                out[window, h, j] = hands.wrap.posture[SIDES[h]][j]
    return out


def retarget_demo(
    demo: Demo,
    robot: str,
    demo_path: str = "",
    frames=None,
    max_iterations: int = MAX_ITERATIONS,
    avoid_penetration: bool = True,
    contact_placement: bool = False,
) -> HandRef:
    """Retarget both hands of `demo` to `robot` ("sharpa" or "dex3").

    `frames` (optional index array) retargets a subset (tests use short clips);
    velocity limits then apply between consecutive selected frames at the
    demo's frame spacing times their index gap.

    With `avoid_penetration`, a frame whose robot hand (its collision capsules,
    `wbm.demo.robot_hands`) sinks more than `PENETRATION_MARGIN` into an object
    part is solved again with the wrist target pushed out along the surface
    normal at the deepest point (up to `PENETRATION_PASSES` times); the push
    carries over to the next frame, decaying by `PENETRATION_RELAX`. Robot
    hands whose shape differs from the human's (Dex3's thumb leaves the palm at
    a right angle) then hold the wrist off the surface instead of through it;
    the fingertip targets are unchanged.

    `contact_placement` moves each hand's targets onto the human's contact region while it touches a part
    (module docstring, "Contact placement"; `wbm data retarget --contact-placement`).
    """
    import mujoco
    import placo

    hands = ROBOTS[robot]()
    T_all = demo.num_frames
    frames = np.arange(T_all) if frames is None else np.asarray(frames, dtype=np.int64)
    models = [load_hand_model(robot, s) for s in SIDES]
    geoms = [measure_hand(models[h], hands, SIDES[h]) for h in range(2)]
    scale = float(np.mean([geoms[h].reach / human_reach(demo, hands, h) for h in range(2)]))
    wrist_t, quat_t, tips_t = retarget_targets(demo, hands, geoms, scale, contact_placement)
    holds = wrap_joint_holds(demo, hands) if contact_placement else np.full((T_all, 2, len(hands.joint_names["left"])), np.nan)
    T = len(frames)
    F = len(hands.human_sources)
    J = len(hands.joint_names["left"])
    hm = robot_hands.hands_model(robot, (hands.joint_names["left"], hands.joint_names["right"])) if avoid_penetration else None
    scratch = mujoco.MjData(hm.model) if avoid_penetration else None
    parts = demo.parts()
    out_q = np.zeros((T, 2, J))
    out_wp = np.zeros((T, 2, 3))
    out_wq = np.zeros((T, 2, 4))
    out_tips = np.zeros((T, 2, F, 3))
    iters = np.zeros((T, 2), dtype=np.int32)
    pushes = np.zeros((T, 2, 3))
    for h, side in enumerate(SIDES):
        model, g = models[h], geoms[h]
        joints = hands.joint_names[side]
        q_open = np.clip(0.0, g.lower, g.upper)
        # Start: the open hand with its canonical frame on the first wrist target.
        model.set_T_world_fbase(_pose_matrix(wrist_t[frames[0], h], quat_t[frames[0], h]) @ np.linalg.inv(_base_in_fbase(model, hands.base_frame[side])))
        for j, v in zip(joints, q_open):
            model.set_joint(j, float(v))
        model.update_kinematics()
        solver = placo.KinematicsSolver(model)
        solver.mask_fbase(False)
        solver.enable_joint_limits(True)
        wrist_task = solver.add_frame_task(hands.base_frame[side], np.eye(4))
        wrist_task.configure(f"{side}_wrist", "soft", 1.0)
        wrist_task.position().configure(f"{side}_wrist_pos", "soft", WRIST_POSITION_WEIGHT)
        wrist_task.orientation().configure(f"{side}_wrist_rot", "soft", WRIST_ORIENTATION_WEIGHT)
        tip_tasks = []
        for f, frame in enumerate(hands.tip_frames[side]):
            task = solver.add_position_task(frame, np.zeros(3))
            task.configure(f"{side}_tip_{f}", "soft", FINGERTIP_WEIGHT)
            tip_tasks.append(task)
        posture = solver.add_joints_task()
        posture.set_joints({j: float(v) for j, v in zip(joints, q_open)})
        posture.configure(f"{side}_posture", "soft", POSTURE_WEIGHT)
        q_prev = None
        push = np.zeros(3)  # wrist displacement that keeps the hand out of the objects (world)
        for i, t in enumerate(frames):
            for f, task in enumerate(tip_tasks):
                task.target_world = tips_t[t, h, f]
            # Joint bounds of this frame: position limits intersected with velocity limits.
            if q_prev is None:
                lo, hi = g.lower, g.upper
            else:
                dt = (t - frames[i - 1]) / demo.fps
                lo = np.maximum(g.lower, q_prev - g.vmax * dt)
                hi = np.minimum(g.upper, q_prev + g.vmax * dt)
            hold = holds[t, h]
            if np.any(~np.isnan(hold)):  # the wrap placement's held joints: toward their value within the bounds
                fixed = ~np.isnan(hold)
                lo, hi = lo.copy(), hi.copy()
                lo[fixed] = np.clip(hold[fixed], lo[fixed], hi[fixed])
                hi[fixed] = lo[fixed] + 1e-6
            for j, a, b in zip(joints, lo, hi):
                model.set_joint_limits(j, float(a), float(b))
            if q_prev is not None:
                posture.set_joints({j: float(v) for j, v in zip(joints, q_prev)})
            push = push * PENETRATION_RELAX
            total = 0
            for _ in range(PENETRATION_PASSES if avoid_penetration else 1):
                wrist_task.T_world_frame = _pose_matrix(wrist_t[t, h] + push, quat_t[t, h])
                total += _solve_frame(solver, model, wrist_task, tip_tasks, max_iterations)
                q = np.clip(np.array([model.get_joint(j) for j in joints]), lo, hi)  # exact bounds
                for j, v in zip(joints, q):
                    model.set_joint(j, float(v))
                model.update_kinematics()
                base = np.asarray(model.get_T_world_frame(hands.base_frame[side]))
                if not avoid_penetration:
                    break
                ends, radii = robot_hands.hand_capsules_at(hm, scratch, h, base[:3, 3], matrix_to_quat(base[:3, :3]), q)
                depth, normal_w = robot_hands.deepest_penetration(ends, radii, parts, demo.object_pos[t], demo.object_quat[t])
                if depth <= PENETRATION_MARGIN:
                    break
                push = push + (depth - 0.5 * PENETRATION_MARGIN) * normal_w
            n = total
            out_q[i, h] = q
            out_wp[i, h] = base[:3, 3]
            out_wq[i, h] = np.asarray(matrix_to_quat(base[:3, :3]))
            out_tips[i, h] = np.stack([_frame_pos(model, fr) for fr in hands.tip_frames[side]])
            iters[i, h] = n
            pushes[i, h] = push
            q_prev = q
        for j, a, b in zip(joints, g.lower, g.upper):  # leave the model as loaded
            model.set_joint_limits(j, float(a), float(b))
    return HandRef(
        robot=robot,
        fps=demo.fps if len(frames) < 2 else demo.fps / float(np.median(np.diff(frames))),
        joint_names=(tuple(hands.joint_names["left"]), tuple(hands.joint_names["right"])),
        wrist_pos=out_wp,
        wrist_quat=out_wq,
        joint_pos=out_q,
        fingertip_pos=out_tips,
        fingertip_target=tips_t[frames],
        wrist_target_pos=wrist_t[frames],
        wrist_target_quat=quat_t[frames],
        iterations=iters,
        wrist_push=pushes,
        scale=scale,
        canon_in_base=np.stack([g.canon_in_base for g in geoms]),
        demo=demo_path,
    )


def _solve_frame(solver, model, wrist_task, tip_tasks, max_iterations: int) -> int:
    """QP iterations until the weighted task residual changes by < `RESIDUAL_TOL`; returns the count."""
    prev_res = np.inf
    n = 0
    for n in range(1, max_iterations + 1):
        solver.solve(True)
        model.update_kinematics()
        res = wrist_task.position().error_norm() ** 2 * WRIST_POSITION_WEIGHT
        res += wrist_task.orientation().error_norm() ** 2 * WRIST_ORIENTATION_WEIGHT
        res += sum(task.error_norm() ** 2 for task in tip_tasks) * FINGERTIP_WEIGHT
        if abs(prev_res - res) < RESIDUAL_TOL:
            break
        prev_res = res
    return n


def _base_in_fbase(model, frame: str) -> np.ndarray:
    """Pose of `frame` in the floating-base frame (identity for both hands, computed to be safe)."""
    T_fb = np.asarray(model.get_T_world_fbase())
    return np.linalg.inv(T_fb) @ np.asarray(model.get_T_world_frame(frame))


def _pose_matrix(pos, quat) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.asarray(quat_to_matrix(np.asarray(quat, dtype=np.float64)))
    m[:3, 3] = pos
    return m


# ---------------------------------------------------------------------------
# Files


def ref_path(demo_path, robot: str) -> pathlib.Path:
    """`<demo>.<robot>_ref.npz` beside `demo_path` (`box_lift.npz` -> `box_lift.sharpa_ref.npz`)."""
    p = pathlib.Path(demo_path)
    return p.with_name(f"{p.stem}.{robot}_ref.npz")


_REF_FIELDS = {
    "wrist_pos": (None, 2, 3),
    "wrist_quat": (None, 2, 4),
    "joint_pos": (None, 2, None),
    "fingertip_pos": (None, 2, None, 3),
    "fingertip_target": (None, 2, None, 3),
    "wrist_target_pos": (None, 2, 3),
    "wrist_target_quat": (None, 2, 4),
    "iterations": (None, 2),
    "wrist_push": (None, 2, 3),
    "canon_in_base": (2, 3, 3),
}


def save_hand_ref(ref: HandRef, path) -> None:
    """Write a hand reference atomically (float32 trajectories; strings and JSON as 0-d arrays)."""
    f32 = lambda x: np.asarray(x, dtype=np.float32)  # noqa: E731
    atomic_savez(
        path,
        {
            "format": np.array(FORMAT),
            "version": np.array(VERSION, dtype=np.int64),
            "robot": np.array(ref.robot),
            "fps": np.array(float(ref.fps)),
            "joint_names": np.array(json.dumps([list(n) for n in ref.joint_names])),
            "wrist_pos": f32(ref.wrist_pos),
            "wrist_quat": f32(ref.wrist_quat),
            "joint_pos": f32(ref.joint_pos),
            "fingertip_pos": f32(ref.fingertip_pos),
            "fingertip_target": f32(ref.fingertip_target),
            "wrist_target_pos": f32(ref.wrist_target_pos),
            "wrist_target_quat": f32(ref.wrist_target_quat),
            "iterations": np.asarray(ref.iterations, dtype=np.int32),
            "wrist_push": f32(ref.wrist_push),
            "scale": np.array(float(ref.scale)),
            "canon_in_base": f32(ref.canon_in_base),
            "demo": np.array(ref.demo),
        },
    )


def load_hand_ref(path) -> HandRef:
    """Read and validate a `<demo>.<robot>_ref.npz`; raises `HandRefError` naming the file and field."""
    where = str(path)
    raw = read_npz_of_format(path, FORMAT, HandRefError)

    def need(k):
        if k not in raw:
            raise HandRefError(f"{where}: field '{k}' is missing")
        return raw[k]

    if str(need("format")) != FORMAT:
        raise HandRefError(f"{where}: field 'format' is '{raw['format']}', expected '{FORMAT}'")
    if int(need("version")) != VERSION:
        raise HandRefError(f"{where}: field 'version' is {int(raw['version'])}, expected {VERSION}")
    robot = str(need("robot"))
    if robot not in ROBOTS:
        raise HandRefError(f"{where}: field 'robot' is '{robot}', expected one of {sorted(ROBOTS)}")
    try:
        names = json.loads(str(need("joint_names")))
    except json.JSONDecodeError as e:
        raise HandRefError(f"{where}: field 'joint_names' is not valid JSON ({e})") from None
    T = need("wrist_pos").shape[0]
    J = len(names[0]) if names else 0
    for k, shape in _REF_FIELDS.items():
        a = need(k)
        full = tuple(T if (s is None and i == 0 and k != "canon_in_base") else s for i, s in enumerate(shape))
        if k == "joint_pos":
            full = (T, 2, J)
        if a.ndim != len(full) or any(s is not None and s != d for s, d in zip(full, a.shape)):
            raise HandRefError(f"{where}: field '{k}' has shape {a.shape}, expected {full}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise HandRefError(f"{where}: field '{k}' has non-finite values")
    for k in ("wrist_quat", "wrist_target_quat"):
        n = np.linalg.norm(raw[k], axis=-1)
        if np.abs(n - 1).max() > 1e-3:
            raise HandRefError(f"{where}: field '{k}' has non-unit quaternions (norm {n.min():.4f}..{n.max():.4f})")
    fps = float(need("fps"))
    if not fps > 0:
        raise HandRefError(f"{where}: field 'fps' is {fps}, expected > 0")
    if raw["fingertip_pos"].shape != raw["fingertip_target"].shape:
        raise HandRefError(f"{where}: field 'fingertip_target' has shape {raw['fingertip_target'].shape}, expected {raw['fingertip_pos'].shape}")
    return HandRef(
        robot=robot,
        fps=fps,
        joint_names=(tuple(names[0]), tuple(names[1])),
        wrist_pos=raw["wrist_pos"],
        wrist_quat=raw["wrist_quat"],
        joint_pos=raw["joint_pos"],
        fingertip_pos=raw["fingertip_pos"],
        fingertip_target=raw["fingertip_target"],
        wrist_target_pos=raw["wrist_target_pos"],
        wrist_target_quat=raw["wrist_target_quat"],
        iterations=raw["iterations"],
        wrist_push=raw["wrist_push"],
        scale=float(need("scale")),
        canon_in_base=raw["canon_in_base"],
        demo=str(need("demo")),
    )


def default_dex3_ref(demo_path: str | pathlib.Path) -> pathlib.Path | None:
    """`<demo>.dex3_ref.npz` beside the demo (what `wbm data retarget --robot dex3` writes), or None."""
    path = ref_path(demo_path, "dex3")
    return path if path.is_file() else None


def load_dex3_hand_reference(path: str | pathlib.Path, num_frames: int):
    """From a `<demo>.dex3_ref.npz` (`wbm data retarget --robot dex3`): the Dex3 joints
    `(T, 14)` in `robots.g1_dex3.constants.HAND_JOINTS` order and the retargeted wrist poses
    (`*_wrist_yaw_link`, world) `((T, 2, 3), (T, 2, 4))`, for the G1 planners.

    Raises:
        HandRefError: another robot's reference, other joints, or a frame count unlike the demo's.
    """
    ref = load_hand_ref(path)
    if ref.robot != "dex3":
        raise HandRefError(f"{path}: robot is '{ref.robot}', expected 'dex3' (the G1's hands)")
    names = tuple(ref.joint_names[0]) + tuple(ref.joint_names[1])
    if sorted(names) != sorted(HAND_JOINTS):
        raise HandRefError(f"{path}: joint_names are {names}, expected the 14 Dex3 joints of constants.HAND_JOINTS")
    num_ref = ref.joint_pos.shape[0]
    if num_ref != num_frames:
        raise HandRefError(f"{path}: joint_pos has {num_ref} frames, expected {num_frames} (the demo's)")
    flat = np.asarray(ref.joint_pos, dtype=np.float64).reshape(num_ref, -1)  # (T, 2 * 7), left then right
    joint_pos = flat[:, [names.index(j) for j in HAND_JOINTS]]
    return joint_pos, (np.asarray(ref.wrist_pos, dtype=np.float64), np.asarray(ref.wrist_quat, dtype=np.float64))
