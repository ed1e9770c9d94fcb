"""Whole-body inverse kinematics of the G1 on placo: wrist targets -> G1 motion.

Per frame, one QP (iterated a few times, warm-started from the previous frame)
over the floating base and the 29 body joints:

* hard: both feet at their poses (fixed standing feet, or given foot targets);
  the centre of mass inside the support polygon of the grounded feet (shrunk by
  `com_margin`; by default a frame whose QP that makes infeasible is solved again
  with it soft and reported, `IKConfig.com_constraint`); joint position limits; joint velocity limits (URDF, over the
  frame's dt); self-collision avoidance between the hands, forearms, torso,
  pelvis and legs (primitive shapes, `IK_COLLISION_PRIMITIVES`, and the pair
  list `ik_collision_pairs()`: the URDF's own meshes collide in 24 parent-child
  pairs at the neutral pose, so all-pairs is not usable).
* soft: the two wrist (or palm) frames at their targets; the torso's z axis
  kept vertical (without it low reaches stoop at the hips; with it they squat,
  see `facts/measurements.md`); a posture regularizer toward the standing
  keyframe (its weight sets the residual wrist error: 0.3 mm at 1e-4); with
  given `com_xy` targets (stepping, `wbm.motion.stepping`), the COM's ground
  projection.

Each QP step is damped (`step_damping_weight`) and each wrist target is
clamped to a few cm / 0.3 rad from the current wrist per iteration: without
both, targets out of reach drive the arms into oscillation at the velocity
limits and the linearization error lets the "hard" feet drift by centimetres.

The Dex3 finger joints are not solved: they are copied from the hand reference
(or the standing keyframe's) and masked out of the QP.

Frames: targets and outputs are in the plan's world frame = the robot frame of
the standing keyframe: pelvis above the origin, facing +x, z-up, floor z = 0.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from typing import Literal, Sequence

import numpy as np

from robots.g1_dex3 import constants as c, model as g1_model
from robots.g1_dex3.placo_model import load_robot, placo_q_from_pose, placo_q_indices, placo_urdf_text
from wbm.errors import WbmError
from wbm.math import matrix_to_quat, quat_angle_between, quat_normalize, quat_sign_continuous, quat_to_matrix
from wbm.motion.format import Motion
from wbm.motion.support import convex_hull_clockwise, foot_sole_points_local, foot_sole_points_w, signed_distance_to_polygon


# ---------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IKConfig:
    """Weights and iteration counts of the whole-body IK (build with `ik_config()`)."""

    target_frames: tuple[str, str] = c.WRIST_BODIES
    """placo frames that track the left/right targets (`*_wrist_yaw_link`, or `*_hand_palm_link`)."""
    position_weight: float = 1.0
    """Soft weight of each wrist position task (error in m)."""
    orientation_weight: float = 0.1
    """Soft weight of each wrist orientation task (error in rad; 0.1 puts 1 cm on par with ~1.8 deg)."""
    posture_weight: float = 1e-4
    """Weight of the regularizer toward the standing keyframe (measured: 0.3 mm wrist error at 1e-4)."""
    torso_upright_weight: float = 1e-3
    """Weight keeping the torso z axis vertical: squat rather than stoop on low reaches.
    1e-2 blocks reaches 0.2 m above the floor (the waist pitch hits its limit); 0 stoops (knees straight)."""
    step_damping_weight: float = 3e-3
    """Weight on each QP step's |dq|^2 (damped least squares; it slows convergence but
    does not bias the solution). Undamped Gauss-Newton steps oscillate near arm
    singularities: 20 cm wrist error after 10 iterations on a low reach without it;
    with 1e-4, arms stretched toward a target 1 m away oscillate at the velocity limit
    and the second-order error tilts the "hard" feet by 2 cm; 3e-3 keeps them within
    0.02 mm there and costs 0.2 mm of tracking on the synthetic programs."""
    max_target_step_m: float = 0.05
    """Per QP iteration, a wrist target is moved at most this far from the wrist (m)."""
    max_target_step_rad: float = 0.3
    """... and turned at most this much (rad)."""
    com_margin: float = 0.02
    """m: the COM stays this far inside the support polygon (hard, see `com_constraint`)."""
    com_constraint: Literal["hard", "soft", "hard_then_soft"] = "hard_then_soft"
    """How the COM-in-support constraint enters the QP: `hard` (a frame whose QP is
    infeasible keeps the previous configuration: the pose freezes), `soft` (a weighted
    task on every frame, `com_soft_weight`), or `hard_then_soft` (hard; a frame whose hard
    QP is infeasible is solved again with it soft, and reported in `IKReport.com_soft`).
    The synthetic library uses `hard` (its clips have the COM inside on every frame)."""
    com_soft_weight: float = 10.0
    """Weight of the soft COM-in-support constraint (violation in m; 10: 1 cm outside costs as
    much as 3.2 cm of wrist error). Measured on a 30 cm side step without a COM shift first
    (tests/motion/test_motion_ik_degrade.py): 1 -> COM out by up to 12 cm; 10 -> 10 cm with
    the wrists no worse than the hard frames' (16 cm); 100 -> 4.7 cm but 72 cm wrist spikes."""
    com_target_weight: float = 10.0
    """Weight of the COM ground-projection task when `plan` is given `com_xy` targets
    (stepping: the COM moves over the stance foot before the swing foot lifts)."""
    iterations: int = 4
    """QP iterations per frame (warm-started from the previous frame)."""
    first_frame_iterations: int = 60
    """QP iterations on the first frame, from the standing keyframe, without velocity limits."""
    velocity_limits: bool = True
    """Enforce the URDF joint velocity limits over each frame's dt."""
    self_collisions: bool = True
    """Avoid collisions between the pairs of `ik_collision_pairs()`."""
    collision_margin: float = 0.01
    """m: minimum distance kept between colliding primitives."""
    collision_trigger: float = 0.04
    """m: pairs closer than this enter the QP as constraints."""
    unreachable_pos_m: float = 0.02
    """A frame whose wrist position error exceeds this is reported unreachable."""
    unreachable_rot_rad: float = math.radians(10.0)
    """A frame whose wrist orientation error exceeds this is reported unreachable."""
    on_unreachable: Literal["report", "warn", "raise"] = "warn"
    """What `WholeBodyIK.plan` does with unreachable frames (they are always in the report)."""


