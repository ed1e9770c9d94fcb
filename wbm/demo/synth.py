"""Synthetic human demonstrations over primitive objects (numpy).

A scripted person stands at the world origin facing +x (z up; their left is
+y) in front of a table whose top is at `TABLE_HEIGHT`. Two kinematic hands
(`wbm.demo.hand_model`, MANO keypoint topology) approach objects with
minimum-jerk wrist motions, close their fingers until the skin touches the
object surface, manipulate, release and retreat.

Grasps are solved, not drawn: for each finger a 1-D search along its curl
finds the first flexion at which a point of the finger skin reaches any part
surface (signed distance - skin radius = 0, refined by bisection); when a
proximal bone lands first the distal joints keep curling until they touch as
well (a wrapping power grasp). The demo's contacts are then computed from the
generator's exact geometry (float64 keypoints and poses) with the same probe
rule that `wbm.demo.contacts` applies to recordings (probe within 2 cm of the
surface), followed by the per-frame majority vote.

Tasks (`TASKS`): box_lift (bimanual), mug_pick_place (right hand), bowl_handover
(right hand -> left hand), lid_open_close (hinged box: the left hand steadies
the base, the right opens and closes the lid), pour (right hand pours a
pitcher into a cup held by the left hand; `interaction` marks the pouring).
A `seed` jitters object placement and timing slightly; the same seed gives the
same demo.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from wbm.demo import contacts as contacts_mod
from wbm.demo.format import Demo
from wbm.demo.hand_model import HandModel, adult_hand, curl_pose, keypoints_local, skin_samples
from wbm.geometry.distance import part_surface_query
from wbm.geometry.kinematics import flat_parts, object_part_poses, part_object_index
from wbm.geometry.spec import HingeSpec, ObjectSpec, PartSpec
from wbm.math import quat_from_axis_angle, quat_mul, quat_rotate, quat_slerp, transform_point, transform_point_inv
from wbm.math import matrix_to_quat, min_jerk_segments

FPS = 30.0
TABLE_HEIGHT = 0.75  # m, world z of the table top
# The table as `wbm.sim.scene.TableSpec` fields (stored in the demo's metadata so
# that scenes and the viewer rebuild the same table): its near edge is 0.25 m
# in front of the person.
TABLE = {"center_xy": [0.55, 0.0], "half_size_xy": [0.3, 0.5], "height": TABLE_HEIGHT, "thickness": 0.04}
LEFT, RIGHT = 0, 1
OPEN_CURL = 0.0  # finger curl of the open hand (straight: it must clear a surface under the palm)
OPEN_OPPOSITION = 0.0  # thumb opposition of the open hand (rad)
RELAXED_CURL = 0.3  # curl of a finger that finds no surface to touch
PREGRASP_OFFSET = 0.06  # m, the approach ends with a straight move along the palm normal


def wrist_quat_from(fingers_w, palm_normal_w) -> np.ndarray:
    """Wrist orientation `(4,)` with x along `fingers_w` and the palm facing `palm_normal_w` (z = -palm normal)."""
    x = np.asarray(fingers_w, dtype=np.float64)
    x = x / np.linalg.norm(x)
    z = -np.asarray(palm_normal_w, dtype=np.float64)
    z = z - np.dot(z, x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    return np.asarray(matrix_to_quat(np.stack([x, y, z], axis=1)))


# ---------------------------------------------------------------------------
# Scripts


@dataclasses.dataclass(frozen=True)
class Keyframes:
    """Piecewise minimum-jerk trajectory through `values` at `times` (held outside)."""

    times: tuple[float, ...]
    values: tuple[np.ndarray, ...]

    def phase(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment start index `(T,)`, end index `(T,)` and min-jerk blend `(T,)`."""
        return min_jerk_segments(self.times, t)

    def linear(self, t: np.ndarray) -> np.ndarray:
        v = np.stack(self.values)
        if len(self.times) == 1:
            return np.repeat(v[:1], len(t), axis=0)
        i0, i1, s = self.phase(t)
        s = s.reshape((-1,) + (1,) * (v.ndim - 1))
        return (1.0 - s) * v[i0] + s * v[i1]

    def rotation(self, t: np.ndarray) -> np.ndarray:
        v = np.stack(self.values)  # (N, ..., 4)
        if len(self.times) == 1:
            return np.repeat(v[:1], len(t), axis=0)
        i0, i1, s = self.phase(t)
        s = np.broadcast_to(s.reshape((-1,) + (1,) * (v.ndim - 2)), (len(t),) + v.shape[1:-1])
        return np.asarray(quat_slerp(v[i0], v[i1], s))


