"""The motion library as one flat frame table at the control rate, plus a clip index.

Every clip of the library is resampled to the tracker's rate (50 Hz) and run
through `wbm.motion.kinematics.reference_from_motion`; the frames of all clips
are concatenated into one table, so the env reads a reference frame with one
gather by a global frame index. `clip_start[c]`, `clip_length[c]` locate clip
`c`; `frame_clip[f]` is the clip of frame `f`. The table is small next to the
env batch (~1.1 kB per frame; ~80 MB for the 280-clip library) and lives on the
device as constants of the jitted step (XLA copies large constants to the device
at load time rather than compiling them into the kernels).

Field frames follow `MotionReference`: `_w` world, `_b` the pelvis frame; body
velocities are those of the body frame origins.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence

import numpy as np

from wbm.errors import WbmError
from wbm.motion.format import Motion, motion_id, resample_motion
from wbm.motion.kinematics import reference_from_motion
from wbm.motion.loaders import MotionLibrary


class ReferenceError(WbmError, ValueError):
    """The motion library cannot become a tracking reference (names the clip and the problem)."""


# Per-frame fields of the table and their trailing shapes (L = tracked bodies).
FRAME_FIELDS = (
    "root_pos_w",  # (F, 3)
    "root_quat_w",  # (F, 4) wxyz
    "root_lin_vel_w",  # (F, 3)
    "root_ang_vel_b",  # (F, 3) MuJoCo free-joint qvel[3:6]
    "joint_pos",  # (F, 29)
    "joint_vel",  # (F, 29)
    "hand_joint_pos",  # (F, 14)
    "hand_joint_vel",  # (F, 14)
    "body_pos_w",  # (F, L, 3)
    "body_quat_w",  # (F, L, 4)
    "body_lin_vel_w",  # (F, L, 3)
    "body_ang_vel_w",  # (F, L, 3)
    "com_pos_w",  # (F, 3) whole-robot centre of mass
)


@dataclasses.dataclass(frozen=True, eq=False)
class ReferenceTable:
    """All clips at `fps`, concatenated (numpy float32 / int32).

    Attributes:
      fps: frames per second (the control rate).
      body_names: (L,) bodies of the `body_*` fields.
      clip_names: (C,) clip names.
      clip_ids: (C,) `wbm.motion.format.motion_id` of each clip at `fps` (what a resumed run matches its
        per-clip sampling state by).
      clip_start: (C,) int32 first global frame of each clip.
      clip_length: (C,) int32 frames of each clip (>= 2).
      frame_clip: (F,) int32 clip of each frame.
      frames: {field: (F, ...)} the `FRAME_FIELDS`.
    """

    fps: float
    body_names: tuple[str, ...]
    clip_names: tuple[str, ...]
    clip_ids: tuple[str, ...]
    clip_start: np.ndarray
    clip_length: np.ndarray
    frame_clip: np.ndarray
    frames: dict[str, np.ndarray]

    @property
    def num_frames(self) -> int:
        return int(self.frame_clip.shape[0])

    @property
    def num_clips(self) -> int:
        return len(self.clip_names)

    def clip_last(self) -> np.ndarray:
        """(C,) global index of each clip's last frame."""
        return self.clip_start + self.clip_length - 1

    def clip_slice(self, clip: int) -> slice:
        return slice(int(self.clip_start[clip]), int(self.clip_start[clip] + self.clip_length[clip]))

    def fingerprint(self) -> str:
        """`library_fingerprint` of this table (the run records it; a changed one is a changed library)."""
        return library_fingerprint(self.clip_names, self.clip_length, self.fps, self.body_names)


def library_fingerprint(clip_names: Sequence[str], clip_lengths, fps: float, body_names: Sequence[str]) -> str:
    """SHA-1 of the clip names and lengths (frames at `fps`), the rate and the tracked bodies."""
    text = json.dumps([list(clip_names), [int(n) for n in clip_lengths], float(fps), list(body_names)])
    return hashlib.sha1(text.encode()).hexdigest()


def build_reference_table(
    names: Sequence[str], clips: Sequence[Motion], fps: float, body_names: Sequence[str]
) -> ReferenceTable:
    """The table of `clips` (any rate; resampled to `fps`) for `body_names`."""
    if len(names) != len(clips) or not clips:
        raise ReferenceError(f"build_reference_table: {len(names)} names for {len(clips)} clips (need >= 1 clip)")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in FRAME_FIELDS}
    lengths, ids = [], []
    for name, motion in zip(names, clips):
        ids.append(motion_id(motion if abs(motion.fps - fps) < 1e-9 else resample_motion(motion, fps)))
        ref = reference_from_motion(motion, tuple(body_names), fps=None if abs(motion.fps - fps) < 1e-9 else fps)
        if ref.num_frames < 2:
            raise ReferenceError(f"clip {name!r}: {ref.num_frames} frame(s) at {fps:g} Hz; a tracked clip needs >= 2")
        for k in FRAME_FIELDS:
            parts[k].append(np.asarray(getattr(ref, k), np.float32))
        lengths.append(ref.num_frames)
    length = np.asarray(lengths, np.int32)
    start = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int32)
    frames = {k: np.concatenate(v, axis=0) for k, v in parts.items()}
    for k, v in frames.items():
        if not np.all(np.isfinite(v)):
            bad = int(np.nonzero(~np.isfinite(v.reshape(v.shape[0], -1)).any(axis=1))[0][0])
            clip = int(np.searchsorted(start, bad, side="right") - 1)
            raise ReferenceError(f"clip {names[clip]!r}: field {k} is not finite at frame {bad - start[clip]}")
    return ReferenceTable(
        fps=float(fps),
        body_names=tuple(body_names),
        clip_names=tuple(names),
        clip_ids=tuple(ids),
        clip_start=start,
        clip_length=length,
        frame_clip=np.repeat(np.arange(len(length), dtype=np.int32), length),
        frames=frames,
    )


def table_from_library(library: MotionLibrary, fps: float, body_names: Sequence[str]) -> ReferenceTable:
    """`build_reference_table` of every clip of `library` (pick `.train()` / `.test()` first)."""
    if len(library) == 0:
        raise ReferenceError("the motion library subset is empty (no clips to track)")
    return build_reference_table(library.names, library.clips, fps, body_names)


def window_indices(frame, last, future_steps):
    """Frames `frame + future_steps`, held at the clip's `last` frame: `(..., K)` int.

    Works on numpy and jnp; `frame`, `last` `(...)`, `future_steps` `(K,)`.
    """
    xp = _namespace(frame)
    steps = xp.asarray(future_steps, dtype=xp.int32)
    return xp.minimum(xp.asarray(frame)[..., None] + steps, xp.asarray(last)[..., None])


def _namespace(x):
    import jax.numpy as jnp

    return np if isinstance(x, (np.ndarray, np.generic, int)) else jnp
