"""The reference a residual policy tracks: a demo and its retargeted Sharpa hands on the control grid.

`load_sharpa_reference(demo_path, control_hz, playback_speed=...)` reads
`demo.npz` and `<demo>.sharpa_ref.npz`, resamples both to the control grid
(positions and joint angles linearly, rotations by slerp, contacts and the
interaction mask from the nearest frame: `wbm.demo.format.resample_demo`) and
precomputes, once per demo, what the reward needs from the human side:

* the per-part basis `(K, B, 6)` (512 plain normalized standard normal
  directions, fixed seed: human and robot share it). As in the release, the
  part's bounding radius `rc` enters only through the wrench columns
  `[f ; p x f / rc]`, never the basis (its sampler is called with rc = 1): a
  basis whose torque half is also divided by rc is mostly torque (mean force
  share of |b|^2 0.06 on box_lift instead of 0.5) and scores the human's own
  contacts with every normal flipped at CWS 0.72 (this basis: < 0.4, pinned by
  `tests/residual/test_residual_contact_reward.py`);
* the human support `(T, H, K, B)`: the friction-cone wrenches of every human
  contact (mu 0.1, 8 edges + the normal, `[f ; p x f / rc]`) projected on the
  basis (the env keeps it as one device array).

Frame `t` of the reference is at time `t * playback_speed / control_hz` of the
demo: at the release's 0.5x speed each control step advances the demo by half
a control period (the demo is resampled at `control_hz / playback_speed`).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from robots.sharpa import constants as sc
from wbm.demo.format import load_demo, resample_demo
from wbm.demo.retarget import load_hand_ref, ref_path
from wbm.errors import WbmError
from wbm.geometry.kinematics import root_part_indices
from wbm.geometry.spec import ObjectSpec
from wbm.math.interp import resample_linear, resample_quat
from wbm.rewards.wrench import primitive_wrenches, sample_basis, support
from wbm.sim.scene import SceneSpec, TableSpec


class ReferenceError(WbmError, ValueError):
    """The demo and its hand reference do not fit together (names the files and fields)."""


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectReference:
    """The robot-independent part of a residual reference: the demo's objects and human contacts on the control grid.

    numpy; T frames, H = 2 hands, K parts, O objects, A hinges, Ch human contact slots.

    Attributes:
      demo_path: the demo file.
      fps: the control rate (frames per second of every array here).
      playback_speed: demo seconds per reference second (0.5: the demo is played at half speed).
      objects: the demo's objects; `part_rc (K,)` their parts' bounding radii (m), `part_mass (K,)` kg.
      part_pos_w, part_quat_w: `(T, K, 3)`, `(T, K, 4)` object part poses.
      root_parts: `(O,)` flat part index of each object's root.
      articulation: `(T, A)` hinge angles (rad), A may be 0.
      interaction: `(T,)` bool, frames where the objects interact (all False without a mask).
      contact_pos_p, contact_normal_p: `(T, 2, K, Ch, 3)` human contacts in part frames; contact_mask `(T, 2, K, Ch)`.
      basis: `(K, B, 6)` unit directions per part.
      sigma_h: `(T, 2, K, B)` human support per frame.
      table_height: table top (m) from the demo's metadata, or None.
    """

    demo_path: str
    fps: float
    playback_speed: float
    objects: tuple[ObjectSpec, ...]
    part_rc: np.ndarray
    part_mass: np.ndarray
    part_pos_w: np.ndarray
    part_quat_w: np.ndarray
    root_parts: np.ndarray
    articulation: np.ndarray
    interaction: np.ndarray
    contact_pos_p: np.ndarray
    contact_normal_p: np.ndarray
    contact_mask: np.ndarray
    basis: np.ndarray
    sigma_h: np.ndarray
    table_height: float | None

    @property
    def num_frames(self) -> int:
        return int(self.part_pos_w.shape[0])

    @property
    def num_parts(self) -> int:
        return int(self.part_pos_w.shape[1])

    @property
    def num_objects(self) -> int:
        return len(self.objects)

    @property
    def num_hinges(self) -> int:
        return int(self.articulation.shape[1])

    def scene_spec(self, robot: str):
        """The scene of this reference: `robot` (a `wbm.sim.scene` robot name), the objects at frame 0, the table."""
        poses = tuple(
            tuple(float(x) for x in np.concatenate([self.part_pos_w[0, r], self.part_quat_w[0, r]])) for r in self.root_parts
        )
        table = None if self.table_height is None else TableSpec(height=float(self.table_height))
        return SceneSpec(robot=robot, objects=self.objects, table=table, object_poses=poses)


@dataclasses.dataclass(frozen=True, eq=False)
class SharpaReference(ObjectReference):
    """A demo and its retargeted Sharpa hands on the control grid (`ObjectReference` plus the hands).

    Attributes:
      wrist_pos_w, wrist_quat_w: `(T, 2, 3)`, `(T, 2, 4)` retargeted palm poses (the palm body frame).
      joint_pos: `(T, 2, 22)` retargeted finger joints.
    """

    wrist_pos_w: np.ndarray
    wrist_quat_w: np.ndarray
    joint_pos: np.ndarray


def human_support(points_p, normals_p, mask, basis, part_rc, mu: float, num_edges: int) -> np.ndarray:
    """`(T, H, K, B)` support of the human contacts.

    Args:
      points_p, normals_p: `(T, H, K, C, 3)` in part frames; mask `(T, H, K, C)`.
      basis: `(K, B, 6)`; part_rc: `(K,)`.
    """
    import jax

    basis = np.asarray(basis, np.float32)
    rc = np.asarray(part_rc, np.float32)

    def frame(p, n, m):  # (H, K, C, ...) -> (H, K, B)
        w, wm = primitive_wrenches(p, n, m, mu, num_edges, rc)
        return support(basis, w, wm)

    sig = jax.jit(jax.vmap(frame))(
        np.asarray(points_p, np.float32), np.asarray(normals_p, np.float32), np.asarray(mask, bool)
    )
    return np.asarray(sig)


def load_sharpa_reference(
    demo_path: str | pathlib.Path,
    control_hz: float,
    *,
    playback_speed: float = 1.0,
    num_directions: int = 512,
    mu: float = 0.1,
    num_edges: int = 8,
    basis_seed: int = 0,
) -> SharpaReference:
    """Read a demo and its Sharpa hand reference and put both on the control grid (module docstring)."""
    demo_path = pathlib.Path(demo_path)
    if not (np.isfinite(playback_speed) and playback_speed > 0):
        raise ReferenceError(f"{demo_path}: playback_speed is {playback_speed!r}, expected a finite number > 0")
    demo = load_demo(demo_path)
    rpath = ref_path(demo_path, "sharpa")
    if not rpath.is_file():
        raise ReferenceError(
            f"{demo_path}: no Sharpa hand reference at {rpath}; retarget it first (`wbm data retarget {demo_path} --robot sharpa`)"
        )
    ref = load_hand_ref(rpath)
    if ref.robot != "sharpa":
        raise ReferenceError(f"{rpath}: field 'robot' is {ref.robot!r}, expected 'sharpa'")
    if ref.wrist_pos.shape[0] != demo.num_frames or abs(ref.fps - demo.fps) > 1e-6:
        raise ReferenceError(
            f"{rpath}: {ref.wrist_pos.shape[0]} frames at {ref.fps} fps, but {demo_path} has "
            f"{demo.num_frames} at {demo.fps}; retarget the demo again"
        )
    for h, side in enumerate(sc.SIDES):
        if tuple(ref.joint_names[h]) != tuple(sc.JOINT_NAMES[side]):
            raise ReferenceError(
                f"{rpath}: field 'joint_names' of the {side} hand is not robots.sharpa JOINT_NAMES[{side!r}] in order"
            )
    fps_in = demo.fps
    grid_hz = control_hz / playback_speed  # demo frames per demo second on the control grid
    d = resample_demo(demo, grid_hz)
    T = d.num_frames
    if T < 3:
        raise ReferenceError(
            f"{demo_path}: {demo.duration:.2f} s gives {T} frames at {control_hz} Hz and {playback_speed}x speed; expected at least 3"
        )
    wrist_pos = resample_linear(np.asarray(ref.wrist_pos, np.float64), fps_in, grid_hz)
    wrist_quat = resample_quat(np.asarray(ref.wrist_quat, np.float64), fps_in, grid_hz)
    joint_pos = resample_linear(np.asarray(ref.joint_pos, np.float64), fps_in, grid_hz)
    if wrist_pos.shape[0] != T:
        raise ReferenceError(f"{rpath}: resampled to {wrist_pos.shape[0]} frames, the demo to {T}")
    objects = object_reference_fields(
        d, control_hz, playback_speed, num_directions=num_directions, mu=mu, num_edges=num_edges, basis_seed=basis_seed
    )
    return SharpaReference(
        demo_path=str(demo_path),
        **objects,
        wrist_pos_w=wrist_pos.astype(np.float32),
        wrist_quat_w=wrist_quat.astype(np.float32),
        joint_pos=joint_pos.astype(np.float32),
    )


def object_reference_fields(
    d,
    control_hz: float,
    playback_speed: float = 1.0,
    *,
    num_directions: int = 512,
    mu: float = 0.1,
    num_edges: int = 8,
    basis_seed: int = 0,
) -> dict:
    """The `ObjectReference` fields (but `demo_path`) of a demo already resampled to the control grid
    (`control_hz / playback_speed` demo frames per demo second). The basis is sampled with rc = 1, as every
    caller of the public release does: rc enters only through the wrench columns (module docstring)."""
    import jax

    T = d.num_frames
    parts = d.parts()
    rc = np.array([p.bounding_radius() for p in parts], np.float32)
    basis = np.asarray(sample_basis(jax.random.PRNGKey(basis_seed), num_directions, np.ones_like(rc)))  # (K, B, 6)
    sigma_h = human_support(d.contact_pos, d.contact_normal, d.contact_mask, basis, rc, mu, num_edges)  # (T, H, K, B)
    A = 0 if d.articulation is None else d.articulation.shape[1]
    return dict(
        fps=float(control_hz),
        playback_speed=float(playback_speed),
        objects=d.objects,
        part_rc=rc,
        part_mass=np.array([p.mass for p in parts], np.float32),
        part_pos_w=np.asarray(d.object_pos, np.float32),
        part_quat_w=np.asarray(d.object_quat, np.float32),
        root_parts=root_part_indices(d.objects),
        articulation=np.zeros((T, 0), np.float32) if A == 0 else np.asarray(d.articulation, np.float32),
        interaction=np.zeros(T, bool) if d.interaction is None else np.asarray(d.interaction, bool),
        contact_pos_p=np.asarray(d.contact_pos, np.float32),
        contact_normal_p=np.asarray(d.contact_normal, np.float32),
        contact_mask=np.asarray(d.contact_mask, bool),
        basis=basis.astype(np.float32),
        sigma_h=sigma_h.astype(np.float32),
        table_height=d.table_height,
    )