def ik_config(**overrides) -> IKConfig:
    """The default IK config, with any field overridden by keyword."""
    return dataclasses.replace(IKConfig(), **overrides)


class UnreachableTargetError(WbmError, RuntimeError):
    """Raised in `on_unreachable="raise"` mode; `.report` holds the per-frame errors."""

    def __init__(self, message: str, report: "IKReport"):
        super().__init__(message)
        self.report = report


# ---------------------------------------------------------------------------
# Collision model for the IK (primitives; URDF cylinders, since URDF has no capsule)
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IKPrimitive:
    """A collision shape on a left-side (or centre) link; right side mirrored in y."""

    link: str  # without side prefix when sided
    shape: Literal["box", "sphere", "cylinder"]
    size: tuple[float, ...]  # box half extents, (radius,), (radius,)
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # box / sphere centre
    segment: tuple[float, ...] = ()  # cylinder axis end points (x0, y0, z0, x1, y1, z1)
    sided: bool = True


# Sizes fitted to the URDF meshes' extents in each link frame (MuJoCo viewer
# variant); forearm, shin and torso follow robots/g1_dex3/model.py's primitives.
IK_COLLISION_PRIMITIVES: dict[str, IKPrimitive] = {
    "torso": IKPrimitive("torso_link", "box", (0.07, 0.1, 0.14), (0.005, 0.0, 0.15), sided=False),
    "pelvis": IKPrimitive("pelvis", "box", (0.06, 0.068, 0.07), (0.0, 0.0, -0.08), sided=False),
    "thigh": IKPrimitive("hip_yaw_link", "cylinder", (0.05,), segment=(0.0, 0.0, -0.03, -0.06, 0.0, -0.19)),
    "shin": IKPrimitive("knee_link", "cylinder", (0.04,), segment=(0.015, 0.0, -0.02, 0.0, 0.0, -0.25)),
    "forearm": IKPrimitive("elbow_link", "cylinder", (0.03,), segment=(0.02, 0.0019, -0.01, 0.138, 0.0019, -0.01)),
    "wrist": IKPrimitive("wrist_yaw_link", "sphere", (0.033,), (0.01, 0.0, 0.0)),
    "hand": IKPrimitive("hand_palm_link", "box", (0.07, 0.03, 0.045), (0.065, 0.0, 0.0)),
}


def _links(key: str) -> tuple[str, ...]:
    prim = IK_COLLISION_PRIMITIVES[key]
    return (f"left_{prim.link}", f"right_{prim.link}") if prim.sided else (prim.link,)


def ik_collision_pairs() -> tuple[tuple[str, str], ...]:
    """Link pairs checked by the IK: each hand/wrist/forearm against the trunk,
    the legs and the other arm. No pair is in contact at the standing keyframe."""
    pairs: list[tuple[str, str]] = []
    for side, other in (("left", "right"), ("right", "left")):
        arm = [f"{side}_{IK_COLLISION_PRIMITIVES[k].link}" for k in ("hand", "wrist", "forearm")]
        body = list(_links("torso")) + list(_links("pelvis")) + list(_links("thigh")) + list(_links("shin"))
        for a in arm:
            for b in body:
                pairs.append((a, b))
        if side == "left":  # arm-arm pairs once
            for a in arm:
                for k in ("hand", "wrist", "forearm"):
                    pairs.append((a, f"{other}_{IK_COLLISION_PRIMITIVES[k].link}"))
    return tuple(pairs)


