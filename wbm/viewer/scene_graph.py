"""Files -> a `SceneGraph`: every node the viewer draws and its world pose on every frame.

Pure: numpy and MuJoCo kinematics only (no viser, no GL), so it is testable
without a browser, and both the browser viewer (`server.py`) and the offscreen
renderer (`render.py`) draw from it.

A file becomes one or more `Layer`s (a rollout with E episodes gives E; a demo
gives one more per retargeted hand reference found beside it), each
shifted by `offset_w` along y so that layers stand side by side. Everything in
a layer is already in display coordinates (world + offset). Layers keep their
own fps and length; the scene's timeline runs at the highest fps and each
layer shows its frame nearest to the timeline's time (holding its last frame).

What a file shows (dispatch on its `format` field):

| format | robot | objects | hands / contacts | frames | metrics |
|---|---|---|---|---|---|
| wbm.demo | | parts, table | MANO skeleton, human contacts + cones (red) | human wrists | contact counts |
| wbm.hand_ref | the robot hands (Sharpa, or the Dex3 cut from the G1) | the demo's | the demo's skeleton | wrist targets | wrist and fingertip errors |
| wbm.motion | G1, footprints where its footsteps land (meta `footsteps`) | | | | |
| wbm.plan | G1 placed in the demo's world, footprints where its footsteps land (left green, right violet) | the demo's, when it is found | the demo's skeleton | wrist targets (large; only where given) and achieved wrists (small) | wrist errors, unreachable |
| wbm.rollout | robot, reference robot (translucent) | achieved, reference (translucent) | robot contacts + cones (blue) | | every `metric_*` |

Friction cones are drawn as 8-sided pyramids (the CWS reward's discretization,
`facts/reference_numbers.md`) with apex at the contact, opening away from the
object along the outward normal, with a display friction coefficient
`DISPLAY_MU` = 0.5 (half-angle 26.6 deg): the reward's mu = 0.1 (5.7 deg)
would draw needles.
"""

from __future__ import annotations

import dataclasses
import math
import json
import os
import pathlib
from typing import Any, Sequence

import numpy as np

from robots.g1_dex3 import constants as g1c
from wbm.demo.format import load_demo
from wbm.demo.retarget import ROBOTS, load_hand_ref, ref_path
from wbm.errors import WbmError
from wbm.fileio import npz_format
from wbm.geometry.spec import ObjectSpec, PartSpec, objects_from_json
from wbm.math import quat_conj, quat_mul, quat_rotate
from wbm.motion.hand_traj import HAND_TRAJ_FORMAT, is_hand_traj_csv
from wbm.motion.kinematics import body_poses, motion_qpos
from wbm.motion.loaders import load_motion_any
from wbm.motion.plan import load_plan
from wbm.motion.stepping import Footstep, SOLE_CENTRE_X
from wbm.sim.rollout import load_rollout
from wbm.sim.scene import TableSpec
from wbm.viewer.meshes import box_mesh, cone_mesh, primitive_mesh
from wbm.viewer.robot_geoms import (
    Geometry,
    body_poses_at,
    geom_poses,
    robot_geoms,
    robot_qpos,
    subtree_geoms,
    viewer_model,
)

FORMATS = ("wbm.demo", "wbm.hand_ref", "wbm.motion", "wbm.plan", "wbm.rollout")
MOTION_CSV = "g1_motion_csv"  # LAFAN1 / BONES-SEED layouts (`wbm.motion.loaders`), shown as a motion
VIEWABLE = (
    "a file wbm view shows: a demo, hand reference, motion, plan or rollout .npz "
    f"(format {', '.join(FORMATS)}) or a G1 motion CSV (LAFAN1 or BONES-SEED layout)"
)
# Retargeted hand references (`wbm.demo.retarget`): the robot model drawn and its hand base body per side.
HAND_REF_MODELS = {
    "sharpa": ("sharpa_bimanual", ("left_hand_C_MC", "right_hand_C_MC")),
    "dex3": ("g1_dex3", ("left_wrist_yaw_link", "right_wrist_yaw_link")),
}

HUMAN_RGB = (0.92, 0.16, 0.14)  # human contacts
ROBOT_RGB = (0.12, 0.38, 0.95)  # robot contacts
HAND_RGB = ((0.98, 0.62, 0.18), (0.85, 0.25, 0.65))  # left, right MANO skeleton
REF_OPACITY = 0.35  # reference robot / objects
DISPLAY_MU = 0.5
CONE_HEIGHT = 0.03  # m
CONTACT_RADIUS = 0.004  # m, contact point markers
DEFAULT_SPACING = 1.5  # m between layers along y
TABLE_RGB = (0.55, 0.40, 0.28)
FOOTSTEP_RGB = ((0.20, 0.65, 0.35), (0.75, 0.35, 0.70))  # left, right footprints
FOOTPRINT_HALF = (0.09, 0.045, 0.002)  # m: a flat box the size of the G1 sole (heel -0.05 to toe 0.125 of the ankle)
VIEW_DIRECTION = (1.0, -0.1, 0.4)  # content -> both viewers' first camera: the front (+x, where robots face), left, above

