"""The versioned G1 whole-body motion file (`motion.npz`) and its in-memory form.

A motion is the G1 floating base (the `pelvis` body) plus its 29 body joints,
and optionally the 14 Dex3 finger joints, sampled at a fixed rate:

| field | shape | meaning |
|---|---|---|
| `format` | () str | `"wbm.motion"` |
| `version` | () int | `1` |
| `fps` | () float | frames per second |
| `root_pos` | (T, 3) | pelvis origin in the world frame, m (z-up, floor at z = 0) |
| `root_quat` | (T, 4) | pelvis orientation in the world frame, **wxyz** |
| `joint_pos` | (T, 29) | body joint angles, rad, in `joint_names` order |
| `joint_names` | (29,) str | `robots.g1_dex3.constants.BODY_JOINTS` |
| `hand_joint_pos` | (T, 14) | optional Dex3 joint angles, rad (left hand, then right) |
| `hand_joint_names` | (14,) str | present with `hand_joint_pos`: `constants.HAND_JOINTS` |
| `meta_json` | () str | optional JSON object (name, source, license, generator settings) |

Arrays are stored as float32 (a library of hundreds of clips stays small);
`load_motion` returns float64. A file whose joints are a permutation of the G1
names is reordered to the canonical order on load.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
from typing import Any, Mapping

import numpy as np

from robots.g1_dex3 import constants as c
from robots.g1_dex3.constants import BODY_JOINTS, HAND_JOINTS, NUM_BODY_JOINTS, NUM_HAND_JOINTS
from wbm.errors import WbmError
from wbm.fileio import atomic_savez, read_npz_of_format
from wbm.math.interp import resample_linear
from wbm.math import resample_quat

MOTION_FORMAT = "wbm.motion"
MOTION_VERSION = 1

# Largest |angle| of any G1 joint limit is 3.09 rad (shoulder pitch); a value past
# 2*pi can only be degrees (or garbage).
_MAX_ABS_JOINT_RAD = 2.0 * np.pi
_QUAT_NORM_TOL = 1e-3


class MotionFormatError(WbmError, ValueError):
    """A motion file or array set that does not follow the motion format."""


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """G1 whole-body motion, time-major.

    Attributes:
        fps: frames per second.
        root_pos: (T, 3) pelvis position in the world frame, m.
        root_quat: (T, 4) pelvis orientation in the world frame, wxyz, unit norm.
        joint_pos: (T, 29) body joint angles, rad, in `joint_names` order.
        hand_joint_pos: (T, 14) Dex3 joint angles, rad, or None.
        joint_names: the 29 body joint names (`constants.BODY_JOINTS`).
        hand_joint_names: the 14 hand joint names (`constants.HAND_JOINTS`).
        meta: free-form JSON-serializable metadata (name, source, license, ...).
    """

    fps: float
    root_pos: np.ndarray
    root_quat: np.ndarray
    joint_pos: np.ndarray
    hand_joint_pos: np.ndarray | None = None
    joint_names: tuple[str, ...] = BODY_JOINTS
    hand_joint_names: tuple[str, ...] = HAND_JOINTS
    meta: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / float(self.fps)

    @property
    def dt(self) -> float:
        return 1.0 / float(self.fps)


def _fail(where: str, field: str, expected: str, got: str) -> MotionFormatError:
    return MotionFormatError(f"{where}: {field} {got}, expected {expected}")


def validate_motion(motion: Motion, where: str = "<motion>") -> None:
    """Raise `MotionFormatError` (naming `where`, the field and the expectation)
    unless every field of `motion` follows the format."""
    fps = motion.fps
    if not np.isscalar(fps) or not np.isfinite(fps) or float(fps) <= 0.0:
        raise _fail(where, "fps", "a positive finite number", f"is {fps!r}")
    rp = np.asarray(motion.root_pos)
    if rp.ndim != 2 or rp.shape[1] != 3:
        raise _fail(where, "root_pos", "(T, 3)", f"has shape {rp.shape}")
    num_frames = rp.shape[0]
    if num_frames < 1:
        raise _fail(where, "root_pos", "at least one frame", "has 0 frames")
    shapes = {
        "root_quat": (np.asarray(motion.root_quat), (num_frames, 4), "(T, 4) wxyz"),
        "joint_pos": (np.asarray(motion.joint_pos), (num_frames, NUM_BODY_JOINTS), f"(T, {NUM_BODY_JOINTS})"),
    }
    if motion.hand_joint_pos is not None:
        shapes["hand_joint_pos"] = (
            np.asarray(motion.hand_joint_pos),
            (num_frames, NUM_HAND_JOINTS),
            f"(T, {NUM_HAND_JOINTS})",
        )
    for field, (arr, shape, text) in shapes.items():
        if arr.shape != shape:
            raise _fail(where, field, f"{text} with T = {num_frames} (from root_pos)", f"has shape {arr.shape}")
    for field, arr in [("root_pos", rp)] + [(k, v[0]) for k, v in shapes.items()]:
        if not np.issubdtype(arr.dtype, np.floating):
            raise _fail(where, field, "a float array", f"has dtype {arr.dtype}")
        bad = ~np.isfinite(arr)
        if bad.any():
            frame = int(np.argwhere(bad)[0][0])
            raise _fail(where, field, "finite values", f"has NaN/inf (first at frame {frame})")
    norms = np.linalg.norm(np.asarray(motion.root_quat), axis=-1)
    off = np.abs(norms - 1.0) > _QUAT_NORM_TOL
    if off.any():
        frame = int(np.argmax(off))
        raise _fail(where, "root_quat", "unit quaternions (wxyz)", f"has norm {norms[frame]:.4f} at frame {frame}")
    for field in ("joint_pos", "hand_joint_pos"):
        arr = getattr(motion, field)
        if arr is None:
            continue
        peak = float(np.max(np.abs(arr)))
        if peak > _MAX_ABS_JOINT_RAD:
            raise _fail(where, field, f"radians (|q| <= 2 pi); degrees?", f"reaches |q| = {peak:.2f}")
    if tuple(motion.joint_names) != BODY_JOINTS:
        raise _fail(where, "joint_names", "robots.g1_dex3.constants.BODY_JOINTS (29 names in order)", f"is {tuple(motion.joint_names)}")
    if motion.hand_joint_pos is not None and tuple(motion.hand_joint_names) != HAND_JOINTS:
        raise _fail(where, "hand_joint_names", "robots.g1_dex3.constants.HAND_JOINTS", f"is {tuple(motion.hand_joint_names)}")
    try:
        json.dumps(dict(motion.meta))
    except (TypeError, ValueError) as exc:
        raise _fail(where, "meta", "a JSON-serializable mapping", f"is not ({exc})") from None


def _reorder(names: tuple[str, ...], canonical: tuple[str, ...], arr: np.ndarray, where: str, field: str) -> np.ndarray:
    """Columns of `arr (T, J)` named `names` -> canonical order; error on any mismatch."""
    if names == canonical:
        return arr
    missing = [n for n in canonical if n not in names]
    extra = [n for n in names if n not in canonical]
    if missing or extra or len(set(names)) != len(names):
        raise _fail(
            where,
            field,
            f"the {len(canonical)} G1 names of robots.g1_dex3.constants",
            f"differs (missing {missing}, unknown {extra})",
        )
    index = [names.index(n) for n in canonical]
    return arr[:, index]


def save_motion(path: str | os.PathLike, motion: Motion) -> pathlib.Path:
    """Validate and write `motion` atomically (temp file in the same folder, then rename)."""
    path = pathlib.Path(path)
    validate_motion(motion, str(path))
    arrays: dict[str, np.ndarray] = {
        "format": np.asarray(MOTION_FORMAT),
        "version": np.asarray(MOTION_VERSION, dtype=np.int64),
        "fps": np.asarray(float(motion.fps), dtype=np.float64),
        "root_pos": np.asarray(motion.root_pos, dtype=np.float32),
        "root_quat": np.asarray(motion.root_quat, dtype=np.float32),
        "joint_pos": np.asarray(motion.joint_pos, dtype=np.float32),
        "joint_names": np.asarray(motion.joint_names),
        "meta_json": np.asarray(json.dumps(dict(motion.meta), sort_keys=True)),
    }
    if motion.hand_joint_pos is not None:
        arrays["hand_joint_pos"] = np.asarray(motion.hand_joint_pos, dtype=np.float32)
        arrays["hand_joint_names"] = np.asarray(motion.hand_joint_names)
    # Compressed: the shipped 600-clip library is 26.7 MB stored, 16.2 MB deflated (61 %, measured 2026-12-24),
    # and the whole working tree must fit a GPU call's 64 MiB with the tracker's training state.
    atomic_savez(path, arrays)
    return path


def _read_str(data: Mapping[str, np.ndarray], key: str, where: str) -> str:
    arr = data[key]
    if arr.shape != () or arr.dtype.kind != "U":
        raise _fail(where, key, "a string scalar", f"has shape {arr.shape} dtype {arr.dtype}")
    return str(arr)


def motion_from_npz_arrays(data: Mapping[str, np.ndarray], where: str) -> Motion:
    """Build and validate a `Motion` from the arrays of a `motion.npz` (or a
    `plan.npz`, which carries the same fields)."""
    for key in ("format", "version", "fps", "root_pos", "root_quat", "joint_pos", "joint_names"):
        if key not in data:
            raise _fail(where, key, "present", "is missing")
    fmt = _read_str(data, "format", where)
    if fmt not in (MOTION_FORMAT, "wbm.plan"):
        raise _fail(where, "format", f"'{MOTION_FORMAT}'", f"is '{fmt}'")
    version = data["version"]
    if version.shape != () or version.dtype.kind not in "iu" or int(version) != MOTION_VERSION:
        raise _fail(where, "version", f"{MOTION_VERSION}", f"is {version!r}")
    fps = data["fps"]
    if fps.shape != () or fps.dtype.kind not in "fiu":
        raise _fail(where, "fps", "a number", f"has shape {fps.shape} dtype {fps.dtype}")
    names = data["joint_names"]
    if names.dtype.kind != "U" or names.ndim != 1:
        raise _fail(where, "joint_names", "a (29,) string array", f"has shape {names.shape} dtype {names.dtype}")
    joint_pos = np.asarray(data["joint_pos"], dtype=np.float64)
    if joint_pos.ndim != 2 or joint_pos.shape[1] != len(names):
        raise _fail(where, "joint_pos", f"(T, {len(names)}) matching joint_names", f"has shape {joint_pos.shape}")
    joint_pos = _reorder(tuple(str(n) for n in names), BODY_JOINTS, joint_pos, where, "joint_names")
    hand = None
    if "hand_joint_pos" in data:
        hand = np.asarray(data["hand_joint_pos"], dtype=np.float64)
        if "hand_joint_names" not in data:
            raise _fail(where, "hand_joint_names", "present with hand_joint_pos", "is missing")
        hnames = tuple(str(n) for n in data["hand_joint_names"])
        if hand.ndim != 2 or hand.shape[1] != len(hnames):
            raise _fail(where, "hand_joint_pos", f"(T, {len(hnames)}) matching hand_joint_names", f"has shape {hand.shape}")
        hand = _reorder(hnames, HAND_JOINTS, hand, where, "hand_joint_names")
    meta: dict[str, Any] = {}
    if "meta_json" in data:
        try:
            meta = json.loads(_read_str(data, "meta_json", where))
        except json.JSONDecodeError as exc:
            raise _fail(where, "meta_json", "a JSON object", f"does not parse ({exc})") from None
        if not isinstance(meta, dict):
            raise _fail(where, "meta_json", "a JSON object", f"is a {type(meta).__name__}")
    motion = Motion(
        fps=float(fps),
        root_pos=np.asarray(data["root_pos"], dtype=np.float64),
        root_quat=np.asarray(data["root_quat"], dtype=np.float64),
        joint_pos=joint_pos,
        hand_joint_pos=hand,
        meta=meta,
    )
    validate_motion(motion, where)
    return motion


def load_motion(path: str | os.PathLike) -> Motion:
    """Read and validate a `motion.npz` (float64 arrays, canonical joint order).

    Raises:
        MotionFormatError: naming the file, the field and what was expected.
    """
    path = pathlib.Path(path)
    data = read_npz_of_format(path, (MOTION_FORMAT, "wbm.plan"), MotionFormatError)  # a plan carries a motion
    return motion_from_npz_arrays(data, str(path))


def motion_id(motion: Motion) -> str:
    """A stable id of a clip's content: 16 hex digits of the SHA-1 of its rate, frame count, root positions and
    body (and hand) joint angles, so a clip is recognised by what it is, whatever its name or index.

    The root orientation is left out: a resampled quaternion goes through slerp (`np.sin`, `np.arccos`), whose
    last bits may differ across CPUs; the linear interpolation of positions and angles is exact IEEE arithmetic,
    so the same file at the same rate gives the same id on every machine.
    """
    h = hashlib.sha1(f"wbm.motion_id/1 {float(motion.fps)!r} {motion.num_frames}".encode())
    for arr in (motion.root_pos, motion.joint_pos, motion.hand_joint_pos):
        if arr is not None:
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def resample_motion(motion: Motion, fps: float) -> Motion:
    """The same motion on a grid at `fps` covering the same duration: positions
    and joints interpolate linearly, the root orientation by slerp."""
    if fps <= 0:
        raise ValueError(f"resample_motion: fps must be positive, got {fps}")
    if float(fps) == float(motion.fps):
        return motion
    f_in = float(motion.fps)
    hand = None if motion.hand_joint_pos is None else resample_linear(motion.hand_joint_pos, f_in, fps)
    return dataclasses.replace(
        motion,
        fps=float(fps),
        root_pos=resample_linear(motion.root_pos, f_in, fps),
        root_quat=resample_quat(np.asarray(motion.root_quat, dtype=np.float64), f_in, fps),
        joint_pos=resample_linear(motion.joint_pos, f_in, fps),
        hand_joint_pos=hand,
    )


def standing_motion(num_frames: int, fps: float = 30.0) -> Motion:
    """The standing keyframe (`constants.STAND_*`, hands included) held for `num_frames` frames."""
    return Motion(
        fps=float(fps),
        root_pos=np.tile(np.array(c.STAND_ROOT_POS, dtype=np.float64), (num_frames, 1)),
        root_quat=np.tile(np.array(c.STAND_ROOT_QUAT, dtype=np.float64), (num_frames, 1)),
        joint_pos=np.tile(np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in BODY_JOINTS]), (num_frames, 1)),
        hand_joint_pos=np.tile(np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in HAND_JOINTS]), (num_frames, 1)),
        meta={"name": "stand"},
    )


def slice_motion(motion: Motion, start: int, stop: int) -> Motion:
    """Frames `[start, stop)` of `motion`."""
    hand = None if motion.hand_joint_pos is None else motion.hand_joint_pos[start:stop]
    return dataclasses.replace(
        motion,
        root_pos=motion.root_pos[start:stop],
        root_quat=motion.root_quat[start:stop],
        joint_pos=motion.joint_pos[start:stop],
        hand_joint_pos=hand,
    )