@dataclasses.dataclass(frozen=True)
class Grasp:
    """One grasp of one hand on one part, with its timing (s).

    The wrist approaches from rest to a pre-grasp pose `PREGRASP_OFFSET` behind
    the grasp along the back of the hand (`t_start` -> `t_pregrasp` ->
    `t_arrive`), closes the fingers (`t_arrive` -> `t_closed`), follows the part
    rigidly until `t_release`, opens (`t_release` -> `t_opened`) and retreats to
    rest by `t_rest` (via the pre-grasp offset at `t_back`). The part must
    not move from `t_start` to `t_arrive` or from `t_release` to `t_rest`.

    Attributes:
      part: flat part index.
      wrist_pos_p: `(3,)` wrist position in the part frame.
      wrist_quat_p: `(4,)` wrist orientation in the part frame.
      opposition: thumb opposition of the grasp (rad).
      fingers: which fingers (thumb..pinky) close onto the object.
    """

    part: int
    wrist_pos_p: np.ndarray
    wrist_quat_p: np.ndarray
    opposition: float
    t_start: float
    t_pregrasp: float
    t_arrive: float
    t_closed: float
    t_release: float
    t_opened: float
    t_back: float
    t_rest: float
    fingers: tuple[bool, bool, bool, bool, bool] = (True, True, True, True, True)


@dataclasses.dataclass(frozen=True)
class Script:
    """A scripted demonstration before it is rendered into frames."""

    name: str
    duration: float
    objects: tuple[ObjectSpec, ...]
    root_pos: Keyframes  # values (O, 3)
    root_quat: Keyframes  # values (O, 4)
    articulation: Keyframes | None  # values (A,)
    rest_pos: np.ndarray  # (2, 3) wrist rest positions, world
    rest_quat: np.ndarray  # (2, 4)
    grasps: tuple[tuple[Grasp, ...], tuple[Grasp, ...]]  # per hand, in time order
    interaction: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None  # (t, root_quat) -> (T,) bool
    description: str = ""


def _palm_down_rest(side: int) -> tuple[np.ndarray, np.ndarray]:
    y = 0.22 if side == LEFT else -0.22
    return np.array([0.22, y, TABLE_HEIGHT + 0.25]), wrist_quat_from([1.0, 0.0, 0.0], [0.0, 0.0, -1.0])


def _side_grasp_pose(side_sign: float, half_width: float, x_p: float, z_p: float, model: HandModel) -> tuple[np.ndarray, np.ndarray]:
    """Wrist pose in a part frame for a palm-on-side grasp: fingers along +x, the palm facing
    the part's `-side_sign * y` face from `side_sign * y` (thumb up for either hand)."""
    pos = np.array([x_p, side_sign * (half_width + model.palm_half_thickness), z_p])
    return pos, wrist_quat_from([1.0, 0.0, 0.0], [0.0, -side_sign, 0.0])


def _identity_quats(n: int) -> np.ndarray:
    return np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))


def _jit(rng: np.random.Generator, scale: float, n: int = 3) -> np.ndarray:
    return rng.uniform(-scale, scale, size=n)


def box_lift_script(rng: np.random.Generator, model: HandModel) -> Script:
    half = (0.10, 0.12, 0.08)
    box = ObjectSpec("box", (PartSpec("box", "box", half, mass=1.0, rgba=(0.75, 0.55, 0.3, 1.0)),))
    z0 = TABLE_HEIGHT + half[2]
    p0 = np.array([0.55, 0.0, z0]) + _jit(rng, 0.01) * [1, 1, 0]
    p_up = p0 + [0.0, 0.0, 0.15]
    p_move = p0 + [0.03, 0.08, 0.15]
    p_place = p0 + [0.03, 0.08, 0.0]
    times = (0.0, 1.5, 2.5, 3.3, 4.2)
    pos = Keyframes(times, tuple(p[None] for p in (p0, p0, p_up, p_move, p_place)))
    quat = Keyframes((0.0,), (_identity_quats(1),))
    grasps = []
    for side, sign in ((LEFT, 1.0), (RIGHT, -1.0)):
        wp, wq = _side_grasp_pose(sign, half[1], -0.095, -0.02, model)
        grasps.append((Grasp(0, wp, wq, 0.9, 0.0, 0.6, 1.0, 1.4, 4.3, 4.7, 5.0, 5.5),))
    rest = [_palm_down_rest(s) for s in (LEFT, RIGHT)]
    return Script(
        "box_lift", 5.5, (box,), pos, quat, None,
        np.stack([r[0] for r in rest]), np.stack([r[1] for r in rest]), tuple(grasps),
        description="bimanual lift of a box held between the palms, moved and placed",
    )  # fmt: skip