# MANO bones (keypoint pairs): each finger from the wrist out, then the palm arch.
MANO_BONES = tuple(
    [(0, b) for b in (1, 5, 9, 13, 17)]
    + [(b + i, b + i + 1) for b in (1, 5, 9, 13, 17) for i in range(3)]
    + [(5, 9), (9, 13), (13, 17)]
)


class ViewerInputError(WbmError, ValueError):
    """A file the viewer cannot show (names the file, the field and the expectation)."""


# ---------------------------------------------------------------------------
# Nodes
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class MeshTrack:
    """One rigid shape over time.

    Attributes:
      name: scene path, unique in the graph (e.g. "/L0/robot/pelvis/3").
      geometry: the shape; tracks that share a `geometry.key` are instances of it.
      rgb: colour in [0, 1].
      opacity: 1 opaque; `REF_OPACITY` for references.
      pos_w: `(T, 3)` display position (or `(1, 3)`: static).
      quat_w: `(T, 4)` wxyz (or `(1, 4)`).
      role: "robot", "robot_ref", "object", "object_ref", "table", "hand_robot" (retargeted hands) or
        "footstep" (a planned footstep's landing).
    """

    name: str
    geometry: Geometry
    rgb: tuple[float, float, float]
    opacity: float
    pos_w: np.ndarray
    quat_w: np.ndarray
    role: str

    def pose(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        i = min(frame, self.pos_w.shape[0] - 1)
        return self.pos_w[i], self.quat_w[i]


@dataclasses.dataclass(frozen=True, eq=False)
class SkeletonTrack:
    """Keypoints joined by bones (the human hands).

    Attributes:
      points_w: `(T, P, 3)` display positions.
      bones: `(B, 2)` point index pairs.
      bone_rgb: `(B, 3)` colours in [0, 1].
    """

    name: str
    points_w: np.ndarray
    bones: np.ndarray
    bone_rgb: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class ContactTrack:
    """Contact points with friction cones.

    Attributes:
      pos_w: `(T, N, 3)` contact points, display frame.
      normal_w: `(T, N, 3)` unit normals pointing into the object.
      mask: `(T, N)` bool, the slots in contact.
      rgb: `HUMAN_RGB` or `ROBOT_RGB`.
      role: "human" or "robot".
    """

    name: str
    pos_w: np.ndarray
    normal_w: np.ndarray
    mask: np.ndarray
    rgb: tuple[float, float, float]
    role: str


@dataclasses.dataclass(frozen=True, eq=False)
class FrameTrack:
    """Coordinate frames (axes: x red, y green, z blue).

    Attributes:
      pos_w: `(T, M, 3)`; quat_w: `(T, M, 4)` wxyz.
      axes_length: m.
      role: "wrist_target", "wrist" or "human_wrist".
      visible: `(T, M)` bool, the frames drawn on each time step (None: all); a hand trajectory's
        untracked wrists have no target to draw.
    """

    name: str
    pos_w: np.ndarray
    quat_w: np.ndarray
    axes_length: float
    role: str
    visible: np.ndarray | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class Layer:
    """What one file (or one episode of a rollout) shows.

    Attributes:
      label: shown in the GUI ("box_lift.npz", "rollout.npz · episode 2").
      kind: "demo", "hand_ref", "motion", "plan" or "rollout".
      fps: frames per second of this layer.
      num_frames: T.
      offset_w: `(3,)` display offset already added to every pose.
      metrics: name -> `(T,)` per-frame values.
      info: JSON-serializable facts shown in the GUI (rollout summary, planner, ...).
    """

    label: str
    kind: str
    fps: float
    num_frames: int
    offset_w: np.ndarray
    meshes: tuple[MeshTrack, ...] = ()
    skeletons: tuple[SkeletonTrack, ...] = ()
    contacts: tuple[ContactTrack, ...] = ()
    frames: tuple[FrameTrack, ...] = ()
    metrics: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps


@dataclasses.dataclass(frozen=True, eq=False)
class SceneGraph:
    """All layers and the shared timeline (at the highest layer fps)."""

    layers: tuple[Layer, ...]

    @property
    def fps(self) -> float:
        return max(layer.fps for layer in self.layers)

    @property
    def num_frames(self) -> int:
        return int(round(max(layer.duration for layer in self.layers) * self.fps)) + 1

    def layer_frames(self, frame: int) -> list[int]:
        """Each layer's frame index at timeline `frame` (nearest in time, clamped)."""
        t = frame / self.fps
        return [min(int(np.floor(t * layer.fps + 0.5 + 1e-9)), layer.num_frames - 1) for layer in self.layers]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box `(lo (3,), hi (3,))` of every node origin over all frames."""
        pts = [m.pos_w.reshape(-1, 3) for layer in self.layers for m in layer.meshes if m.role != "table"]
        pts += [s.points_w.reshape(-1, 3) for layer in self.layers for s in layer.skeletons]
        pts += [f.pos_w.reshape(-1, 3) for layer in self.layers for f in layer.frames]
        pts += [layer.offset_w[None] for layer in self.layers]
        allp = np.concatenate(pts)
        return allp.min(axis=0), allp.max(axis=0)

    def meshes_by_role(self, role: str) -> list[MeshTrack]:
        return [m for layer in self.layers for m in layer.meshes if m.role == role]


# ---------------------------------------------------------------------------
# Shared builders
# ---------------------------------------------------------------------------


_GEOMETRY_CACHE: dict[str, Geometry] = {}


def part_geometry(part: PartSpec) -> Geometry:
    """The (shared) geometry of an object part's primitive."""
    key = f"part/{part.shape}/" + ",".join(f"{s:.5f}" for s in part.size)
    if key not in _GEOMETRY_CACHE:
        verts, faces = primitive_mesh(part.shape, part.size)
        _GEOMETRY_CACHE[key] = Geometry(key, verts, faces, part.shape, tuple(float(s) for s in part.size))
    return _GEOMETRY_CACHE[key]


def box_geometry(half: tuple[float, float, float]) -> Geometry:
    key = "box/" + ",".join(f"{s:.5f}" for s in half)
    if key not in _GEOMETRY_CACHE:
        verts, faces = box_mesh(half)
        _GEOMETRY_CACHE[key] = Geometry(key, verts, faces, "box", tuple(float(s) for s in half))
    return _GEOMETRY_CACHE[key]


def cone_geometry(mu: float = DISPLAY_MU, height: float = CONE_HEIGHT) -> Geometry:
    key = f"cone/{mu:.4f},{height:.4f}"
    if key not in _GEOMETRY_CACHE:
        verts, faces = cone_mesh(mu, height)
        _GEOMETRY_CACHE[key] = Geometry(key, verts, faces, "cone", (mu, height))
    return _GEOMETRY_CACHE[key]


def object_tracks(
    prefix: str,
    parts: tuple[PartSpec, ...],
    part_pos_w: np.ndarray,
    part_quat_w: np.ndarray,
    offset_w: np.ndarray,
    reference: bool = False,
) -> tuple[MeshTrack, ...]:
    """Mesh tracks of K parts from `part_pos_w (T, K, 3)`, `part_quat_w (T, K, 4)`."""
    out = []
    for k, part in enumerate(parts):
        out.append(
            MeshTrack(
                name=f"{prefix}/{'object_ref' if reference else 'object'}/{k}_{part.name}",
                geometry=part_geometry(part),
                rgb=tuple(float(c) for c in part.rgba[:3]),
                opacity=REF_OPACITY if reference else 1.0,
                pos_w=np.asarray(part_pos_w[:, k], dtype=np.float64) + offset_w,
                quat_w=np.asarray(part_quat_w[:, k], dtype=np.float64),
                role="object_ref" if reference else "object",
            )
        )
    return tuple(out)


def table_tracks(prefix: str, table, offset_w: np.ndarray) -> tuple[MeshTrack, ...]:
    """A static table (`wbm.sim.scene.TableSpec`): top slab and four legs."""
    cx, cy = table.center_xy
    hx, hy = table.half_size_xy
    top = MeshTrack(
        name=f"{prefix}/table/top",
        geometry=box_geometry((hx, hy, table.thickness / 2.0)),
        rgb=TABLE_RGB,
        opacity=1.0,
        pos_w=np.array([[cx, cy, table.height - table.thickness / 2.0]]) + offset_w,
        quat_w=np.array([[1.0, 0.0, 0.0, 0.0]]),
        role="table",
    )
    leg_half = (table.height - table.thickness) / 2.0
    legs = []
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        legs.append(
            MeshTrack(
                name=f"{prefix}/table/leg{i}",
                geometry=box_geometry((0.02, 0.02, leg_half)),
                rgb=tuple(0.8 * c for c in TABLE_RGB),
                opacity=1.0,
                pos_w=np.array([[cx + sx * (hx - 0.03), cy + sy * (hy - 0.03), leg_half]]) + offset_w,
                quat_w=np.array([[1.0, 0.0, 0.0, 0.0]]),
                role="table",
            )
        )
    return (top, *legs)


def robot_tracks(prefix: str, robot: str, qpos: np.ndarray, offset_w: np.ndarray, reference: bool = False) -> tuple[MeshTrack, ...]:
    """Mesh tracks of every drawn geom of `robot` at `qpos (T, nq)` (`robot_geoms.viewer_model`)."""
    rg = robot_geoms(robot)
    pos, quat = geom_poses(robot, qpos)  # (T, G, 3), (T, G, 4)
    role = "robot_ref" if reference else "robot"
    out = []
    for g, geom in enumerate(rg.geoms):
        out.append(
            MeshTrack(
                name=f"{prefix}/{role}/{g}_{rg.body_names[g]}",
                geometry=geom,
                rgb=tuple(float(c) for c in rg.rgba[g, :3]),
                opacity=REF_OPACITY if reference else 1.0,
                pos_w=pos[:, g] + offset_w,
                quat_w=quat[:, g],
                role=role,
            )
        )
    return tuple(out)


def footstep_tracks(prefix: str, footsteps: Sequence[dict], world_pos: np.ndarray, world_quat: np.ndarray,
                    offset_w: np.ndarray) -> tuple[MeshTrack, ...]:
    """Static footprints where a plan's footsteps land (`motion.meta["footsteps"]`, `Footstep.to_json` dicts in
    the robot frame), moved into the world by the robot frame's pose `world_pos (3,)`, `world_quat (4,)` wxyz."""
    out = []
    for i, d in enumerate(footsteps):
        try:
            step = Footstep.from_json(d)
        except (KeyError, TypeError, ValueError) as e:
            raise ViewerInputError(f"footstep {i} of the motion meta: expected side/t_lift/t_land/start/end/clearance ({e})") from e
        x, y, yaw = step.end
        centre = np.array([x + SOLE_CENTRE_X * math.cos(yaw), y + SOLE_CENTRE_X * math.sin(yaw), FOOTPRINT_HALF[2]])
        quat = np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])
        out.append(MeshTrack(
            name=f"{prefix}/footstep/{i}_{'LR'[step.side]}",
            geometry=box_geometry(FOOTPRINT_HALF),
            rgb=FOOTSTEP_RGB[step.side],
            opacity=0.8,
            pos_w=(np.asarray(world_pos) + quat_rotate(world_quat, centre) + offset_w)[None],
            quat_w=quat_mul(np.asarray(world_quat, dtype=np.float64), quat)[None],
            role="footstep",
        ))
    return tuple(out)


