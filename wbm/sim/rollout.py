"""The versioned rollout file `rollout.npz` (format "wbm.rollout", version 1).

A rollout is what a simulator did over one episode (or E episodes side by
side): robot base and joint trajectories, achieved and reference object part
poses, the robot's contacts, and per-frame metrics. The tracker and residual
evaluations write it; `wbm view` plays it next to its reference.

Keys (time-major; E = episodes, T = frames; no object arrays):

| key | shape | |
|---|---|---|
| format, version | () | "wbm.rollout", 1 |
| robot | () | "g1_dex3" or "sharpa_bimanual" (a `robots.registry` name) |
| simulator | () | "mjx" or "mujoco_c" |
| fps | () | frames per second of the stored frames |
| base_names | (B,) | floating bases: ("pelvis",) for the G1, the two wrists for Sharpa |
| base_pos, base_quat | (E,T,B,3), (E,T,B,4) | world, wxyz |
| joint_names | (J,) | robot joints in `joint_pos` order |
| joint_pos | (E,T,J) | rad |
| ref_base_pos, ref_base_quat, ref_joint_pos | as above, optional | the reference the robot tracked |
| objects | () | JSON list of `ObjectSpec` ("[]" when there are none) |
| object_pos, object_quat | (E,T,K,3), (E,T,K,4) | achieved part poses, world |
| ref_object_pos, ref_object_quat | (E,T,K,3), (E,T,K,4) | reference part poses, optional |
| contact_pos_w, contact_normal_w | (E,T,H,K,C,3) | robot contacts in world, normals into the object; optional |
| contact_mask | (E,T,H,K,C) | bool, optional with the above |
| metric_<name> | (E,T) | per-frame metrics (e.g. `metric_cws_reward`) |
| summary | () | JSON object of episode-level results |
| metadata | () | JSON object (checkpoint, demo, seed, ...) |
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import Any

import numpy as np

from wbm.errors import WbmError
from wbm.fileio import atomic_savez, read_npz_of_format

FORMAT = "wbm.rollout"
VERSION = 1


class RolloutFormatError(WbmError, ValueError):
    """A rollout file is malformed (the message names the file, field and expectation)."""


@dataclasses.dataclass(frozen=True)
class Rollout:
    """One or several episodes of a simulated robot (shapes in the module docstring)."""

    robot: str
    simulator: str
    fps: float
    base_names: tuple[str, ...]
    base_pos: np.ndarray  # (E, T, B, 3)
    base_quat: np.ndarray  # (E, T, B, 4)
    joint_names: tuple[str, ...]
    joint_pos: np.ndarray  # (E, T, J)
    objects_json: str = "[]"
    object_pos: np.ndarray | None = None  # (E, T, K, 3)
    object_quat: np.ndarray | None = None  # (E, T, K, 4)
    ref_object_pos: np.ndarray | None = None
    ref_object_quat: np.ndarray | None = None
    ref_base_pos: np.ndarray | None = None
    ref_base_quat: np.ndarray | None = None
    ref_joint_pos: np.ndarray | None = None
    contact_pos_w: np.ndarray | None = None  # (E, T, H, K, C, 3)
    contact_normal_w: np.ndarray | None = None
    contact_mask: np.ndarray | None = None  # (E, T, H, K, C)
    metrics: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # name -> (E, T)
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def num_episodes(self) -> int:
        return int(self.joint_pos.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[1])


_OPTIONAL = (
    "object_pos",
    "object_quat",
    "ref_object_pos",
    "ref_object_quat",
    "ref_base_pos",
    "ref_base_quat",
    "ref_joint_pos",
    "contact_pos_w",
    "contact_normal_w",
    "contact_mask",
)


def _check(where: str, name: str, arr: np.ndarray, shape: tuple) -> None:
    """`shape` entries: an int (exact) or None (any)."""
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise RolloutFormatError(f"{where}: field '{name}' has shape {arr.shape}, expected {want}")
    if arr.dtype != bool and not np.all(np.isfinite(arr)):
        raise RolloutFormatError(f"{where}: field '{name}' holds non-finite values")


def validate_rollout(r: Rollout, where: str = "rollout") -> None:
    """Raise `RolloutFormatError` naming the field when shapes disagree."""
    if r.joint_pos.ndim != 3:
        raise RolloutFormatError(f"{where}: field 'joint_pos' has shape {r.joint_pos.shape}, expected (E, T, J)")
    e, t, j = r.joint_pos.shape
    b = len(r.base_names)
    if len(r.joint_names) != j:
        raise RolloutFormatError(f"{where}: 'joint_names' has {len(r.joint_names)} names, 'joint_pos' has {j} columns")
    if not r.fps > 0:
        raise RolloutFormatError(f"{where}: field 'fps' is {r.fps}, expected > 0")
    _check(where, "joint_pos", r.joint_pos, (e, t, j))
    _check(where, "base_pos", r.base_pos, (e, t, b, 3))
    _check(where, "base_quat", r.base_quat, (e, t, b, 4))
    for name in ("ref_base_pos", "ref_base_quat", "ref_joint_pos"):
        arr = getattr(r, name)
        if arr is not None:
            like = getattr(r, name[len("ref_") :])
            _check(where, name, arr, like.shape)
    if r.object_pos is not None:
        k = r.object_pos.shape[2] if r.object_pos.ndim == 4 else -1
        for name in ("object_pos", "ref_object_pos"):
            if getattr(r, name) is not None:
                _check(where, name, getattr(r, name), (e, t, k, 3))
        for name in ("object_quat", "ref_object_quat"):
            if getattr(r, name) is not None:
                _check(where, name, getattr(r, name), (e, t, k, 4))
    if r.contact_mask is not None:
        _check(where, "contact_mask", r.contact_mask, (e, t, None, None, None))
        for name in ("contact_pos_w", "contact_normal_w"):
            if getattr(r, name) is None:
                raise RolloutFormatError(f"{where}: 'contact_mask' is present but '{name}' is missing")
            _check(where, name, getattr(r, name), r.contact_mask.shape + (3,))
    for name, arr in r.metrics.items():
        _check(where, f"metric_{name}", np.asarray(arr), (e, t))


def save_rollout(r: Rollout, path: str | os.PathLike) -> None:
    """Validate, then write atomically."""
    validate_rollout(r, str(path))
    arrays: dict[str, Any] = {
        "format": np.asarray(FORMAT),
        "version": np.asarray(VERSION),
        "robot": np.asarray(r.robot),
        "simulator": np.asarray(r.simulator),
        "fps": np.asarray(float(r.fps)),
        "base_names": np.asarray(r.base_names, dtype=str),
        "base_pos": np.asarray(r.base_pos, np.float32),
        "base_quat": np.asarray(r.base_quat, np.float32),
        "joint_names": np.asarray(r.joint_names, dtype=str),
        "joint_pos": np.asarray(r.joint_pos, np.float32),
        "objects": np.asarray(r.objects_json),
        "summary": np.asarray(json.dumps(r.summary)),
        "metadata": np.asarray(json.dumps(r.metadata)),
    }
    for name in _OPTIONAL:
        arr = getattr(r, name)
        if arr is not None:
            arrays[name] = np.asarray(arr, bool if name == "contact_mask" else np.float32)
    for name, arr in r.metrics.items():
        arrays[f"metric_{name}"] = np.asarray(arr, np.float32)
    atomic_savez(path, arrays)


def load_rollout(path: str | os.PathLike) -> Rollout:
    path = pathlib.Path(path)
    z = read_npz_of_format(path, FORMAT, RolloutFormatError)
    keys = set(z)
    version = int(z["version"]) if "version" in keys else None
    if version != VERSION:
        raise RolloutFormatError(f"{path}: field 'version' is {version}, expected {VERSION}")
    for req in ("robot", "simulator", "fps", "base_names", "base_pos", "base_quat", "joint_names", "joint_pos"):
        if req not in keys:
            raise RolloutFormatError(f"{path}: required field '{req}' is missing")
    r = Rollout(
        robot=str(z["robot"]),
        simulator=str(z["simulator"]),
        fps=float(z["fps"]),
        base_names=tuple(str(s) for s in z["base_names"]),
        base_pos=z["base_pos"],
        base_quat=z["base_quat"],
        joint_names=tuple(str(s) for s in z["joint_names"]),
        joint_pos=z["joint_pos"],
        objects_json=str(z["objects"]) if "objects" in keys else "[]",
        **{name: (z[name] if name in keys else None) for name in _OPTIONAL},
        metrics={k[len("metric_") :]: z[k] for k in z if k.startswith("metric_")},
        summary=json.loads(str(z["summary"])) if "summary" in keys else {},
        metadata=json.loads(str(z["metadata"])) if "metadata" in keys else {},
    )
    validate_rollout(r, str(path))
    return r