def mug_script(rng: np.random.Generator, model: HandModel) -> Script:
    r, hh = 0.04, 0.05
    mug = ObjectSpec("mug", (PartSpec("mug", "cylinder", (r, hh), mass=0.3, rgba=(0.9, 0.9, 0.85, 1.0)),))
    p0 = np.array([0.50, -0.10, TABLE_HEIGHT + hh]) + _jit(rng, 0.01) * [1, 1, 0]
    p_up = p0 + [0.02, 0.07, 0.10]
    p_place = p0 + [0.05, 0.15, 0.0]
    pos = Keyframes((0.0, 1.45, 2.3, 3.3), tuple(p[None] for p in (p0, p0, p_up, p_place)))
    quat = Keyframes((0.0,), (_identity_quats(1),))
    wp, wq = _side_grasp_pose(-1.0, r, -0.075, -0.015, model)
    grasps = ((), (Grasp(0, wp, wq, 1.0, 0.0, 0.6, 1.0, 1.35, 3.4, 3.75, 4.1, 4.6),))
    rest = [_palm_down_rest(s) for s in (LEFT, RIGHT)]
    return Script(
        "mug_pick_place", 4.6, (mug,), pos, quat, None,
        np.stack([x[0] for x in rest]), np.stack([x[1] for x in rest]), grasps,
        description="right hand picks a mug from its side and places it further left",
    )  # fmt: skip


def bowl_handover_script(rng: np.random.Generator, model: HandModel) -> Script:
    r, hh = 0.075, 0.03
    bowl = ObjectSpec("bowl", (PartSpec("bowl", "cylinder", (r, hh), mass=0.25, rgba=(0.4, 0.6, 0.85, 1.0)),))
    p0 = np.array([0.50, -0.16, TABLE_HEIGHT + hh]) + _jit(rng, 0.01) * [1, 1, 0]
    p_mid = np.array([0.50, 0.0, TABLE_HEIGHT + hh + 0.14])
    p_end = np.array([0.50, 0.16, TABLE_HEIGHT + hh])
    pos = Keyframes((0.0, 1.45, 2.5, 3.8, 4.8), tuple(p[None] for p in (p0, p0, p_mid, p_mid, p_end)))
    quat = Keyframes((0.0,), (_identity_quats(1),))
    wr, qr = _side_grasp_pose(-1.0, r, -0.085, -0.005, model)
    wl, ql = _side_grasp_pose(1.0, r, -0.085, -0.005, model)
    grasps = (
        (Grasp(0, wl, ql, 1.0, 2.0, 2.5, 2.9, 3.25, 4.9, 5.25, 5.55, 6.0),),
        (Grasp(0, wr, qr, 1.0, 0.0, 0.6, 1.0, 1.35, 3.35, 3.7, 4.0, 4.5),),
    )
    rest = [_palm_down_rest(s) for s in (LEFT, RIGHT)]
    return Script(
        "bowl_handover", 6.0, (bowl,), pos, quat, None,
        np.stack([x[0] for x in rest]), np.stack([x[1] for x in rest]), grasps,
        description="right hand lifts a bowl to the middle, the left takes it over and places it",
    )  # fmt: skip