def _cylinder_origin(segment: Sequence[float]) -> tuple[np.ndarray, np.ndarray, float]:
    """URDF cylinders run along their origin's z: centre, rpy and length of a segment."""
    p0, p1 = np.asarray(segment[:3], dtype=float), np.asarray(segment[3:], dtype=float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    # Rotation taking e_z to z with URDF rpy (R = Rz(yaw) Ry(pitch) Rx(roll), yaw = 0):
    # Ry(p) Rx(r) e_z = (sin p cos r, -sin r, cos p cos r).
    roll = math.atan2(-z[1], math.hypot(z[0], z[2]))
    pitch = math.atan2(z[0], z[2])
    return 0.5 * (p0 + p1), np.array([roll, pitch, 0.0]), length


def _ik_urdf_text() -> str:
    """placo's G1 URDF (sites, no meshes) with the IK collision primitives added."""
    root = ET.fromstring(placo_urdf_text(with_visuals=False))
    links = {link.get("name"): link for link in root.iter("link")}
    for key, prim in IK_COLLISION_PRIMITIVES.items():
        for side in ("left", "right") if prim.sided else (None,):
            name = f"{side}_{prim.link}" if side else prim.link
            if name not in links:
                raise KeyError(f"IK_COLLISION_PRIMITIVES[{key!r}]: link {name!r} is not in the G1 URDF")
            sign = -1.0 if side == "right" else 1.0
            col = ET.SubElement(links[name], "collision")
            geom_xml = ET.Element("geometry")
            if prim.shape == "cylinder":
                seg = list(prim.segment)
                seg[1] *= sign
                seg[4] *= sign
                centre, rpy, length = _cylinder_origin(seg)
                ET.SubElement(geom_xml, "cylinder", radius=f"{prim.size[0]}", length=f"{length:.6f}")
            else:
                centre = np.array([prim.pos[0], sign * prim.pos[1], prim.pos[2]])
                rpy = np.zeros(3)
                if prim.shape == "box":
                    ET.SubElement(geom_xml, "box", size=" ".join(f"{2 * s:.6f}" for s in prim.size))
                else:
                    ET.SubElement(geom_xml, "sphere", radius=f"{prim.size[0]}")
            ET.SubElement(col, "origin", xyz=" ".join(f"{v:.6f}" for v in centre), rpy=" ".join(f"{v:.6f}" for v in rpy))
            col.append(geom_xml)
    return ET.tostring(root, encoding="unicode")


def load_ik_robot(self_collisions: bool = True):
    """A placo RobotWrapper of the G1 + Dex3 with site frames and (optionally)
    the IK collision primitives and pair list loaded."""
    import placo

    if not self_collisions:
        return load_robot()
    robot = placo.RobotWrapper(str(g1_model.urdf_path().parent), 0, _ik_urdf_text())
    fd, tmp = tempfile.mkstemp(suffix=".json", prefix="wbm_ik_pairs_")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump([list(p) for p in ik_collision_pairs()], f)
        robot.load_collision_pairs(tmp)  # placo reads pairs from a file only
    finally:
        os.unlink(tmp)
    return robot


def add_self_collision_avoidance(solver, margin: float, trigger: float):
    """A hard self-collision constraint on a placo `KinematicsSolver` of `load_ik_robot(True)`'s robot:
    its pairs (`ik_collision_pairs()`) closer than `trigger` (m) enter the QP and are kept `margin` (m) apart."""
    col = solver.add_avoid_self_collisions_constraint()
    col.configure("self_collisions", "hard", 1.0)
    col.self_collisions_margin = margin
    col.self_collisions_trigger = trigger
    return col


class SelfCollisionGate:
    """Leaves out of a solve the self-collision pairs that are not near (exactly what placo would do there).

    placo's self-collision constraint measures every loaded pair on every solve (`RobotWrapper.distances`: a fresh
    pinocchio `GeometryData` and a result object per pair; ~3.8 us a pair: with all 45 a solve took ~250 us, with
    none ~130) and adds rows only for pairs closer than the trigger. The pair list is cut into groups (runs of
    consecutive pairs that share their first primitive: 9 groups of 3 or 6 pairs). Before a solve, `update(q)`
    asks pinocchio which groups have a pair within `trigger` + `slack` (`computeCollisions` with that security
    margin on models and data kept here, stopping at a group's first hit): the groups loaded at the last solve one
    by one, the others together (one test: the same as all 45 pairs before a first hit, 10-20 us), and those only
    one by one when that test finds one. Only the near groups stay in the robot's list, in the list's order, so
    placo adds the same rows in the same order as without the gate (none where nothing is near). On the five shipped
    demos 444 of the hybrid's 1,011 solves (lead-in solved) had a pair near, one or two (a forearm and the torso):
    placo then measures the forearm's 6 pairs instead of all 45. `slack` covers the difference between hpp-fcl's collision test and its
    distance (GJK tolerances, ~1e-6 m).
    """

    def __init__(self, robot, trigger: float, slack: float = 1e-3):
        import pinocchio as pin

        self._pin = pin
        self._model = robot.model
        self._geom = robot.collision_model  # placo's own (a reference: emptying it empties the robot's list)
        self._full = self._geom.copy()  # the full list (the robot's may be cut)
        self._margin = trigger + slack
        self._data = pin.Data(self._model)
        self._pairs = [pin.CollisionPair(p.first, p.second) for p in self._geom.collisionPairs]
        runs: list[list[int]] = []  # pair indices of each group
        for k, pair in enumerate(self._pairs):
            if runs and self._pairs[runs[-1][0]].first == pair.first:
                runs[-1].append(k)
            else:
                runs.append([k])
        self._runs = runs
        self._group_checks = [self._check_of(run) for run in runs]
        self._rest_checks: dict[tuple[int, ...], tuple] = {}  # loaded groups -> the check of all other pairs
        self._loaded: tuple[int, ...] | None = None  # the groups in the robot's list (None: all pairs, as built)

    def _check_of(self, pair_indices) -> tuple:
        """A geometry model holding only these pairs (the list's order) and its data with the margin."""
        geom = self._full.copy()
        geom.removeAllCollisionPairs()
        for k in pair_indices:
            geom.addCollisionPair(self._pairs[k])
        data = self._pin.GeometryData(geom)
        for request in data.collisionRequests:
            request.security_margin = self._margin
        return geom, data

    def _near(self, group: int) -> bool:
        """Whether group `group` has a pair within the margin (the joint placements already in `self._data`)."""
        geom, data = self._group_checks[group]
        self._pin.updateGeometryPlacements(self._model, self._data, geom, data)
        return bool(self._pin.computeCollisions(geom, data, True))

    def update(self, q: np.ndarray) -> bool:
        """Load the groups that may hold a pair within the trigger at placo configuration `q` (True if any)."""
        pin = self._pin
        before = self._loaded or ()
        rest = self._rest_checks.get(before)
        if rest is None:
            rest = self._rest_checks[before] = self._check_of(
                [k for g, run in enumerate(self._runs) if g not in before for k in run])
        # One test over the groups not loaded (the joint placements of `q` land in self._data), then the loaded ones.
        rest_near = bool(pin.computeCollisions(self._model, self._data, rest[0], rest[1], q, True))
        groups = tuple(g for g in range(len(self._runs))
                       if (g in before or rest_near) and self._near(g))
        if groups != self._loaded:
            self._geom.removeAllCollisionPairs()
            for g in groups:
                for k in self._runs[g]:
                    self._geom.addCollisionPair(self._pairs[k])
            self._loaded = groups
        return bool(groups)

    def restore(self) -> None:
        """The full pair list back (after a plan: the robot is left as it was built)."""
        if self._loaded is not None:
            self._geom.removeAllCollisionPairs()
            for pair in self._pairs:
                self._geom.addCollisionPair(pair)
            self._loaded = None


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class IKReport:
    """Per-frame outcome of a planned trajectory.

    Attributes:
        pos_err: (T, 2) wrist position error, m (left, right).
        rot_err: (T, 2) wrist orientation error, rad.
        com_margin: (T,) signed distance of the COM's ground projection to the
            support polygon edge, m (positive inside).
        unreachable: (T,) bool, frames whose error exceeds the config's thresholds.
        qp_failed: (T,) bool, frames whose QP was infeasible even with the COM
            soft (the previous configuration is kept there: the pose freezes).
        thresholds: (unreachable_pos_m, unreachable_rot_rad).
        com_soft: (T,) bool, frames solved with the COM-in-support constraint soft
            (`IKConfig.com_constraint`); `com_margin` says how far the COM went out.
    """

    pos_err: np.ndarray
    rot_err: np.ndarray
    com_margin: np.ndarray
    unreachable: np.ndarray
    qp_failed: np.ndarray
    thresholds: tuple[float, float]
    com_soft: np.ndarray

    @property
    def com_outside(self) -> np.ndarray:
        """(T,) bool: frames whose COM ground projection is outside the support polygon."""
        return self.com_margin < 0.0

    @property
    def ok(self) -> bool:
        return not (self.unreachable.any() or self.qp_failed.any() or self.com_outside.any())

    def summary(self) -> dict[str, float | int | list[int]]:
        """JSON-ready numbers: max/mean errors, unreachable, infeasible and soft-COM frame
        counts, the largest COM violation and the first bad frames."""
        frames = np.flatnonzero(self.unreachable | self.qp_failed | self.com_outside)
        return {
            "num_frames": int(self.pos_err.shape[0]),
            "pos_err_max_m": float(self.pos_err.max()),
            "pos_err_mean_m": float(self.pos_err.mean()),
            "rot_err_max_rad": float(self.rot_err.max()),
            "rot_err_mean_rad": float(self.rot_err.mean()),
            "com_margin_min_m": float(self.com_margin.min()),
            "num_unreachable": int(self.unreachable.sum()),
            "num_qp_failed": int(self.qp_failed.sum()),
            "num_com_soft": int(self.com_soft.sum()),
            "num_com_outside": int(self.com_outside.sum()),
            "com_violation_max_m": float(max(0.0, -float(self.com_margin.min()))),
            "first_bad_frames": [int(f) for f in frames[:20]],
        }

    def describe(self) -> str:
        s = self.summary()
        soft = (
            f"; {s['num_com_soft']} frames solved with the COM soft ({s['num_com_outside']} with the COM outside "
            f"the support polygon, by up to {100 * s['com_violation_max_m']:.1f} cm)"
            if s["num_com_soft"] or s["num_com_outside"]
            else ""
        )
        if self.ok:
            return (
                f"all {s['num_frames']} frames reached (max wrist error {1e3 * s['pos_err_max_m']:.1f} mm, "
                f"{math.degrees(s['rot_err_max_rad']):.1f} deg){soft}"
            )
        return (
            f"{s['num_unreachable']} of {s['num_frames']} frames unreachable "
            f"(wrist error > {100 * self.thresholds[0]:.1f} cm or > {math.degrees(self.thresholds[1]):.0f} deg; "
            f"max {100 * s['pos_err_max_m']:.1f} cm, {math.degrees(s['rot_err_max_rad']):.0f} deg), "
            f"{s['num_qp_failed']} infeasible QPs (pose frozen){soft}; first frames {s['first_bad_frames']}"
        )


@dataclasses.dataclass(frozen=True, eq=False)
class IKResult:
    """A planned motion and its report (and, when planned with stepping, its footsteps:
    `wbm.motion.stepping.Footstep`s, also in `motion.meta["footsteps"]`)."""

    motion: Motion
    report: IKReport
    footsteps: tuple = ()


# ---------------------------------------------------------------------------
# Solver
# ---------------------------------------------------------------------------


def clamp_rotation(R_c: np.ndarray, R_t: np.ndarray, max_rad: float) -> np.ndarray:
    """R_t, or the rotation `max_rad` from R_c toward it when it is farther (Rodrigues; the angle from the trace
    first: cheap when no clamp is needed, as on most frames)."""
    R_rel = R_c.T @ R_t
    cos_a = 0.5 * (R_rel[0, 0] + R_rel[1, 1] + R_rel[2, 2] - 1.0)
    if cos_a >= math.cos(max_rad):
        return R_t
    axis = np.array([R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]])
    n = np.linalg.norm(axis)
    if n < 1e-9:  # a half turn: any perpendicular axis
        _, v = np.linalg.eigh(R_rel + R_rel.T)
        axis = v[:, -1]
    else:
        axis = axis / n
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, cth = math.sin(max_rad), math.cos(max_rad)
    return R_c @ (np.eye(3) + s * K + (1.0 - cth) * (K @ K))


