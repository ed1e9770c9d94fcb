"""The versioned human demonstration file `demo.npz` (format "wbm.demo", version 1).

One file holds one demonstration: two human hands (left = 0, right = 1) as a
wrist pose and the 21 MANO keypoints, the world poses of the K rigid object
parts, the object geometry, and per-frame hand–object contacts in the part
frames. World frame z-up, SI units, wxyz quaternions, time-major arrays.

Keys of the npz (no object arrays; strings are 0-d unicode arrays):

| key | shape | dtype | |
|---|---|---|---|
| format, version | () | str, int | "wbm.demo", 1 |
| fps | () | float | > 0 |
| time | (T,) | float | optional; uniform at `fps` |
| wrist_pos, wrist_quat | (T,2,3), (T,2,4) | float | world |
| keypoints | (T,2,21,3) | float | MANO joint order, world |
| object_pos, object_quat | (T,K,3), (T,K,4) | float | per part, world |
| articulation | (T,A) | float | optional, hinge angles (rad) |
| objects | () | str | JSON list of `ObjectSpec` |
| contact_pos, contact_normal | (T,2,K,C,3) | float | part frame; normals into the object |
| contact_mask | (T,2,K,C) | bool | |
| contact_bone, contact_bone_frac | (C,2), (C,) | int, float | optional: slot c is the point `kp[a] + f (kp[b] - kp[a])` |
| interaction | (T,) | bool | optional, objects interact (multi-object tasks) |
| source, dataset, license | () | str | provenance |
| metadata | () | str | JSON object (e.g. `table_height`, task, seed) |
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from wbm.errors import WbmError
from wbm.fileio import atomic_savez, read_npz_of_format
from wbm.geometry.kinematics import flat_parts, num_hinges, object_part_poses, root_part_indices
from wbm.geometry.spec import GeometryError, ObjectSpec, objects_from_json, objects_to_json
from wbm.math import quat_slerp, resample_linear

FORMAT = "wbm.demo"
VERSION = 1
NUM_HANDS = 2
NUM_KEYPOINTS = 21
LEFT, RIGHT = 0, 1

# MANO joint order (21 keypoints): wrist, then 4 per finger from palm to tip.
MANO_KEYPOINTS = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)  # fmt: skip
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
FINGERTIPS = (4, 8, 12, 16, 20)  # keypoint index of each finger's tip

QUAT_TOL = 1e-3  # |norm - 1| allowed on stored quaternions (float32 storage)
NORMAL_TOL = 1e-2  # |norm - 1| allowed on contact normals where the mask is set
ARTICULATION_TOL_POS = 2e-3  # m: child part pose vs. root pose + hinge angle
ARTICULATION_TOL_ROT = 2e-2  # rad


class DemoFormatError(WbmError, ValueError):
    """A demo file or Demo object is malformed; the message names the file, field and expectation."""


@dataclasses.dataclass(frozen=True)
class Demo:
    """One human hand–object demonstration (in memory; see the module docstring for the file).

    T frames at `fps`, 2 hands (0 left, 1 right), K object parts (flat over
    objects), C contact slots per hand and part, A hinge angles.

    Attributes:
      fps: frames per second (> 0).
      wrist_pos: `(T, 2, 3)` wrist position, world.
      wrist_quat: `(T, 2, 4)` wrist orientation, world, wxyz. The wrist frame
        of the synthetic hands: x from the wrist to the middle MCP, z out of
        the back of the hand (palm normal = -z), y toward the thumb on the
        right hand and away from it on the left (both hands right-handed frames).
      keypoints: `(T, 2, 21, 3)` MANO keypoints (`MANO_KEYPOINTS`), world.
      object_pos: `(T, K, 3)` part frame origins, world.
      object_quat: `(T, K, 4)` part orientations, world, wxyz.
      objects: the objects; their parts flattened in order are the K parts.
      contact_pos: `(T, 2, K, C, 3)` contact points on the part surface, part frame.
      contact_normal: `(T, 2, K, C, 3)` unit normals into the object, part frame.
      contact_mask: `(T, 2, K, C)` bool, True where the slot holds a contact.
      articulation: `(T, A)` hinge angles (rad) in object, hinge order, or None (A = 0).
      interaction: `(T,)` bool, frames where objects interact (e.g. pouring), or None.
      contact_bone: `(C, 2)` keypoint pair of the hand bone a slot samples, or None.
      contact_bone_frac: `(C,)` position along that bone (0 at the first keypoint), or None.
      source: where the demonstration came from (program, capture rig, ...).
      dataset: data set name.
      license: license of the data.
      metadata: JSON-serializable extras (`table_height` in m, task name, seed, ...).
    """

    fps: float
    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    keypoints: np.ndarray
    object_pos: np.ndarray
    object_quat: np.ndarray
    objects: tuple[ObjectSpec, ...]
    contact_pos: np.ndarray
    contact_normal: np.ndarray
    contact_mask: np.ndarray
    articulation: np.ndarray | None = None
    interaction: np.ndarray | None = None
    contact_bone: np.ndarray | None = None
    contact_bone_frac: np.ndarray | None = None
    source: str = ""
    dataset: str = ""
    license: str = ""
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.wrist_pos.shape[0])

    @property
    def num_parts(self) -> int:
        return int(self.object_pos.shape[1])

    @property
    def num_slots(self) -> int:
        return int(self.contact_mask.shape[-1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    @property
    def table_height(self) -> float | None:
        """Table top height (m, world z) when the demo records one."""
        h = self.metadata.get("table_height")
        return None if h is None else float(h)

    def parts(self):
        """The K `PartSpec`s in flat order."""
        return flat_parts(self.objects)


_REQUIRED = (
    "format", "version", "fps", "wrist_pos", "wrist_quat", "keypoints", "object_pos", "object_quat",
    "objects", "contact_pos", "contact_normal", "contact_mask", "source", "dataset", "license",
)  # fmt: skip
_OPTIONAL = ("time", "articulation", "interaction", "contact_bone", "contact_bone_frac", "metadata")


def _err(where: str, field: str, msg: str) -> DemoFormatError:
    return DemoFormatError(f"{where}: field '{field}' {msg}")


def _check_array(where: str, field: str, x, shape: tuple, kind: str) -> np.ndarray:
    """Check ndim/shape (None = any size) and dtype kind ('f' float, 'b' bool, 'i' integer)."""
    if not isinstance(x, np.ndarray):
        raise _err(where, field, f"is a {type(x).__name__}, expected a numpy array of shape {_fmt(shape)}")
    if x.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, x.shape)):
        raise _err(where, field, f"has shape {x.shape}, expected {_fmt(shape)}")
    if kind == "f" and x.dtype.kind != "f":
        raise _err(where, field, f"has dtype {x.dtype}, expected a float dtype (float32 or float64)")
    if kind == "b" and x.dtype != np.bool_:
        raise _err(where, field, f"has dtype {x.dtype}, expected bool")
    if kind == "i" and x.dtype.kind not in "iu":
        raise _err(where, field, f"has dtype {x.dtype}, expected an integer dtype")
    if kind == "f" and not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise _err(where, field, f"has a non-finite value at index {tuple(int(i) for i in bad)}, expected finite values")
    return x


def _fmt(shape: tuple) -> str:
    inner = ", ".join(str(s) if s is not None else "?" for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def _check_unit(where: str, field: str, q: np.ndarray, tol: float, mask: np.ndarray | None = None) -> None:
    n = np.linalg.norm(q.astype(np.float64), axis=-1)
    err = np.abs(n - 1.0)
    if mask is not None:
        err = np.where(mask, err, 0.0)
    if err.size and err.max() > tol:
        idx = np.unravel_index(int(np.argmax(err)), err.shape)
        raise _err(
            where, field, f"has norm {n[idx]:.6f} at index {tuple(int(i) for i in idx)}, expected unit vectors (|norm - 1| <= {tol})"
        )


def validate_demo(demo: Demo, where: str = "demo") -> None:
    """Check every field of an in-memory Demo; raise `DemoFormatError` naming `where` and the field."""
    if not isinstance(demo.fps, (int, float, np.floating, np.integer)) or not np.isfinite(demo.fps) or not demo.fps > 0:
        raise _err(where, "fps", f"is {demo.fps!r}, expected a finite number > 0")
    wp = _check_array(where, "wrist_pos", demo.wrist_pos, (None, 2, 3), "f")
    T = wp.shape[0]
    if T < 2:
        raise _err(where, "wrist_pos", f"has T = {T} frames, expected at least 2")
    _check_array(where, "wrist_quat", demo.wrist_quat, (T, 2, 4), "f")
    _check_unit(where, "wrist_quat", demo.wrist_quat, QUAT_TOL)
    _check_array(where, "keypoints", demo.keypoints, (T, 2, NUM_KEYPOINTS, 3), "f")
    if not isinstance(demo.objects, tuple) or not all(isinstance(o, ObjectSpec) for o in demo.objects) or not demo.objects:
        raise _err(where, "objects", "must be a non-empty tuple of ObjectSpec")
    for i, o in enumerate(demo.objects):
        try:
            o.validate(where=f"object {i}")
        except GeometryError as e:
            raise _err(where, "objects", f"is invalid: {e}") from None
    K = len(flat_parts(demo.objects))
    A = num_hinges(demo.objects)
    op = _check_array(where, "object_pos", demo.object_pos, (T, None, 3), "f")
    if op.shape[1] != K:
        raise _err(where, "object_pos", f"has K = {op.shape[1]} parts, expected K = {K} (the parts of 'objects')")
    _check_array(where, "object_quat", demo.object_quat, (T, K, 4), "f")
    _check_unit(where, "object_quat", demo.object_quat, QUAT_TOL)
    if A == 0:
        if demo.articulation is not None and demo.articulation.size:
            raise _err(where, "articulation", f"has shape {demo.articulation.shape}, expected none: the objects have no hinges")
    else:
        if demo.articulation is None:
            raise _err(where, "articulation", f"is missing, expected shape ({T}, {A}) (the objects have {A} hinges)")
        _check_array(where, "articulation", demo.articulation, (T, A), "f")
        _check_articulation(where, demo, T)
    cm = _check_array(where, "contact_mask", demo.contact_mask, (T, 2, K, None), "b")
    C = cm.shape[3]
    if C < 1:
        raise _err(where, "contact_mask", f"has C = 0 contact slots, expected at least 1")
    _check_array(where, "contact_pos", demo.contact_pos, (T, 2, K, C, 3), "f")
    _check_array(where, "contact_normal", demo.contact_normal, (T, 2, K, C, 3), "f")
    if not cm.any():
        raise _err(where, "contact_mask", "has no contact in any frame, expected at least one contact")
    _check_unit(where, "contact_normal", demo.contact_normal, NORMAL_TOL, mask=cm)
    if demo.interaction is not None:
        _check_array(where, "interaction", demo.interaction, (T,), "b")
    if (demo.contact_bone is None) != (demo.contact_bone_frac is None):
        raise _err(where, "contact_bone", "and 'contact_bone_frac' must be given together")
    if demo.contact_bone is not None:
        cb = _check_array(where, "contact_bone", demo.contact_bone, (C, 2), "i")
        if cb.min() < 0 or cb.max() >= NUM_KEYPOINTS:
            raise _err(where, "contact_bone", f"has keypoint indices in [{cb.min()}, {cb.max()}], expected 0..{NUM_KEYPOINTS - 1}")
        _check_array(where, "contact_bone_frac", demo.contact_bone_frac, (C,), "f")
    for field in ("source", "dataset", "license"):
        if not isinstance(getattr(demo, field), str):
            raise _err(where, field, f"is a {type(getattr(demo, field)).__name__}, expected a string")
    if not isinstance(demo.metadata, dict):
        raise _err(where, "metadata", f"is a {type(demo.metadata).__name__}, expected a dict")
    try:
        json.dumps(demo.metadata)
    except (TypeError, ValueError) as e:
        raise _err(where, "metadata", f"is not JSON-serializable ({e})") from None
    th = demo.metadata.get("table_height")
    if th is not None and not (isinstance(th, (int, float)) and np.isfinite(th)):
        raise _err(where, "metadata", f"has table_height {th!r}, expected a finite number (m)")


def _check_articulation(where: str, demo: Demo, T: int) -> None:
    """Child part poses must follow from the root poses and the hinge angles."""
    roots = root_part_indices(demo.objects)
    pos, quat = object_part_poses(demo.objects, demo.object_pos[:, roots], demo.object_quat[:, roots], demo.articulation)
    dpos = np.linalg.norm(pos - demo.object_pos, axis=-1)  # (T, K)
    dot = np.abs(np.sum(quat * demo.object_quat.astype(np.float64), axis=-1))
    drot = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    if dpos.max() > ARTICULATION_TOL_POS or drot.max() > ARTICULATION_TOL_ROT:
        t, k = np.unravel_index(int(np.argmax(dpos + drot)), dpos.shape)
        raise _err(
            where,
            "articulation",
            f"disagrees with object_pos/object_quat at frame {t}, part {k}: {dpos[t, k] * 1e3:.1f} mm, "
            f"{np.degrees(drot[t, k]):.2f} deg from the pose given by the root and the hinge angles "
            f"(expected <= {ARTICULATION_TOL_POS * 1e3:.0f} mm, {np.degrees(ARTICULATION_TOL_ROT):.1f} deg)",
        )


def _scalar_str(where: str, field: str, x: np.ndarray) -> str:
    if x.shape != () or x.dtype.kind != "U":
        raise _err(where, field, f"has dtype {x.dtype} and shape {x.shape}, expected a 0-d unicode string")
    return str(x[()])


def load_demo(path) -> Demo:
    """Read and validate a `demo.npz`; raise `DemoFormatError` naming the file, field and expectation."""
    where = str(path)
    raw = read_npz_of_format(path, FORMAT, DemoFormatError)  # names another kind of file as what it is
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise _err(where, missing[0], f"is missing (missing fields: {missing}); a demo needs {list(_REQUIRED)}")
    unknown = sorted(set(raw) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise _err(where, unknown[0], f"is not a field of {FORMAT} version {VERSION} (known: {list(_REQUIRED + _OPTIONAL)})")
    fmt = _scalar_str(where, "format", raw["format"])
    if fmt != FORMAT:
        raise _err(where, "format", f"is '{fmt}', expected '{FORMAT}'")
    version = raw["version"]
    if version.shape != () or version.dtype.kind not in "iu":
        raise _err(where, "version", f"has dtype {version.dtype} and shape {version.shape}, expected a 0-d integer")
    if int(version) != VERSION:
        raise _err(where, "version", f"is {int(version)}, expected {VERSION} (this reader knows version {VERSION} only)")
    fps = raw["fps"]
    if fps.shape != () or fps.dtype.kind not in "fiu":
        raise _err(where, "fps", f"has dtype {fps.dtype} and shape {fps.shape}, expected a 0-d number")
    try:
        objects = objects_from_json(_scalar_str(where, "objects", raw["objects"]), where=f"{where}: field 'objects'")
    except GeometryError as e:
        raise DemoFormatError(str(e)) from None
    metadata: dict[str, Any] = {}
    if "metadata" in raw:
        try:
            metadata = json.loads(_scalar_str(where, "metadata", raw["metadata"]))
        except json.JSONDecodeError as e:
            raise _err(where, "metadata", f"is not valid JSON ({e})") from None
        if not isinstance(metadata, dict):
            raise _err(where, "metadata", f"is a JSON {type(metadata).__name__}, expected a JSON object")
    demo = Demo(
        fps=float(fps),
        wrist_pos=raw["wrist_pos"],
        wrist_quat=raw["wrist_quat"],
        keypoints=raw["keypoints"],
        object_pos=raw["object_pos"],
        object_quat=raw["object_quat"],
        objects=objects,
        contact_pos=raw["contact_pos"],
        contact_normal=raw["contact_normal"],
        contact_mask=raw["contact_mask"],
        articulation=raw.get("articulation"),
        interaction=raw.get("interaction"),
        contact_bone=raw.get("contact_bone"),
        contact_bone_frac=raw.get("contact_bone_frac"),
        source=_scalar_str(where, "source", raw["source"]),
        dataset=_scalar_str(where, "dataset", raw["dataset"]),
        license=_scalar_str(where, "license", raw["license"]),
        metadata=metadata,
    )
    validate_demo(demo, where)
    if "time" in raw:
        t = _check_array(where, "time", raw["time"], (demo.num_frames,), "f")
        dt = np.diff(t.astype(np.float64))
        if np.any(dt <= 0.0):
            i = int(np.argmax(dt <= 0.0))
            raise _err(where, "time", f"is not strictly increasing at frame {i + 1} ({t[i]} -> {t[i + 1]})")
        if np.max(np.abs(dt - 1.0 / demo.fps)) > 1e-3 / demo.fps + 1e-6:
            raise _err(where, "time", f"has steps in [{dt.min():.6f}, {dt.max():.6f}] s, expected uniform 1/fps = {1.0 / demo.fps:.6f} s")
    return demo


def save_demo(demo: Demo, path) -> None:
    """Validate and write `demo` to `path` (float arrays as float32), atomically."""
    validate_demo(demo, str(path))
    f32 = lambda x: np.asarray(x, dtype=np.float32)  # noqa: E731
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT),
        "version": np.array(VERSION, dtype=np.int64),
        "fps": np.array(float(demo.fps), dtype=np.float64),
        "time": (np.arange(demo.num_frames, dtype=np.float64) / demo.fps),
        "wrist_pos": f32(demo.wrist_pos),
        "wrist_quat": f32(demo.wrist_quat),
        "keypoints": f32(demo.keypoints),
        "object_pos": f32(demo.object_pos),
        "object_quat": f32(demo.object_quat),
        "objects": np.array(objects_to_json(demo.objects)),
        "contact_pos": f32(np.where(demo.contact_mask[..., None], demo.contact_pos, 0.0)),
        "contact_normal": f32(np.where(demo.contact_mask[..., None], demo.contact_normal, 0.0)),
        "contact_mask": np.asarray(demo.contact_mask, dtype=bool),
        "source": np.array(demo.source),
        "dataset": np.array(demo.dataset),
        "license": np.array(demo.license),
        "metadata": np.array(json.dumps(demo.metadata)),
    }
    if demo.articulation is not None and demo.articulation.size:
        arrays["articulation"] = f32(demo.articulation)
    if demo.interaction is not None:
        arrays["interaction"] = np.asarray(demo.interaction, dtype=bool)
    if demo.contact_bone is not None:
        arrays["contact_bone"] = np.asarray(demo.contact_bone, dtype=np.int32)
        arrays["contact_bone_frac"] = f32(demo.contact_bone_frac)
    atomic_savez(path, arrays)


def slice_demo(demo: Demo, start: int, end: int) -> Demo:
    """Frames `[start, end)` of a demo (e.g. a `wbm.demo.contacts.Clip`); raises if empty or without contact."""
    if not (0 <= start < end <= demo.num_frames):
        raise ValueError(f"slice_demo: [{start}, {end}) is not a non-empty range inside the {demo.num_frames} frames")
    sl = slice(start, end)
    out = dataclasses.replace(
        demo,
        wrist_pos=demo.wrist_pos[sl],
        wrist_quat=demo.wrist_quat[sl],
        keypoints=demo.keypoints[sl],
        object_pos=demo.object_pos[sl],
        object_quat=demo.object_quat[sl],
        contact_pos=demo.contact_pos[sl],
        contact_normal=demo.contact_normal[sl],
        contact_mask=demo.contact_mask[sl],
        articulation=None if demo.articulation is None else demo.articulation[sl],
        interaction=None if demo.interaction is None else demo.interaction[sl],
        metadata={**demo.metadata, "clip": [int(start), int(end)]},
    )
    validate_demo(out, f"frames [{start}, {end}) of the demo")
    return out


def _nearest_frames(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    duration = (num_frames - 1) / fps_in
    num_out = int(np.floor(duration * fps_out + 1e-9)) + 1
    return np.clip(np.rint(np.arange(num_out) / fps_out * fps_in).astype(np.int64), 0, num_frames - 1)


def _resample_quat_np(q: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Slerp resampling of `q (T, ..., 4)` in numpy (same grid as `wbm.math.resample_quat`).

    numpy rather than the jnp kernel: eager jnp compiles for every new array
    shape (seconds on this CPU), and resampling a file is offline work.
    """
    T = q.shape[0]
    num_out = int(np.floor((T - 1) / fps_in * fps_out + 1e-9)) + 1
    u = np.arange(num_out) / fps_out * fps_in
    i0 = np.clip(np.floor(u).astype(np.int64), 0, T - 1)
    i1 = np.clip(i0 + 1, 0, T - 1)
    w = np.broadcast_to((u - i0).reshape((-1,) + (1,) * (q.ndim - 2)), (num_out,) + q.shape[1:-1])
    return quat_slerp(q[i0], q[i1], w)