def lid_script(rng: np.random.Generator, model: HandModel) -> Script:
    base_half = (0.09, 0.12, 0.06)
    lid_half = (0.09, 0.12, 0.01)
    hinge = HingeSpec(
        name="lid_hinge",
        parent="base",
        child="lid",
        pos_parent=(base_half[0], 0.0, base_half[2]),
        axis_parent=(0.0, 1.0, 0.0),  # positive angles lift the front (-x) edge
        child_pos_parent=(0.0, 0.0, base_half[2] + lid_half[2]),
        range=(0.0, 1.9),
        damping=0.05,
    )
    obj = ObjectSpec(
        "lid_box",
        (
            PartSpec("base", "box", base_half, mass=0.8, rgba=(0.55, 0.35, 0.2, 1.0)),
            PartSpec("lid", "box", lid_half, mass=0.15, rgba=(0.65, 0.45, 0.25, 1.0)),
        ),
        (hinge,),
    )
    p0 = np.array([0.55, 0.0, TABLE_HEIGHT + base_half[2]]) + _jit(rng, 0.01) * [1, 1, 0]
    pos = Keyframes((0.0,), (p0[None],))
    quat = Keyframes((0.0,), (_identity_quats(1),))
    art = Keyframes((0.0, 1.6, 2.7, 3.2, 4.3), tuple(np.array([a]) for a in (0.0, 0.0, 1.2, 1.2, 0.0)))
    wl, ql = _side_grasp_pose(1.0, base_half[1], -0.085, -0.03, model)
    # Right hand: palm down on the lid's front edge, fingers along +x on its top,
    # the opposed thumb curling onto the front face of the lid.
    wr = np.array([-base_half[0] - 0.11, -0.02, lid_half[2] + model.palm_half_thickness + 0.003])
    qr = wrist_quat_from([1.0, 0.0, 0.0], [0.0, 0.0, -1.0])
    grasps = (
        (Grasp(0, wl, ql, 0.6, 0.0, 0.5, 0.9, 1.25, 4.6, 4.95, 5.25, 5.7),),
        (Grasp(1, wr, qr, 1.5, 0.1, 0.7, 1.1, 1.5, 4.4, 4.75, 5.05, 5.6),),
    )
    rest = [_palm_down_rest(s) for s in (LEFT, RIGHT)]
    return Script(
        "lid_open_close", 5.7, (obj,), pos, quat, art,
        np.stack([x[0] for x in rest]), np.stack([x[1] for x in rest]), grasps,
        description="left hand steadies a hinged box, the right opens the lid to 1.2 rad and closes it",
    )  # fmt: skip


POUR_TILT = 1.7  # rad about world -x: the pitcher top turns toward the cup (+y)


def pour_script(rng: np.random.Generator, model: HandModel) -> Script:
    pr, ph = 0.04, 0.07
    cr, ch = 0.035, 0.045
    pitcher = ObjectSpec("pitcher", (PartSpec("pitcher", "cylinder", (pr, ph), mass=0.5, rgba=(0.8, 0.3, 0.3, 1.0)),))
    cup = ObjectSpec("cup", (PartSpec("cup", "cylinder", (cr, ch), mass=0.2, rgba=(0.3, 0.7, 0.4, 1.0)),))
    jit = _jit(rng, 0.008) * [1, 1, 0]
    pp0 = np.array([0.50, -0.15, TABLE_HEIGHT + ph]) + jit
    cp0 = np.array([0.56, 0.07, TABLE_HEIGHT + ch]) + jit
    pp_up = np.array([0.56, -0.035, TABLE_HEIGHT + 0.24])
    times = (0.0, 1.45, 2.3, 3.0, 3.6, 4.2, 5.0)
    ppos = (pp0, pp0, pp_up, pp_up, pp_up, pp_up, pp0)
    pos = Keyframes(times, tuple(np.stack([p, cp0]) for p in ppos))
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    tilt = np.asarray(quat_from_axis_angle(np.array([-1.0, 0.0, 0.0]), POUR_TILT))
    tilts = (ident, ident, ident, tilt, tilt, ident, ident)
    quat = Keyframes(times, tuple(np.stack([q, ident]) for q in tilts))
    wr, qr = _side_grasp_pose(-1.0, pr, -0.08, 0.03, model)  # high: the thumb lands on the rim
    wl, ql = _side_grasp_pose(1.0, cr, -0.075, -0.005, model)
    grasps = (
        (Grasp(1, wl, ql, 0.9, 0.0, 0.5, 0.9, 1.2, 5.05, 5.35, 5.65, 6.0),),
        (Grasp(0, wr, qr, 1.0, 0.0, 0.6, 1.0, 1.35, 5.05, 5.35, 5.65, 6.0),),
    )
    rest = [_palm_down_rest(s) for s in (LEFT, RIGHT)]

    def interaction(t: np.ndarray, root_quat: np.ndarray) -> np.ndarray:
        # Pouring: the pitcher is tilted more than 0.5 rad over the cup.
        up = np.asarray(quat_rotate(root_quat[:, 0], np.array([0.0, 0.0, 1.0])))
        return np.arccos(np.clip(up[:, 2], -1.0, 1.0)) > 0.5

    return Script(
        "pour", 6.0, (pitcher, cup), pos, quat, None,
        np.stack([x[0] for x in rest]), np.stack([x[1] for x in rest]), grasps, interaction,
        description="right hand lifts a pitcher and pours into a cup that the left hand holds",
    )  # fmt: skip