def human_skeleton(prefix: str, keypoints_w: np.ndarray, offset_w: np.ndarray) -> SkeletonTrack:
    """Both hands' MANO skeletons from `keypoints_w (T, 2, 21, 3)`."""
    T = keypoints_w.shape[0]
    bones = np.array([(a + 21 * h, b + 21 * h) for h in range(2) for a, b in MANO_BONES], dtype=np.int64)
    rgb = np.array([HAND_RGB[h] for h in range(2) for _ in MANO_BONES])
    return SkeletonTrack(f"{prefix}/hands", np.asarray(keypoints_w, np.float64).reshape(T, 42, 3) + offset_w, bones, rgb)


TRAIL_POINTS = 120  # per hand: a 4 s trajectory at 30 fps whole, a longer one every k-th frame


def target_trails(prefix: str, target_pos_w: np.ndarray, known: np.ndarray | None, offset_w: np.ndarray) -> SkeletonTrack:
    """The path of each hand's wrist targets `(T, 2, 3)` over the whole plan, as one static polyline per hand
    (a 1-frame skeleton, held on every frame; at most `TRAIL_POINTS` points per hand) with gaps where the
    targets were not given (`known (T, 2)`): the target frames themselves sit inside the robot's hands."""
    T = target_pos_w.shape[0]
    every = max(1, -(-T // TRAIL_POINTS))
    idx = np.unique(np.r_[np.arange(0, T, every), T - 1])  # (P,)
    known = np.ones((T, 2), dtype=bool) if known is None else np.asarray(known, dtype=bool)
    # a segment is drawn when every frame it spans was given
    given_run = np.array([[known[a:b + 1, h].all() for a, b in zip(idx[:-1], idx[1:])] for h in range(2)])  # (2, P-1)
    P = len(idx)
    bones = np.array([(h * P + i, h * P + i + 1) for h in range(2) for i in range(P - 1) if given_run[h, i]],
                     dtype=np.int64).reshape(-1, 2)
    rgb = np.array([HAND_RGB[int(a >= P)] for a, _ in bones]).reshape(-1, 3)
    pts = np.concatenate([target_pos_w[idx, 0], target_pos_w[idx, 1]])[None] + offset_w  # (1, 2P, 3)
    return SkeletonTrack(f"{prefix}/target_trails", np.asarray(pts, np.float64), bones, rgb)


def demo_contacts_w(demo) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A demo's contacts in the world, flattened over (hand, part, slot):
    `pos (T, 2*K*C, 3)`, `normal (T, 2*K*C, 3)` (into the object), `mask (T, 2*K*C)`."""
    T, _, K, C = demo.contact_mask.shape
    part_pos = np.broadcast_to(demo.object_pos[:, None, :, None, :], (T, 2, K, C, 3))
    part_quat = np.broadcast_to(demo.object_quat[:, None, :, None, :], (T, 2, K, C, 4))
    pos = part_pos + quat_rotate(part_quat, demo.contact_pos)
    normal = quat_rotate(part_quat, demo.contact_normal)
    return pos.reshape(T, -1, 3), normal.reshape(T, -1, 3), demo.contact_mask.reshape(T, -1)


# ---------------------------------------------------------------------------
# Per format
# ---------------------------------------------------------------------------


def read_format(path: str | os.PathLike) -> str:
    """The kind of a file the viewer shows: the `format` field of an npz (one of `FORMATS`), or
    `MOTION_CSV` for a G1 motion CSV (LAFAN1 or BONES-SEED layout); `ViewerInputError` otherwise."""
    path = pathlib.Path(path)
    hand_traj = f"{path}: a hand trajectory has no robot to show; plan it (`wbm plan {path}`) and view the plan"
    if path.suffix.lower() == ".csv" and path.is_file():
        if is_hand_traj_csv(path):
            raise ViewerInputError(hand_traj)
        return MOTION_CSV
    try:
        return npz_format(path, FORMATS, ViewerInputError, wanted=VIEWABLE)
    except ViewerInputError:
        if path.is_file() and npz_format(path, (HAND_TRAJ_FORMAT,) + FORMATS, ViewerInputError, wanted=VIEWABLE) == HAND_TRAJ_FORMAT:
            raise ViewerInputError(hand_traj) from None
        raise


def _table_from(metadata: dict[str, Any]):
    """A `TableSpec` from file metadata: `table` (TableSpec fields) or `table_height`."""
    table = metadata.get("table")
    if isinstance(table, dict):
        fields = {f.name for f in dataclasses.fields(TableSpec)}
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items() if k in fields}
        return TableSpec(**kw)
    height = metadata.get("table_height")
    return None if height is None else TableSpec(height=float(height))


def demo_layers(path: pathlib.Path, offset_w: np.ndarray, prefix: str, demo=None) -> list[Layer]:
    demo = load_demo(path) if demo is None else demo
    meshes = list(object_tracks(prefix, demo.parts(), demo.object_pos, demo.object_quat, offset_w))
    table = _table_from(demo.metadata)
    if table is not None:
        meshes += table_tracks(prefix, table, offset_w)
    pos, normal, mask = demo_contacts_w(demo)
    counts = demo.contact_mask.reshape(demo.num_frames, 2, -1).sum(axis=-1)  # (T, 2)
    frames = FrameTrack(f"{prefix}/human_wrists", demo.wrist_pos + offset_w, demo.wrist_quat, 0.05, "human_wrist")
    layer = Layer(
        label=path.name,
        kind="demo",
        fps=float(demo.fps),
        num_frames=demo.num_frames,
        offset_w=offset_w,
        meshes=tuple(meshes),
        skeletons=(human_skeleton(prefix, demo.keypoints, offset_w),),
        contacts=(ContactTrack(f"{prefix}/contacts", pos + offset_w, normal, mask, HUMAN_RGB, "human"),),
        frames=(frames,),
        metrics={"contacts left": counts[:, 0].astype(np.float64), "contacts right": counts[:, 1].astype(np.float64)},
        info={"task": demo.metadata.get("task", ""), "dataset": demo.dataset, "source": demo.source},
    )
    return [layer]


def motion_layers(path: pathlib.Path, offset_w: np.ndarray, prefix: str) -> list[Layer]:
    """A motion.npz, or a G1 motion CSV in the LAFAN1 or BONES-SEED layout (read as is, at its own fps)."""
    motion = load_motion_any(path)
    qpos = motion_qpos(motion, viewer_model("g1_dex3"))
    return [
        Layer(
            label=path.name,
            kind="motion",
            fps=float(motion.fps),
            num_frames=motion.num_frames,
            offset_w=offset_w,
            meshes=robot_tracks(prefix, "g1_dex3", qpos, offset_w)
            + footstep_tracks(prefix, motion.meta.get("footsteps", []), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), offset_w),
            info={k: v for k, v in dict(motion.meta).items() if isinstance(v, (str, int, float))},
        )
    ]


def _find_demo(plan_path: pathlib.Path, demo_path: str) -> pathlib.Path | None:
    """The demo a plan came from (as stored, else beside the plan); None when there is none: a plan of a hand
    trajectory or a G1 clip has no objects to show."""
    if not demo_path or pathlib.Path(demo_path).suffix.lower() != ".npz":
        return None
    for candidate in (pathlib.Path(demo_path), plan_path.parent / pathlib.Path(demo_path).name):
        if candidate.is_file():
            try:
                if npz_format(candidate, "wbm.demo") == "wbm.demo":
                    return candidate
            except ValueError:
                return None
    return None


def plan_layers(path: pathlib.Path, offset_w: np.ndarray, prefix: str) -> list[Layer]:
    """The plan's robot in the demo's world (its `world_from_robot` pose), the wrist
    targets it was planned from and the achieved wrists; the demo's objects and
    hands when its file is found (as stored, else beside the plan)."""
    import dataclasses as dc

    plan = load_plan(path)
    wp, wq = plan.world_from_robot_pos, plan.world_from_robot_quat
    m = plan.motion
    motion_w = dc.replace(m, root_pos=wp + quat_rotate(wq, m.root_pos), root_quat=quat_mul(np.broadcast_to(wq, m.root_quat.shape), m.root_quat))
    model = viewer_model("g1_dex3")
    meshes = list(robot_tracks(prefix, "g1_dex3", motion_qpos(motion_w, model), offset_w))
    meshes += footstep_tracks(prefix, m.meta.get("footsteps", []), wp, wq, offset_w)
    target_pos_w = wp + quat_rotate(wq, plan.target_pos)
    target_quat_w = quat_mul(np.broadcast_to(wq, plan.target_quat.shape), plan.target_quat)
    achieved_pos, achieved_quat = body_poses(motion_w, plan.target_frames, model)
    frames = [
        FrameTrack(f"{prefix}/wrist_targets", target_pos_w + offset_w, target_quat_w, 0.1, "wrist_target",
                   visible=plan.target_known),
        FrameTrack(f"{prefix}/wrists", achieved_pos + offset_w, achieved_quat, 0.05, "wrist"),
    ]
    skeletons: tuple[SkeletonTrack, ...] = ()
    info: dict[str, Any] = {"planner": plan.planner, "hand_reference": plan.hand_reference, "demo": plan.demo_path}
    source = plan.planner_settings.get("input")
    if source in ("hand_traj", "motion"):  # planned from wrists alone: no demo, no objects; the targets' path instead
        del info["demo"]
        info["planned from"] = f"{plan.demo_path} ({'hand trajectory' if source == 'hand_traj' else 'G1 motion'})"
        skeletons = (target_trails(prefix, target_pos_w, plan.target_known, offset_w),)
    demo_file = _find_demo(path, plan.demo_path)
    if demo_file is not None:
        demo = load_demo(demo_file)
        if demo.num_frames == m.num_frames:
            meshes += object_tracks(prefix, demo.parts(), demo.object_pos, demo.object_quat, offset_w)
            skeletons = (human_skeleton(prefix, demo.keypoints, offset_w),)
        table = _table_from(demo.metadata)
        if table is not None:
            meshes += table_tracks(prefix, table, offset_w)
    elif "demo" in info:
        info["demo"] = f"{plan.demo_path} (not found: objects not shown)"
    metrics = {
        "wrist pos err left (mm)": 1e3 * plan.wrist_pos_err[:, 0],
        "wrist pos err right (mm)": 1e3 * plan.wrist_pos_err[:, 1],
        "wrist rot err left (deg)": np.degrees(plan.wrist_rot_err[:, 0]),
        "wrist rot err right (deg)": np.degrees(plan.wrist_rot_err[:, 1]),
        "unreachable": plan.unreachable.astype(np.float64),
    }
    return [
        Layer(
            label=path.name,
            kind="plan",
            fps=float(m.fps),
            num_frames=m.num_frames,
            offset_w=offset_w,
            meshes=tuple(meshes),
            skeletons=skeletons,
            frames=tuple(frames),
            metrics=metrics,
            info=info,
        )
    ]


def _rollout_table(path: pathlib.Path, metadata: dict[str, Any]):
    """The table of a rollout: from its metadata, else from the demo it names (residual rollouts
    written before they recorded the table), else None."""
    table = _table_from(metadata)
    if table is None and isinstance(metadata.get("demo"), str):
        demo_path = _find_demo(path, metadata["demo"])
        if demo_path is not None:
            table = _table_from(load_demo(demo_path).metadata)
    return table


def rollout_layers(path: pathlib.Path, offset_w: np.ndarray, prefix: str, spacing_w: np.ndarray) -> list[Layer]:
    """One layer per episode, each `spacing_w` further along."""
    r = load_rollout(path)
    objects: tuple[ObjectSpec, ...] = objects_from_json(r.objects_json, where=f"{path}: field 'objects'")
    parts = tuple(p for o in objects for p in o.parts)
    table = _rollout_table(path, r.metadata)
    layers = []
    for e in range(r.num_episodes):
        off = offset_w + e * spacing_w
        pre = f"{prefix}e{e}"
        qpos = robot_qpos(r.robot, r.base_names, r.base_pos[e], r.base_quat[e], r.joint_names, r.joint_pos[e], str(path))
        meshes = list(robot_tracks(pre, r.robot, qpos, off))
        if r.ref_joint_pos is not None and r.ref_base_pos is not None and r.ref_base_quat is not None:
            ref_q = robot_qpos(r.robot, r.base_names, r.ref_base_pos[e], r.ref_base_quat[e], r.joint_names, r.ref_joint_pos[e], str(path))
            meshes += robot_tracks(pre, r.robot, ref_q, off, reference=True)
        if r.object_pos is not None and r.object_quat is not None:
            if r.object_pos.shape[2] != len(parts):
                raise ViewerInputError(f"{path}: field 'object_pos' has {r.object_pos.shape[2]} parts, 'objects' describes {len(parts)}")
            meshes += object_tracks(pre, parts, r.object_pos[e], r.object_quat[e], off)
        if r.ref_object_pos is not None and r.ref_object_quat is not None:
            meshes += object_tracks(pre, parts, r.ref_object_pos[e], r.ref_object_quat[e], off, reference=True)
        if table is not None:
            meshes += table_tracks(pre, table, off)
        contacts: tuple[ContactTrack, ...] = ()
        if r.contact_mask is not None:
            T = r.num_frames
            contacts = (
                ContactTrack(
                    f"{pre}/contacts",
                    np.asarray(r.contact_pos_w[e], np.float64).reshape(T, -1, 3) + off,
                    np.asarray(r.contact_normal_w[e], np.float64).reshape(T, -1, 3),
                    np.asarray(r.contact_mask[e], bool).reshape(T, -1),
                    ROBOT_RGB,
                    "robot",
                ),
            )
        label = path.name if r.num_episodes == 1 else f"{path.name} · episode {e}"
        info = {"robot": r.robot, "simulator": r.simulator, **{k: v for k, v in r.summary.items() if isinstance(v, (str, int, float, bool))}}
        layers.append(
            Layer(
                label=label,
                kind="rollout",
                fps=float(r.fps),
                num_frames=r.num_frames,
                offset_w=off,
                meshes=tuple(meshes),
                contacts=contacts,
                metrics={name: np.asarray(v[e], np.float64) for name, v in r.metrics.items()},
                info=info,
            )
        )
    return layers


def hand_ref_paths(demo_path: pathlib.Path) -> list[pathlib.Path]:
    """Retargeted hand references written beside a demo (`<demo>.<robot>_ref.npz`, `wbm.demo.retarget.ref_path`)."""
    return [ref_path(demo_path, robot) for robot in sorted(ROBOTS) if ref_path(demo_path, robot).is_file()]


def hand_ref_tracks(prefix: str, ref, offset_w: np.ndarray) -> tuple[MeshTrack, ...]:
    """The robot hands of a `wbm.demo.retarget.HandRef`, each side's geoms re-rooted at its wrist.

    Forward kinematics of the robot model with the reference's finger joints
    gives every hand geom relative to its base body; the base body is then put
    where the reference's wrist is: `geom_w = wrist_ref * base_w^-1 * geom_w`.
    (The Dex3 hands are the G1's hand subtrees, so no separate model is needed.)
    """
    import mujoco

    robot, bases = HAND_REF_MODELS[ref.robot]
    model = viewer_model(robot)
    T = ref.joint_pos.shape[0]
    names = ref.joint_names[0] + ref.joint_names[1]
    joints = np.concatenate([ref.joint_pos[:, 0], ref.joint_pos[:, 1]], axis=1)
    qpos = robot_qpos(robot, (), np.zeros((T, 0, 3)), np.zeros((T, 0, 4)), names, joints, f"hand reference ({ref.robot})")
    if robot == "g1_dex3":  # the arms at the standing pose; only the hand subtrees are drawn
        from robots.g1_dex3.model import stand_qpos

        body_q = stand_qpos(model)
        hand_cols = [model.jnt_qposadr[model.joint(j).id] for j in g1c.HAND_JOINTS]
        qpos = np.where(np.isin(np.arange(model.nq), hand_cols)[None], qpos, body_q[None])
    geom_pos, geom_quat = geom_poses(robot, qpos)  # (T, G, 3), (T, G, 4)
    base_pos, base_quat = body_poses_at(robot, qpos, bases)  # (T, 2, 3), (T, 2, 4)
    # The reference's base frame -> the base body's frame (a site on it for the Sharpa).
    hands = ROBOTS[ref.robot]()
    rg = robot_geoms(robot)
    out = []
    for side, (side_name, base) in enumerate(zip(("left", "right"), bases)):
        frame = hands.base_frame[side_name]
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
        off_pos, off_quat = (model.site_pos[sid], model.site_quat[sid]) if sid >= 0 else (np.zeros(3), np.array([1.0, 0, 0, 0]))
        ref_pos = np.asarray(ref.wrist_pos[:, side], np.float64)
        ref_quat = np.asarray(ref.wrist_quat[:, side], np.float64)
        body_quat_w = quat_mul(ref_quat, quat_conj(off_quat))  # (T, 4): base body = frame * offset^-1
        body_pos_w = ref_pos - quat_rotate(body_quat_w, np.broadcast_to(off_pos, ref_pos.shape))
        inv_q = quat_conj(base_quat[:, side])
        for g in subtree_geoms(robot, base):
            rel_pos = quat_rotate(inv_q, geom_pos[:, g] - base_pos[:, side])
            rel_quat = quat_mul(inv_q, geom_quat[:, g])
            out.append(
                MeshTrack(
                    name=f"{prefix}/hand_robot/{g}_{rg.body_names[g]}",
                    geometry=rg.geoms[g],
                    rgb=tuple(float(c) for c in rg.rgba[g, :3]),
                    opacity=1.0,
                    pos_w=body_pos_w + quat_rotate(body_quat_w, rel_pos) + offset_w,
                    quat_w=quat_mul(body_quat_w, rel_quat),
                    role="hand_robot",
                )
            )
    return tuple(out)


def hand_ref_layers(path: pathlib.Path, offset_w: np.ndarray, prefix: str, demo=None) -> list[Layer]:
    """A retargeted hand reference: the robot hands with the demo's objects and human hands
    (the demo as given, else the reference's `demo` field, else `<stem>.npz` beside it)."""
    ref = load_hand_ref(path)
    meshes = list(hand_ref_tracks(prefix, ref, offset_w))
    skeletons: tuple[SkeletonTrack, ...] = ()
    info: dict[str, Any] = {"robot": ref.robot, "scale": float(ref.scale), "demo": ref.demo}
    if demo is None:
        for candidate in (pathlib.Path(ref.demo) if ref.demo else None, path.with_name(path.name.split(".")[0] + ".npz")):
            if candidate is not None and candidate.is_file() and candidate.resolve() != path.resolve():
                demo = load_demo(candidate)
                break
    if demo is not None and demo.num_frames == ref.joint_pos.shape[0]:
        meshes += object_tracks(prefix, demo.parts(), demo.object_pos, demo.object_quat, offset_w)
        table = _table_from(demo.metadata)
        if table is not None:
            meshes += table_tracks(prefix, table, offset_w)
        skeletons = (human_skeleton(prefix, demo.keypoints, offset_w),)
    else:
        info["demo"] = f"{ref.demo} (not found or of another length: objects not shown)"
    tip_err = 1e3 * np.asarray(ref.fingertip_error, np.float64).mean(axis=-1)  # (T, 2) mm, mean over fingertips
    wrist_err = 1e3 * np.asarray(ref.wrist_error, np.float64)  # (T, 2) mm
    return [
        Layer(
            label=path.name,
            kind="hand_ref",
            fps=float(ref.fps),
            num_frames=int(ref.joint_pos.shape[0]),
            offset_w=offset_w,
            meshes=tuple(meshes),
            skeletons=skeletons,
            frames=(FrameTrack(f"{prefix}/wrist_targets", np.asarray(ref.wrist_target_pos, np.float64) + offset_w, np.asarray(ref.wrist_target_quat, np.float64), 0.06, "wrist_target"),),
            metrics={
                "fingertip err left (mm)": tip_err[:, 0],
                "fingertip err right (mm)": tip_err[:, 1],
                "wrist err left (mm)": wrist_err[:, 0],
                "wrist err right (mm)": wrist_err[:, 1],
            },
            info=info,
        )
    ]


def file_layers(
    path: str | os.PathLike, offset_w: np.ndarray, prefix: str, spacing_w: np.ndarray, hand_refs: bool = True
) -> list[Layer]:
    """The layers of one file (dispatch on its format field); a demo's hand
    references beside it follow it, each `spacing_w` further, when `hand_refs`."""
    path = pathlib.Path(path)
    fmt = read_format(path)
    offset_w = np.asarray(offset_w, dtype=np.float64)
    if fmt == "wbm.demo":
        demo = load_demo(path)
        layers = demo_layers(path, offset_w, prefix, demo=demo)
        if hand_refs:
            skipped = []
            for ref in hand_ref_paths(path):
                # Found, not asked for: a reference that does not load is reported, not fatal.
                try:
                    layers += hand_ref_layers(ref, offset_w + len(layers) * spacing_w, f"{prefix}r{len(layers)}", demo=demo)
                except ValueError as e:
                    skipped.append(str(e))
            if skipped:
                layers[0] = dataclasses.replace(layers[0], info={**layers[0].info, "skipped hand references": skipped})
        return layers
    if fmt == "wbm.hand_ref":
        return hand_ref_layers(path, offset_w, prefix)
    if fmt in ("wbm.motion", MOTION_CSV):
        return motion_layers(path, offset_w, prefix)
    if fmt == "wbm.plan":
        return plan_layers(path, offset_w, prefix)
    return rollout_layers(path, offset_w, prefix, spacing_w)


def build_scene_graph(paths, spacing: float = DEFAULT_SPACING, hand_refs: bool = True) -> SceneGraph:
    """Layers of every file, side by side: layer i is offset by `i * spacing` along y.

    `hand_refs`: also show the retargeted hand references found beside each demo.
    """
    paths = [pathlib.Path(p) for p in paths]
    if not paths:
        raise ViewerInputError(f"no files given: expected one or more of {VIEWABLE.removeprefix('a ')}")
    step = np.array([0.0, float(spacing), 0.0])
    layers: list[Layer] = []
    for path in paths:
        layers += file_layers(path, len(layers) * step, f"/L{len(layers)}", step, hand_refs=hand_refs)
    return SceneGraph(tuple(layers))


def info_json(layer: Layer) -> str:
    return json.dumps(layer.info, indent=1, sort_keys=True, default=str)