def clamp_target(T_c: np.ndarray, T_t: np.ndarray, max_m: float, max_rad: float) -> np.ndarray:
    """The target pose `T_t (4, 4)` moved at most `max_m` (m) and turned at most `max_rad` from the current pose
    `T_c (4, 4)`: what one QP iteration of the IK and the refinement is asked to reach (`T_t` itself where it is
    within both: the check in plain floats, as it runs per wrist and QP iteration and numpy's per-call cost was
    most of it)."""
    (c0, c1, c2, cx), (c4, c5, c6, cy), (c8, c9, c10, cz), _ = T_c.tolist()
    (t0, t1, t2, tx), (t4, t5, t6, ty), (t8, t9, t10, tz), _ = T_t.tolist()
    near = (tx - cx) ** 2 + (ty - cy) ** 2 + (tz - cz) ** 2 <= max_m * max_m
    trace = c0 * t0 + c1 * t1 + c2 * t2 + c4 * t4 + c5 * t5 + c6 * t6 + c8 * t8 + c9 * t9 + c10 * t10  # of R_c^T R_t
    if near and 0.5 * (trace - 1.0) >= math.cos(max_rad):
        return T_t
    dp = T_t[:3, 3] - T_c[:3, 3]
    n = float(np.sqrt(dp @ dp))
    T = T_t.copy()
    if n > max_m:
        T[:3, 3] = T_c[:3, 3] + dp * (max_m / n)
    T[:3, :3] = clamp_rotation(T_c[:3, :3], T_t[:3, :3], max_rad)
    return T