TASKS: dict[str, Callable[[np.random.Generator, HandModel], Script]] = {
    "box_lift": box_lift_script,
    "mug_pick_place": mug_script,
    "bowl_handover": bowl_handover_script,
    "lid_open_close": lid_script,
    "pour": pour_script,
}


# ---------------------------------------------------------------------------
# Grasp solving


def _min_skin_distance(points_w, radii, part_pos, part_quat, parts) -> np.ndarray:
    """`(N,)` min over parts of (signed distance - skin radius) for points `(N, 3)`."""
    best = np.full(points_w.shape[0], np.inf)
    for k, part in enumerate(parts):
        x_p = np.asarray(transform_point_inv(part_pos[k], part_quat[k], points_w))
        best = np.minimum(best, part_surface_query(part, x_p).distance - radii)
    return best


def solve_grasp_pose(
    side: int,
    wrist_pos_w: np.ndarray,
    wrist_quat_w: np.ndarray,
    opposition: float,
    fingers: tuple[bool, ...],
    part_pos_w: np.ndarray,
    part_quat_w: np.ndarray,
    parts,
    model: HandModel,
    steps: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """Finger angles `(5, 4)` whose skin touches the parts, and the skin gap per finger `(5,)`.

    Per finger: scan the curl from `OPEN_CURL` to 1, take the first curl whose
    skin reaches a surface, refine it by bisection; if a proximal or middle bone
    touched first, keep curling the joints distal to it until they touch too.
    A finger that never touches stays at `RELAXED_CURL` (its gap is then > 0).
    """
    angles = curl_pose(np.where(np.array(fingers), OPEN_CURL, RELAXED_CURL), opposition=OPEN_OPPOSITION, model=model)
    gaps = np.full(5, np.inf)

    def finger_gap(a: np.ndarray, f: int, bones: tuple[int, ...]) -> tuple[float, int]:
        kp = np.asarray(transform_point(wrist_pos_w, wrist_quat_w, keypoints_local(a, side, model)))
        pts, rad, fing, bone = skin_samples(kp, model)
        sel = (fing == f) & np.isin(bone, bones)
        d = _min_skin_distance(pts[sel], rad[sel], part_pos_w, part_quat_w, parts)
        i = int(np.argmin(d))
        return float(d[i]), int(bone[sel][i])

    def search(
        f: int, joints: tuple[int, ...], bones: tuple[int, ...], start: np.ndarray, oppose: bool = False
    ) -> tuple[np.ndarray, float, int]:
        """Curl `joints` of finger f from `start` toward flex_max; first touch of `bones`.

        With `oppose` the thumb's opposition ramps from the open hand's to the
        grasp's along with the curl (a thumb lying beside a flat palm must
        swing out of the palm plane as it closes).
        """
        def at(u: float) -> np.ndarray:
            a = angles.copy()
            a[f, 1:] = start
            if oppose:
                a[0, 0] = OPEN_OPPOSITION + u * (opposition - OPEN_OPPOSITION)
            for j in joints:
                a[f, 1 + j] = start[j] + u * (model.flex_max[f, j] - start[j])
            return a

        us = np.linspace(0.0, 1.0, steps)
        prev = 0.0
        for u in us:
            gap, b = finger_gap(at(u), f, bones)
            if gap <= 0.0:
                lo, hi = prev, u
                if u == 0.0:
                    return at(0.0), gap, b
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    g, _ = finger_gap(at(mid), f, bones)
                    lo, hi = (mid, hi) if g > 0.0 else (lo, mid)
                g, b = finger_gap(at(lo), f, bones)
                return at(lo), g, b
            prev = u
        return None, np.inf, -1

    for f in range(5):
        if not fingers[f]:
            continue
        start = np.full(3, OPEN_CURL) * model.flex_max[f]
        solved, gap, bone = search(f, (0, 1, 2), (0, 1, 2), start, oppose=f == 0)
        if solved is None:
            angles[f, 1:] = RELAXED_CURL * model.flex_max[f]
            if f == 0:
                angles[0, 0] = opposition
            gaps[f] = finger_gap(angles, f, (0, 1, 2))[0]
            continue
        angles[f] = solved[f]
        # Wrap: curl the joints distal to the touching bone until they land as well.
        while bone < 2:
            joints = tuple(range(bone + 1, 3))
            solved2, gap2, bone2 = search(f, joints, joints, angles[f, 1:].copy())
            if solved2 is None:
                break
            angles[f] = solved2[f]
            bone = max(bone2, bone + 1)
        gaps[f] = finger_gap(angles, f, (0, 1, 2))[0]
    return angles, gaps


# ---------------------------------------------------------------------------
# Rendering a script into frames


@dataclasses.dataclass(frozen=True)
class SynthResult:
    """A generated demo plus generator-side diagnostics."""

    demo: Demo
    grasp_gaps: dict[str, np.ndarray]  # "<hand>/<grasp>" -> (5,) skin gap per finger at the grasp (m)


def _wrist_track(script: Script, side: int, t: np.ndarray, part_pos, part_quat, model: HandModel, parts):
    """Wrist poses `(T, 3)`, `(T, 4)` and finger angles `(T, 5, 4)` of one hand."""
    T = len(t)
    pos = np.repeat(script.rest_pos[side][None], T, axis=0)
    quat = np.repeat(script.rest_quat[side][None], T, axis=0)
    open_pose = curl_pose(OPEN_CURL, opposition=OPEN_OPPOSITION, model=model)
    ang = np.repeat(open_pose[None], T, axis=0)
    gaps = {}
    dt = 1.0 / FPS
    for g_idx, g in enumerate(script.grasps[side]):
        fa = int(round(g.t_arrive * FPS))
        wp_w = np.asarray(transform_point(part_pos[fa, g.part], part_quat[fa, g.part], g.wrist_pos_p))
        wq_w = np.asarray(quat_mul(part_quat[fa, g.part], g.wrist_quat_p))
        grasp_angles, gap = solve_grasp_pose(side, wp_w, wq_w, g.opposition, g.fingers, part_pos[fa], part_quat[fa], parts, model)
        gaps[f"{'left' if side == LEFT else 'right'}/{g_idx}"] = gap
        back_w = np.asarray(quat_rotate(wq_w, np.array([0.0, 0.0, PREGRASP_OFFSET])))  # along the back of the hand
        # Attached: the wrist follows the part rigidly.
        att = (t >= g.t_arrive - 1e-9) & (t <= g.t_release + dt)
        att_pos = np.asarray(transform_point(part_pos[:, g.part], part_quat[:, g.part], g.wrist_pos_p[None]))
        att_quat = np.asarray(quat_mul(part_quat[:, g.part], g.wrist_quat_p[None]))
        fr = int(round(g.t_release * FPS))
        rel_pos, rel_quat = att_pos[fr], att_quat[fr]
        back_rel = np.asarray(quat_rotate(rel_quat, np.array([0.0, 0.0, PREGRASP_OFFSET])))
        start_pos, start_quat = pos[int(round(g.t_start * FPS))].copy(), quat[int(round(g.t_start * FPS))].copy()
        approach = Keyframes((g.t_start, g.t_pregrasp, g.t_arrive), (start_pos, wp_w + back_w, wp_w))
        approach_q = Keyframes((g.t_start, g.t_pregrasp, g.t_arrive), (start_quat, wq_w, wq_w))
        retreat = Keyframes((g.t_opened, g.t_back, g.t_rest), (rel_pos, rel_pos + back_rel, script.rest_pos[side]))
        retreat_q = Keyframes((g.t_opened, g.t_back, g.t_rest), (rel_quat, rel_quat, script.rest_quat[side]))
        sel = (t >= g.t_start) & (t < g.t_arrive)
        pos[sel], quat[sel] = approach.linear(t[sel]), approach_q.rotation(t[sel])
        pos[att], quat[att] = att_pos[att], att_quat[att]
        sel = (t > g.t_release) & (t <= g.t_opened)
        pos[sel], quat[sel] = rel_pos, rel_quat
        sel = t > g.t_opened
        pos[sel], quat[sel] = retreat.linear(t[sel]), retreat_q.rotation(t[sel])
        fingers = Keyframes((g.t_arrive, g.t_closed, g.t_release, g.t_opened), (open_pose, grasp_angles, grasp_angles, open_pose))
        sel = (t >= g.t_arrive) & (t <= g.t_opened)
        ang[sel] = fingers.linear(t[sel])
    return pos, quat, ang, gaps


def render_script(script: Script, model: HandModel | None = None, seed: int = 0) -> SynthResult:
    """Frames, keypoints and ground-truth contacts of a script."""
    model = model or adult_hand()
    T = int(round(script.duration * FPS)) + 1
    t = np.arange(T) / FPS
    root_pos = script.root_pos.linear(t)  # (T, O, 3)
    root_quat = script.root_quat.rotation(t)  # (T, O, 4)
    art = None if script.articulation is None else script.articulation.linear(t)  # (T, A)
    part_pos, part_quat = object_part_poses(script.objects, root_pos, root_quat, art)  # (T, K, 3), (T, K, 4)
    parts = flat_parts(script.objects)
    wrist_pos = np.zeros((T, 2, 3))
    wrist_quat = np.zeros((T, 2, 4))
    keypoints = np.zeros((T, 2, 21, 3))
    gaps = {}
    for side in (LEFT, RIGHT):
        p, q, ang, g = _wrist_track(script, side, t, part_pos, part_quat, model, parts)
        gaps.update(g)
        wrist_pos[:, side], wrist_quat[:, side] = p, q
        local = np.stack([keypoints_local(a, side, model) for a in ang])  # (T, 21, 3)
        keypoints[:, side] = np.asarray(transform_point(p[:, None], q[:, None], local))
    # Ground truth from the exact geometry: the probe rule, then the majority vote.
    raw = contacts_mod.query_contacts(contacts_mod.probe_points(keypoints), part_pos, part_quat, parts)
    mask, _ = contacts_mod.majority_vote(raw.mask, part_object_index(script.objects), len(script.objects))
    interaction = None if script.interaction is None else script.interaction(t, root_quat)
    demo = Demo(
        fps=FPS,
        wrist_pos=wrist_pos,
        wrist_quat=wrist_quat,
        keypoints=keypoints,
        object_pos=part_pos,
        object_quat=part_quat,
        objects=script.objects,
        contact_pos=np.where(mask[..., None], raw.pos, 0.0),
        contact_normal=np.where(mask[..., None], raw.normal, 0.0),
        contact_mask=mask,
        articulation=art,
        interaction=interaction,
        contact_bone=contacts_mod.PROBE_BONES.copy(),
        contact_bone_frac=contacts_mod.PROBE_BONE_FRACS.copy(),
        source="wbm.demo.synth (scripted kinematic hands, min-jerk phases, SDF-solved grasps)",
        dataset="wbm-synthetic",
        license="Apache-2.0",
        metadata={
            "task": script.name,
            "description": script.description,
            "seed": int(seed),
            "table_height": TABLE_HEIGHT,
            "table": TABLE,
            "world": "z up; the person stands at the origin facing +x, their left is +y",
            "contact_rule": f"probe within {contacts_mod.CONTACT_DISTANCE} m of the surface, majority vote per hand",
        },
    )
    return SynthResult(demo=demo, grasp_gaps=gaps)


def synth_demo(task: str, seed: int = 0, model: HandModel | None = None) -> SynthResult:
    """Generate one task's demonstration (deterministic in `seed`)."""
    if task not in TASKS:
        raise ValueError(f"unknown synthetic task '{task}', expected one of {sorted(TASKS)}")
    model = model or adult_hand()
    rng = np.random.default_rng(seed)
    return render_script(TASKS[task](rng, model), model, seed)


def human_penetration(demo: Demo, model: HandModel | None = None, frames=None) -> np.ndarray:
    """`(T', 2)` deepest finger-skin penetration (m, >= 0) into any part, per frame and hand."""
    model = model or adult_hand()
    frames = np.arange(demo.num_frames) if frames is None else np.asarray(frames)
    parts = demo.parts()
    out = np.zeros((len(frames), 2))
    for i, fidx in enumerate(frames):
        for h in range(2):
            pts, rad, _, _ = skin_samples(demo.keypoints[fidx, h], model)
            d = _min_skin_distance(pts, rad, demo.object_pos[fidx], demo.object_quat[fidx], parts)
            out[i, h] = max(0.0, -float(d.min()))
    return out