def resample_demo(demo: Demo, fps: float) -> Demo:
    """The same demonstration at another frame rate over the same duration.

    Positions, keypoints and hinge angles are interpolated linearly, rotations
    by slerp; contacts (points, normals, masks) and the interaction mask take
    the nearest source frame, so a contact never blends two slots.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"resample_demo: fps is {fps!r}, expected a finite number > 0")
    f0 = demo.fps
    near = _nearest_frames(demo.num_frames, f0, fps)
    lin = lambda x: resample_linear(np.asarray(x, dtype=np.float64), f0, fps)  # noqa: E731
    rot = lambda q: _resample_quat_np(np.asarray(q, dtype=np.float64), f0, fps)  # noqa: E731
    art = demo.articulation
    out = dataclasses.replace(
        demo,
        fps=float(fps),
        wrist_pos=lin(demo.wrist_pos),
        wrist_quat=rot(demo.wrist_quat),
        keypoints=lin(demo.keypoints),
        object_pos=lin(demo.object_pos),
        object_quat=rot(demo.object_quat),
        articulation=None if art is None else lin(art),
        contact_pos=demo.contact_pos[near],
        contact_normal=demo.contact_normal[near],
        contact_mask=demo.contact_mask[near],
        interaction=None if demo.interaction is None else demo.interaction[near],
    )
    if art is not None:
        # Child parts of hinged objects follow from the interpolated root and angles
        # exactly (a linear blend of their positions would cut the arc's chord).
        roots = root_part_indices(demo.objects)
        pos, quat = object_part_poses(demo.objects, out.object_pos[:, roots], out.object_quat[:, roots], out.articulation)
        out = dataclasses.replace(out, object_pos=pos, object_quat=quat)
    return out