def _yaw_matrix(yaw: float) -> np.ndarray:
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])


def pose_matrices(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """Homogeneous matrices `(..., 4, 4)` of poses `pos (..., 3)`, `quat_wxyz (..., 4)`."""
    T = np.zeros(pos.shape[:-1] + (4, 4))
    T[..., :3, :3] = np.asarray(quat_to_matrix(quat_wxyz))
    T[..., :3, 3] = pos
    T[..., 3, 3] = 1.0
    return T


class WholeBodyIK:
    """The placo solver with its tasks; `plan()` runs a whole trajectory.

    Build once, reuse for many clips (building loads the URDF, ~0.1-0.3 s).
    """

    def __init__(self, config: IKConfig | None = None):
        import placo

        self.config = config = config or ik_config()
        self.robot = robot = load_ik_robot(config.self_collisions)
        self._body_idx = placo_q_indices(robot, c.BODY_JOINTS)
        self._hand_idx = placo_q_indices(robot, c.HAND_JOINTS)
        limits = np.array([robot.get_joint_limits(j) for j in c.HAND_JOINTS])  # (14, 2)
        self._hand_lo, self._hand_hi = limits[:, 0], limits[:, 1]
        self._stand_q = placo_q_from_pose(
            robot, np.array(c.STAND_ROOT_POS), np.array(c.STAND_ROOT_QUAT), np.array(c.stand_joint_pos())
        )
        robot.state.q = self._stand_q.copy()
        robot.update_kinematics()
        self.stand_foot_poses = [robot.get_T_world_frame(f).copy() for f in c.FOOT_BODIES]

        solver = placo.KinematicsSolver(robot)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(config.velocity_limits)
        solver.dt = 1.0 / 30.0  # re-set per trajectory from its fps
        for j in c.HAND_JOINTS:  # fingers follow the hand reference, outside the QP
            solver.mask_dof(j)
        self.foot_tasks = []
        for frame, T_w in zip(c.FOOT_BODIES, self.stand_foot_poses):
            task = solver.add_frame_task(frame, T_w)
            task.configure(f"{frame}_fixed", "hard", 1.0, 1.0)
            self.foot_tasks.append(task)
        self.com_constraint = solver.add_com_polygon_constraint(
            [np.asarray(p) for p in self.support_polygon(self.stand_foot_poses)], config.com_margin
        )
        self._configure_com(soft=config.com_constraint == "soft")
        self.wrist_tasks = []
        for frame in config.target_frames:
            task = solver.add_frame_task(frame, robot.get_T_world_frame(frame))
            task.configure(f"{frame}_target", "soft", config.position_weight, config.orientation_weight)
            self.wrist_tasks.append(task)
        # Tilt only: world x/y components of the orientation error; the target is
        # re-set to the torso's current heading every frame so yaw stays free.
        # (placo's AxisAlignTask returns NaN when the axes are already aligned.)
        self.torso_task = solver.add_orientation_task(c.ANCHOR_BODY, np.eye(3))
        self.torso_task.configure("torso_upright", "soft", config.torso_upright_weight)
        self.torso_task.mask.set_axises("xy", "task")
        self.damping_task = solver.add_regularization_task(config.step_damping_weight)
        self.posture_task = solver.add_joints_task()
        self.posture_task.set_joints({j: float(self._stand_q[i]) for j, i in zip(c.BODY_JOINTS, self._body_idx)})
        self.posture_task.configure("posture", "soft", config.posture_weight)
        self._collision_gate = None
        if config.self_collisions:
            add_self_collision_avoidance(solver, config.collision_margin, config.collision_trigger)
            self._collision_gate = SelfCollisionGate(robot, config.collision_trigger)  # the same plans, fewer measures
        self.solver = solver

    def _configure_com(self, soft: bool) -> None:
        if soft:
            self.com_constraint.configure("com_in_support", "soft", self.config.com_soft_weight)
        else:
            self.com_constraint.configure("com_in_support", "hard", 1.0)

    # -- geometry -----------------------------------------------------------

    @staticmethod
    def support_polygon(foot_poses: Sequence[np.ndarray], grounded: Sequence[bool] = (True, True)) -> np.ndarray:
        """Clockwise hull `(H, 2)` of the sole points of the grounded feet (4x4 world poses)."""
        local = foot_sole_points_local()
        pts = []
        for side, (T_w, on_ground) in enumerate(zip(foot_poses, grounded)):
            if not on_ground:
                continue
            pl = local * np.array([1.0, -1.0 if side == 1 else 1.0, 1.0])
            pts.append(pl @ T_w[:3, :3].T + T_w[:3, 3])
        if not pts:
            raise ValueError("support_polygon: no foot on the ground")
        return convex_hull_clockwise(np.concatenate(pts)[:, :2])

    def frame_errors(self, target_pos: np.ndarray, target_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Current wrist errors to targets (2, 3), (2, 4): pos (2,) m, rot (2,) rad."""
        pos_err, rot_err = np.empty(2), np.empty(2)
        for k, frame in enumerate(self.config.target_frames):
            T_w = self.robot.get_T_world_frame(frame)
            pos_err[k] = np.linalg.norm(T_w[:3, 3] - target_pos[k])
            rot_err[k] = float(quat_angle_between(np.asarray(matrix_to_quat(T_w[:3, :3])), target_quat[k]))
        return pos_err, rot_err

    # -- solving --------------------------------------------------------------

    def reset(self, q: np.ndarray | None = None) -> None:
        """Back to the standing keyframe (or placo configuration `q`)."""
        self.robot.state.q = (self._stand_q if q is None else np.asarray(q, dtype=np.float64)).copy()
        self.robot.state.qd = np.zeros(self.robot.model.nv)
        self.robot.update_kinematics()

    def _set_clamped_targets(self, targets: np.ndarray) -> None:
        """Point each wrist task at its target `(2, 4, 4)`, but at most `max_target_step_*`
        from where the wrist is now. Far (unreachable) targets otherwise ask for large
        steps whose second-order error breaks the hard foot constraints (measured: feet
        tilted 2.4 deg reaching 1 m out without the clamp)."""
        cfg = self.config
        for task, frame, T_t in zip(self.wrist_tasks, cfg.target_frames, targets):
            task.T_world_frame = clamp_target(self.robot.get_T_world_frame(frame), T_t, cfg.max_target_step_m,
                                              cfg.max_target_step_rad)

    def _iterate(self, n: int, targets: np.ndarray) -> bool:
        """n QP iterations toward wrist `targets (2, 4, 4)`; False if the QP is infeasible
        (the configuration before the call is then kept)."""
        q_before = self.robot.state.q.copy()
        try:
            for _ in range(n):
                self._set_clamped_targets(targets)
                if self._collision_gate is not None:
                    self._collision_gate.update(self.robot.state.q)
                self.solver.solve(True)
                self.robot.update_kinematics()
        except RuntimeError:  # placo raises QPError (a RuntimeError) on infeasible problems
            self.robot.state.q = q_before
            self.robot.update_kinematics()
            return False
        return True

    def _solve_frame(self, n: int, targets: np.ndarray) -> tuple[bool, bool]:
        """`_iterate` under the config's COM mode: (solved, solved with the COM soft).
        In `hard_then_soft` an infeasible hard QP is re-solved from the same start with
        the COM-in-support constraint soft; the constraint is hard again afterwards."""
        mode = self.config.com_constraint
        if self._iterate(n, targets):
            return True, mode == "soft"
        if mode != "hard_then_soft":
            return False, mode == "soft"
        self._configure_com(soft=True)
        try:
            solved = self._iterate(n, targets)
        finally:
            self._configure_com(soft=False)
        return solved, solved

    def plan(
        self,
        target_pos: np.ndarray,
        target_quat: np.ndarray,
        fps: float,
        hand_joint_pos: np.ndarray | None = None,
        foot_pos: np.ndarray | None = None,
        foot_quat: np.ndarray | None = None,
        ground_height: float = 0.01,
        meta: dict | None = None,
        com_xy: np.ndarray | None = None,
        com_active: np.ndarray | None = None,
    ) -> IKResult:
        """Solve every frame of a wrist target trajectory.

        Args:
            target_pos: (T, 2, 3) left/right target positions of `config.target_frames`, robot frame.
            target_quat: (T, 2, 4) their orientations, wxyz.
            fps: frame rate of the targets (sets dt of the velocity limits).
            hand_joint_pos: (T, 14) Dex3 joint references (`constants.HAND_JOINTS`), or None
                for the standing keyframe's hand.
            foot_pos, foot_quat: (T, 2, 3), (T, 2, 4) `*_ankle_roll_link` targets; None keeps the
                standing keyframe's feet. A foot whose sole is above `ground_height` is
                left out of the support polygon.
            meta: stored as the motion's metadata (the planner settings are added).
            com_xy: (T, 2) optional targets of the COM's ground projection, a soft task of
                weight `config.com_target_weight` (stepping: over the stance foot before
                and while the other foot swings); None adds no COM task.
            com_active: (T,) bool, frames on which `com_xy` is a target (default all); on the
                others the task follows the current COM (no pull).

        Returns:
            the motion (T frames at `fps`, with `hand_joint_pos`) and its `IKReport`.
        """
        cfg = self.config
        target_pos = np.asarray(target_pos, dtype=np.float64)
        target_quat = np.asarray(quat_normalize(np.asarray(target_quat, dtype=np.float64)))
        num_frames = target_pos.shape[0]
        if target_pos.shape != (num_frames, 2, 3) or target_quat.shape != (num_frames, 2, 4):
            raise ValueError(f"plan: targets must be (T, 2, 3) and (T, 2, 4), got {target_pos.shape} and {target_quat.shape}")
        if not (np.isfinite(target_pos).all() and np.isfinite(target_quat).all()):
            raise ValueError("plan: wrist targets contain NaN/inf")
        if hand_joint_pos is None:
            hand = np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.HAND_JOINTS])
            hand_joint_pos = np.broadcast_to(hand, (num_frames, c.NUM_HAND_JOINTS))
        hand_joint_pos = np.asarray(hand_joint_pos, dtype=np.float64)
        if hand_joint_pos.shape != (num_frames, c.NUM_HAND_JOINTS):
            raise ValueError(f"plan: hand_joint_pos must be ({num_frames}, {c.NUM_HAND_JOINTS}), got {hand_joint_pos.shape}")
        # Into the joint ranges: a masked joint past its limit (float32 references sit
        # 3e-8 rad past +-pi/3 on the thumb) makes every QP infeasible.
        hand_joint_pos = np.clip(hand_joint_pos, self._hand_lo, self._hand_hi)
        moving_feet = foot_pos is not None
        if moving_feet:
            foot_pos = np.asarray(foot_pos, dtype=np.float64)
            foot_quat = np.asarray(quat_normalize(np.asarray(foot_quat, dtype=np.float64)))
            if foot_pos.shape != (num_frames, 2, 3) or foot_quat.shape != (num_frames, 2, 4):
                raise ValueError(f"plan: foot targets must be (T, 2, 3) and (T, 2, 4), got {foot_pos.shape} and {foot_quat.shape}")
            sole_z = foot_sole_points_w(foot_pos, foot_quat)[..., 2].min(axis=-1)  # (T, 2)
        if com_xy is not None:
            com_xy_target = np.asarray(com_xy, dtype=np.float64)
            if com_xy_target.shape != (num_frames, 2) or not np.isfinite(com_xy_target).all():
                raise ValueError(f"plan: com_xy must be finite ({num_frames}, 2), got {com_xy_target.shape}")
            com_on = np.ones(num_frames, dtype=bool) if com_active is None else np.asarray(com_active, dtype=bool)
            if com_on.shape != (num_frames,):
                raise ValueError(f"plan: com_active must be ({num_frames},) bool, got {com_on.shape}")

        self.reset()
        for task, T_w in zip(self.foot_tasks, self.stand_foot_poses):
            task.T_world_frame = T_w
        self.com_constraint.polygon = [np.asarray(p) for p in self.support_polygon(self.stand_foot_poses)]

        # All rotations at once (jnp kernels have a per-call cost; the loop stays in numpy).
        target_T = pose_matrices(target_pos, target_quat)  # (T, 2, 4, 4)
        foot_T = pose_matrices(foot_pos, foot_quat) if moving_feet else None
        qs = np.empty((num_frames, self.robot.model.nq))
        reached_T = np.empty((num_frames, 2, 4, 4))
        com_xy_reached = np.empty((num_frames, 2))
        polygons = []
        qp_failed = np.zeros(num_frames, dtype=bool)
        com_soft = np.zeros(num_frames, dtype=bool)
        # The COM task exists only while a plan is given COM targets: plans without them
        # solve exactly the QP they solved before it existed.
        com_task = None
        if com_xy is not None:
            com_task = self.solver.add_com_task(np.array([*com_xy_target[0], self.robot.com_world()[2]]))
            com_task.configure("com_target", "soft", cfg.com_target_weight)
            com_task.mask.set_axises("xy")
        try:
            for t in range(num_frames):
                q = self.robot.state.q.copy()
                q[self._hand_idx] = hand_joint_pos[t]
                self.robot.state.q = q
                if moving_feet:
                    poses = [foot_T[t, 0], foot_T[t, 1]]
                    for task, T_w in zip(self.foot_tasks, poses):
                        task.T_world_frame = T_w
                    grounded = tuple(bool(z < ground_height) for z in sole_z[t])
                    if any(grounded):
                        self.com_constraint.polygon = [np.asarray(p) for p in self.support_polygon(poses, grounded)]
                self.robot.update_kinematics()
                if com_task is not None:
                    xy = com_xy_target[t] if com_on[t] else self.robot.com_world()[:2]
                    com_task.target_world = np.array([*xy, 0.0])
                R_torso = self.robot.get_T_world_frame(c.ANCHOR_BODY)[:3, :3]
                self.torso_task.R_world_frame = _yaw_matrix(math.atan2(R_torso[1, 0], R_torso[0, 0]))
                if t == 0:
                    # From the keyframe to the first target: many steps, no velocity limit.
                    self.solver.enable_velocity_limits(False)
                    self.solver.dt = 1.0 / fps
                    solved, com_soft[t] = self._solve_frame(cfg.first_frame_iterations, target_T[t])
                    self.solver.enable_velocity_limits(cfg.velocity_limits)
                    self.solver.dt = 1.0 / (fps * cfg.iterations)  # velocity limits then hold per frame
                else:
                    solved, com_soft[t] = self._solve_frame(cfg.iterations, target_T[t])
                qp_failed[t] = not solved
                qs[t] = self.robot.state.q
                for k, frame in enumerate(self.config.target_frames):
                    reached_T[t, k] = self.robot.get_T_world_frame(frame)
                com_xy_reached[t] = self.robot.com_world()[:2]
                if moving_feet or t == 0:
                    polygon = np.array(self.com_constraint.polygon)
                polygons.append(polygon)
        finally:
            if com_task is not None:
                self.solver.remove_task(com_task)
            if self._collision_gate is not None:
                self._collision_gate.restore()

        pos_err = np.linalg.norm(reached_T[..., :3, 3] - target_pos, axis=-1)
        rot_err = np.asarray(quat_angle_between(np.asarray(matrix_to_quat(reached_T[..., :3, :3])), target_quat))
        com_margin = np.array([signed_distance_to_polygon(p, poly) for p, poly in zip(com_xy_reached, polygons)])
        unreachable = (pos_err > cfg.unreachable_pos_m).any(axis=1) | (rot_err > cfg.unreachable_rot_rad).any(axis=1)
        report = IKReport(
            pos_err=pos_err,
            rot_err=rot_err,
            com_margin=com_margin,
            unreachable=unreachable,
            qp_failed=qp_failed,
            thresholds=(cfg.unreachable_pos_m, cfg.unreachable_rot_rad),
            com_soft=com_soft,
        )
        motion = self._motion_from_q(qs, fps, {**(meta or {}), "planner": "ik", "ik_config": dataclasses.asdict(cfg)})
        if not report.ok:
            if cfg.on_unreachable == "raise":
                raise UnreachableTargetError(f"whole-body IK: {report.describe()}", report)
            if cfg.on_unreachable == "warn":
                warnings.warn(f"whole-body IK: {report.describe()}", stacklevel=2)
        return IKResult(motion=motion, report=report)

    def _motion_from_q(self, qs: np.ndarray, fps: float, meta: dict) -> Motion:
        quat_xyzw = qs[:, 3:7] / np.linalg.norm(qs[:, 3:7], axis=1, keepdims=True)
        root_quat = quat_sign_continuous(quat_xyzw[:, [3, 0, 1, 2]])  # placo may flip the sign; same rotation
        return Motion(
            fps=float(fps),
            root_pos=qs[:, 0:3].copy(),
            root_quat=root_quat,
            joint_pos=qs[:, self._body_idx].copy(),
            hand_joint_pos=qs[:, self._hand_idx].copy(),
            meta=meta,
        )


@functools.lru_cache(maxsize=4)
def _cached_solver(config: IKConfig) -> WholeBodyIK:
    return WholeBodyIK(config)


def plan_wrist_trajectory(
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    fps: float,
    hand_joint_pos: np.ndarray | None = None,
    foot_pos: np.ndarray | None = None,
    foot_quat: np.ndarray | None = None,
    config: IKConfig | None = None,
    meta: dict | None = None,
    stepping: bool = False,
    stepping_config=None,
) -> IKResult:
    """`WholeBodyIK(config).plan(...)` with the solver cached per config (see `WholeBodyIK.plan`).

    `stepping=True` (no foot targets given): footsteps are planned where the wrist targets
    leave the reach of planted feet (`wbm.motion.stepping.plan_with_stepping`, settings
    `stepping_config`, a `SteppingConfig`) and returned in `IKResult.footsteps`.
    """
    solver = _cached_solver(config or ik_config())
    if stepping:
        if foot_pos is not None or foot_quat is not None:
            raise ValueError("plan_wrist_trajectory: stepping=True plans the feet; do not pass foot_pos/foot_quat")
        from wbm.motion.stepping import plan_with_stepping

        sp = plan_with_stepping(solver, target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos, config=stepping_config, meta=meta)
        return dataclasses.replace(sp.result, footsteps=sp.footsteps)
    return solver.plan(
        target_pos, target_quat, fps, hand_joint_pos=hand_joint_pos, foot_pos=foot_pos, foot_quat=foot_quat, meta=meta
    )


