"""Hand trajectories: bare wrist poses over time (a video hand tracker's, a teleoperation log's, a glove's),
what `wbm plan` plans a whole-body motion from when there is no demo.

Two files hold the same content.

**CSV** (`.csv`): a header row naming the columns, then one row per sample; `#` lines before the header are
comments; one may declare the wrist frame (`# wrist_frame: mano`, default `g1`) and one the format and version
(`# wbm.hand_traj v1`, as written by `save_hand_traj_csv`; optional).

| column | unit | meaning |
|---|---|---|
| `time` | s | sample time; strictly increasing, any spacing (irregular included) |
| `left_wrist_x, left_wrist_y, left_wrist_z` | m | left wrist position, world frame, z up, floor at z = 0 |
| `left_wrist_qw, left_wrist_qx, left_wrist_qy, left_wrist_qz` | | its orientation, a unit quaternion wxyz |
| `right_wrist_*` | | the same for the right wrist |
| `left_hand_thumb_0_joint`, ... (optional) | rad | Dex3 finger joints, named as the robot's (`HAND_JOINTS`) |

Either hand's seven wrist columns may be left out (that hand is unconstrained throughout), and a row may leave a
hand's seven cells empty or `nan` (not tracked on that sample: the planner fills it in). A side's finger columns
come all seven together; missing or NaN finger values are interpolated over time (the open hand, all 0, where
a side has none).

**npz** (format `"wbm.hand_traj"`, version 1): `time (T,)`, `wrist_pos (T, 2, 3)`, `wrist_quat (T, 2, 4)` wxyz
(left, right; NaN where a hand is not tracked), optional `hand_joint_pos (T, 14)` (`HAND_JOINTS`, NaN allowed)
and `wrist_frame` (a string, default `"g1"`).

Wrist frames (`wrist_frame`): `"g1"`: the pose is the G1 `*_wrist_yaw_link`'s (x along the fingers; the palm,
the side the Dex3 fingers close toward, faces -y on the left hand and +y on the right); `"mano"`: a human
wrist as in a demo (x from the wrist to the middle knuckle, palm toward -z), turned into the G1's by
`wbm.motion.plan.human_wrist_to_g1_wrist`.

Bad input raises `HandTrajFormatError`, one line naming the file, the column (or field) and the expectation:
unknown, duplicate or missing columns, a time that does not increase, non-unit quaternions, positions that look
like millimetres or centimetres, too few samples.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import Sequence

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.errors import WbmError
from wbm.fileio import atomic_savez, atomic_write_text, npz_format, read_npz_of_format
from wbm.math import quat_normalize, quat_rotate, quat_sign_continuous, quat_slerp
from wbm.motion.kinematics import body_poses, g1_mj_model, stand_target_poses

HAND_TRAJ_FORMAT = "wbm.hand_traj"
HAND_TRAJ_VERSION = 1
WRIST_FRAMES = ("g1", "mano")
SIDES = ("left", "right")
WRIST_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz")
WRIST_COLUMNS = tuple(tuple(f"{side}_wrist_{f}" for f in WRIST_FIELDS) for side in SIDES)  # (2, 7)
FINGER_COLUMNS = (c.HAND_JOINTS_LEFT, c.HAND_JOINTS_RIGHT)
QUAT_NORM_TOLERANCE = 0.01  # |norm - 1|; a tracker's float32 output is within 1e-6, a wrong column is far off
# Wrists a G1 could reach lie within 2 m of the floor; a world frame may sit a few metres from its origin. Values
# past 10 m are millimetres or centimetres (a standing wrist at 0.9 m reads 900 or 90).
MAX_POSITION_M = 10.0
MIN_SAMPLES = 2
MIN_PLAN_FRAMES = 8  # as `wbm eval plan`'s shortest window
SNAP_S = 1e-5  # s: a grid time this close to a sample is on it (a CSV's 6-decimal times are 5e-7 s off)
PLAN_FPS = 30.0  # the planners' rate (the inpainting model's; the IK plans at it too)


class HandTrajFormatError(WbmError, ValueError):
    """A hand-trajectory file that does not follow the format (module docstring)."""


@dataclasses.dataclass(frozen=True, eq=False)
class HandTrajectory:
    """Wrist poses over time, as read from a file.

    Attributes:
        time: (T,) s, strictly increasing.
        wrist_pos: (T, 2, 3) m, world (left, right); NaN where a hand is not tracked.
        wrist_quat: (T, 2, 4) unit wxyz; NaN where not tracked.
        hand_joint_pos: (T, 14) Dex3 joints (`HAND_JOINTS`) or None; NaN where not given.
        wrist_frame: "g1" or "mano" (module docstring).
        source: the file it came from.
    """

    time: np.ndarray
    wrist_pos: np.ndarray
    wrist_quat: np.ndarray
    hand_joint_pos: np.ndarray | None = None
    wrist_frame: str = "g1"
    source: str = ""

    @property
    def known(self) -> np.ndarray:
        """(T, 2) bool: the hand is tracked on the sample."""
        return np.isfinite(self.wrist_pos).all(-1) & np.isfinite(self.wrist_quat).all(-1)

    @property
    def num_samples(self) -> int:
        return int(self.time.shape[0])


@dataclasses.dataclass(frozen=True, eq=False)
class WristTargets:
    """A hand trajectory on a uniform grid, G1 `*_wrist_yaw_link` frames.

    Attributes:
        pos: (F, 2, 3) m, world; NaN where unknown.
        quat: (F, 2, 4) wxyz; NaN where unknown.
        known: (F, 2) bool.
        hand_joint_pos: (F, 14) Dex3 joints (finite) or None.
        fps: grid rate; frame k is at `time_start + k / fps`.
        time_start: s, the trajectory's first sample time.
    """

    pos: np.ndarray
    quat: np.ndarray
    known: np.ndarray
    hand_joint_pos: np.ndarray | None
    fps: float
    time_start: float = 0.0

    @property
    def num_frames(self) -> int:
        return int(self.pos.shape[0])


# ---------------------------------------------------------------------------
# Validation shared by both files


def validate_hand_trajectory(traj: HandTrajectory, where: str, lines: Sequence[int] | None = None) -> HandTrajectory:
    """Check `traj` (module docstring) and return it with its quaternions normalized.

    `lines`: the file line of each sample (a CSV's), named in messages; else samples are named by index."""
    def at(r: int) -> str:  # where sample r is, for a message
        return f"line {lines[r]}" if lines is not None else f"sample {r}"

    rows_word = "data rows" if lines is not None else "samples"
    t = np.asarray(traj.time, dtype=np.float64)
    pos = np.asarray(traj.wrist_pos, dtype=np.float64)
    quat = np.asarray(traj.wrist_quat, dtype=np.float64)
    T = t.shape[0] if t.ndim == 1 else -1
    if t.ndim != 1:
        raise HandTrajFormatError(f"{where}: time has shape {t.shape}, expected (T,)")
    if pos.shape != (T, 2, 3) or quat.shape != (T, 2, 4):
        raise HandTrajFormatError(f"{where}: wrist_pos / wrist_quat have shapes {pos.shape} / {quat.shape}, "
                                  f"expected ({T}, 2, 3) / ({T}, 2, 4)")
    if traj.wrist_frame not in WRIST_FRAMES:
        raise HandTrajFormatError(f"{where}: wrist_frame is {traj.wrist_frame!r}, expected one of {WRIST_FRAMES}")
    if T < MIN_SAMPLES:
        raise HandTrajFormatError(f"{where}: time has {T} {rows_word}, expected at least {MIN_SAMPLES}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise HandTrajFormatError(f"{where}: time is {t[bad[0]]} on {at(int(bad[0]))}, expected a finite number (s)")
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        k = int(bad[0])
        raise HandTrajFormatError(f"{where}: time goes from {t[k]:g} to {t[k + 1]:g} s at {at(k + 1)}, "
                                  f"expected strictly increasing times")
    frames = int(math.floor((t[-1] - t[0]) * PLAN_FPS + 1e-4)) + 1
    if frames < MIN_PLAN_FRAMES:
        raise HandTrajFormatError(f"{where}: time spans {t[-1] - t[0]:.3g} s ({frames} frames at {PLAN_FPS:g} fps), "
                                  f"expected at least {(MIN_PLAN_FRAMES - 1) / PLAN_FPS:.3g} s ({MIN_PLAN_FRAMES} frames)")
    values = np.concatenate([pos, quat], -1)  # (T, 2, 7)
    for k, side in enumerate(SIDES):
        v = values[:, k]
        nan = np.isnan(v)
        partial = np.flatnonzero(nan.any(-1) & ~nan.all(-1))
        if partial.size:
            r = int(partial[0])
            missing = [WRIST_COLUMNS[k][j] for j in np.flatnonzero(nan[r])]
            raise HandTrajFormatError(f"{where}: {', '.join(missing)} is NaN on {at(r)} but the {side} wrist's "
                                      f"other values are not; expected all 7 numbers of a tracked hand, or all NaN")
        inf = np.argwhere(np.isinf(v))
        if inf.size:
            r, j = (int(i) for i in inf[0])
            raise HandTrajFormatError(f"{where}: {WRIST_COLUMNS[k][j]} is {v[r, j]} on {at(r)}, expected a finite number")
    known = np.isfinite(values).all(-1)  # (T, 2)
    if not known.any():
        raise HandTrajFormatError(f"{where}: none of the {rows_word} tracks either hand (every wrist value is NaN or the "
                                  f"columns are missing), expected {', '.join(WRIST_COLUMNS[0][:3])}... on some")
    for k in range(2):
        p = np.abs(pos[known[:, k], k])
        if p.size and p.max() > MAX_POSITION_M:
            r, j = np.unravel_index(int(np.argmax(np.where(known[:, k, None], np.abs(pos[:, k]), 0.0))), (T, 3))
            raise HandTrajFormatError(
                f"{where}: {WRIST_COLUMNS[k][j]} is {pos[r, k, j]:g} on {at(r)}, which looks like millimetres "
                f"or centimetres; expected metres (|value| <= {MAX_POSITION_M:g})")
        norm = np.linalg.norm(quat[:, k], axis=-1)
        off = np.flatnonzero(known[:, k] & (np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE))
        if off.size:
            r = int(off[0])
            cols = ", ".join(WRIST_COLUMNS[k][3:])
            raise HandTrajFormatError(f"{where}: {cols} on {at(r)} has norm {norm[r]:.4g}, expected a unit "
                                      f"quaternion wxyz (norm 1 +- {QUAT_NORM_TOLERANCE:g})")
    quat = np.where(known[..., None], quat / np.where(known, np.linalg.norm(quat, axis=-1), 1.0)[..., None], np.nan)
    hand = traj.hand_joint_pos
    if hand is not None:
        hand = np.asarray(hand, dtype=np.float64)
        if hand.shape != (T, c.NUM_HAND_JOINTS):
            raise HandTrajFormatError(f"{where}: hand_joint_pos has shape {hand.shape}, expected ({T}, {c.NUM_HAND_JOINTS})")
        inf = np.argwhere(np.isinf(hand))
        if inf.size:
            r, j = (int(i) for i in inf[0])
            raise HandTrajFormatError(f"{where}: {c.HAND_JOINTS[j]} is {hand[r, j]} on {at(r)}, expected a finite number (rad) or NaN")
        lo, hi = dex3_joint_ranges()
        out = np.argwhere(np.isfinite(hand) & ((hand < lo - 1e-3) | (hand > hi + 1e-3)))
        if out.size:
            r, j = (int(i) for i in out[0])
            raise HandTrajFormatError(f"{where}: {c.HAND_JOINTS[j]} is {hand[r, j]:.4g} rad on {at(r)}, expected "
                                      f"the Dex3 joint range [{lo[j]:.3g}, {hi[j]:.3g}] rad")
    return dataclasses.replace(traj, time=t, wrist_pos=np.where(known[..., None], pos, np.nan), wrist_quat=quat,
                               hand_joint_pos=hand)


def dex3_joint_ranges() -> tuple[np.ndarray, np.ndarray]:
    """Dex3 joint ranges `(14,)`, `(14,)` rad, from the compiled G1 model."""
    model = g1_mj_model()
    rng = np.array([model.jnt_range[model.joint(name).id] for name in c.HAND_JOINTS])
    return rng[:, 0], rng[:, 1]


# ---------------------------------------------------------------------------
# Files


def is_hand_traj_csv(path: str | os.PathLike) -> bool:
    """Whether a CSV's first non-comment line is a hand-trajectory header (it names `time` and a wrist column)."""
    header = _csv_lines(pathlib.Path(path))[1]
    names = [n.strip() for n in header[1].split(",")] if header else []
    return "time" in names or any(n in names for cols in WRIST_COLUMNS for n in cols)


def _csv_lines(path: pathlib.Path) -> tuple[list[str], tuple[int, str] | None, list[tuple[int, str]]]:
    """(comment lines, (line number, header) or None, [(line number, data line)]) of a CSV; blank lines dropped."""
    comments, header, rows = [], None, []
    with open(path, encoding="utf-8-sig") as f:
        for number, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            if header is None and line.startswith("#"):
                comments.append(line[1:].strip())
            elif header is None:
                header = (number, line)
            else:
                rows.append((number, line))
    return comments, header, rows


def load_hand_traj_csv(path: str | os.PathLike) -> HandTrajectory:
    """Read and validate a hand-trajectory CSV (module docstring)."""
    path = pathlib.Path(path)
    where = str(path)
    comments, header, rows = _csv_lines(path)
    wrist_frame = "g1"
    for line in comments:
        if line.startswith(f"{HAND_TRAJ_FORMAT} v"):  # the line `save_hand_traj_csv` writes first
            words = line[len(HAND_TRAJ_FORMAT) + 2:].split()
            version = words[0] if words else ""
            if version != str(HAND_TRAJ_VERSION):
                raise HandTrajFormatError(f"{where}: '# {line}' declares version {version!r}, expected {HAND_TRAJ_VERSION}")
        key, sep, value = line.partition(":")
        if sep and key.strip() == "wrist_frame":
            wrist_frame = value.strip()
            if wrist_frame not in WRIST_FRAMES:
                raise HandTrajFormatError(f"{where}: '# wrist_frame: {wrist_frame}', expected one of {WRIST_FRAMES}")
    if header is None:
        raise HandTrajFormatError(f"{where}: no header row, expected one naming time, {', '.join(WRIST_COLUMNS[0])}, ...")
    names = [n.strip() for n in header[1].split(",")]
    expected_all = ("time",) + WRIST_COLUMNS[0] + WRIST_COLUMNS[1] + FINGER_COLUMNS[0] + FINGER_COLUMNS[1]
    for n in names:
        if names.count(n) > 1:
            raise HandTrajFormatError(f"{where}: column {n!r} appears {names.count(n)} times in the header (line {header[0]})")
        if n not in expected_all:
            raise HandTrajFormatError(
                f"{where}: unknown column {n!r} in the header (line {header[0]}); expected time, "
                f"left_wrist_/right_wrist_ + {'/'.join(WRIST_FIELDS)} and optional Dex3 finger joints "
                f"({FINGER_COLUMNS[0][0]}, ...)")
    if "time" not in names:
        raise HandTrajFormatError(f"{where}: column 'time' is missing from the header (line {header[0]}), expected time in s")
    groups = [(f"{SIDES[k]} wrist", WRIST_COLUMNS[k]) for k in range(2)] + [(f"{SIDES[k]} fingers", FINGER_COLUMNS[k]) for k in range(2)]
    for label, cols in groups:
        have = [n for n in cols if n in names]
        if have and len(have) < len(cols):
            missing = [n for n in cols if n not in names]
            raise HandTrajFormatError(f"{where}: column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                                      f"missing; the {label} has {', '.join(have)}, expected all {len(cols)} together")
    if not any(n in names for n in WRIST_COLUMNS[0] + WRIST_COLUMNS[1]):
        raise HandTrajFormatError(f"{where}: no wrist columns, expected {', '.join(WRIST_COLUMNS[0])} and/or the right_wrist_* ones")
    data = np.full((len(rows), len(names)), np.nan)
    for r, (number, line) in enumerate(rows):
        cells = line.split(",")
        if len(cells) != len(names):
            raise HandTrajFormatError(f"{where}: line {number} has {len(cells)} cells, expected {len(names)} (the header's columns)")
        for j, cell in enumerate(cells):
            cell = cell.strip()
            if cell == "" or cell.lower() == "nan":
                continue
            try:
                data[r, j] = float(cell)
            except ValueError:
                raise HandTrajFormatError(f"{where}: {names[j]} is {cell!r} on line {number}, expected a number "
                                          f"(or empty / nan: not tracked)") from None
    T = len(rows)
    column = {n: data[:, j] for j, n in enumerate(names)}
    nan = np.full(T, np.nan)
    time = column["time"]
    bad = np.flatnonzero(np.isnan(time))
    if bad.size:
        raise HandTrajFormatError(f"{where}: time is empty on line {rows[bad[0]][0]}, expected a number (s) on every row")
    values = np.stack([np.stack([column.get(n, nan) for n in WRIST_COLUMNS[k]], -1) for k in range(2)], 1)  # (T, 2, 7)
    hand = None
    if any(n in names for n in FINGER_COLUMNS[0] + FINGER_COLUMNS[1]):
        hand = np.stack([column.get(n, nan) for n in c.HAND_JOINTS], -1)  # (T, 14)
    traj = HandTrajectory(time, values[..., :3], values[..., 3:], hand, wrist_frame, where)
    return validate_hand_trajectory(traj, where, lines=[number for number, _ in rows])


def load_hand_traj_npz(path: str | os.PathLike) -> HandTrajectory:
    """Read and validate a hand-trajectory npz (module docstring)."""
    path = pathlib.Path(path)
    where = str(path)
    data = read_npz_of_format(path, HAND_TRAJ_FORMAT, HandTrajFormatError)
    version = data.get("version")
    if version is None or version.shape != () or int(version) != HAND_TRAJ_VERSION:
        raise HandTrajFormatError(f"{where}: version is {None if version is None else version.tolist()}, expected {HAND_TRAJ_VERSION}")
    for key in ("time", "wrist_pos", "wrist_quat"):
        if key not in data:
            raise HandTrajFormatError(f"{where}: field {key!r} is missing")
        if data[key].dtype.kind not in "fiu":
            raise HandTrajFormatError(f"{where}: field {key!r} has dtype {data[key].dtype}, expected numbers")
    frame = data.get("wrist_frame", np.asarray("g1"))
    if frame.shape != () or frame.dtype.kind != "U":
        raise HandTrajFormatError(f"{where}: field 'wrist_frame' is not a string, expected one of {WRIST_FRAMES}")
    traj = HandTrajectory(data["time"], data["wrist_pos"], data["wrist_quat"], data.get("hand_joint_pos"), str(frame), where)
    return validate_hand_trajectory(traj, where)


def load_hand_traj(path: str | os.PathLike) -> HandTrajectory:
    """A hand-trajectory CSV or npz (by suffix)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise HandTrajFormatError(f"{path}: no such file (expected a hand-trajectory .csv or .npz)")
    return load_hand_traj_csv(path) if path.suffix.lower() == ".csv" else load_hand_traj_npz(path)


def save_hand_traj_npz(path: str | os.PathLike, traj: HandTrajectory) -> pathlib.Path:
    """Validate and write `traj` as a hand-trajectory npz, atomically."""
    path = pathlib.Path(path)
    traj = validate_hand_trajectory(traj, str(path))
    arrays = {"format": np.asarray(HAND_TRAJ_FORMAT), "version": np.asarray(HAND_TRAJ_VERSION, dtype=np.int64),
              "time": traj.time, "wrist_pos": traj.wrist_pos, "wrist_quat": traj.wrist_quat,
              "wrist_frame": np.asarray(traj.wrist_frame)}
    if traj.hand_joint_pos is not None:
        arrays["hand_joint_pos"] = traj.hand_joint_pos
    atomic_savez(path, arrays)
    return path


def save_hand_traj_csv(path: str | os.PathLike, traj: HandTrajectory, sides: tuple[str, ...] = SIDES,
                       fingers: bool = True) -> pathlib.Path:
    """Validate and write `traj` as a hand-trajectory CSV, atomically: the columns of `sides` (and their finger
    joints when `fingers` and the trajectory has them); untracked cells are written empty. Floats with 6
    decimals (1 um, 1e-6 of a quaternion)."""
    path = pathlib.Path(path)
    traj = validate_hand_trajectory(traj, str(path))
    ks = [SIDES.index(s) for s in sides]
    cols: list[tuple[str, np.ndarray]] = [("time", traj.time)]
    values = np.concatenate([traj.wrist_pos, traj.wrist_quat], -1)
    for k in ks:
        cols += [(n, values[:, k, j]) for j, n in enumerate(WRIST_COLUMNS[k])]
    if fingers and traj.hand_joint_pos is not None:
        for k in ks:
            cols += [(n, traj.hand_joint_pos[:, c.HAND_JOINTS.index(n)]) for n in FINGER_COLUMNS[k]]
    lines = [f"# {HAND_TRAJ_FORMAT} v{HAND_TRAJ_VERSION} (wbm.motion.hand_traj)", f"# wrist_frame: {traj.wrist_frame}",
             ",".join(n for n, _ in cols)]
    for r in range(traj.num_samples):
        lines.append(",".join("" if not np.isfinite(v[r]) else f"{v[r]:.6f}" for _, v in cols))
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------
# Resampling and placement


def hand_traj_from_motion(motion, source: str = "") -> HandTrajectory:
    """The G1 `*_wrist_yaw_link` poses of a motion (MuJoCo FK, its world) and its Dex3 joints as a hand trajectory."""
    pos, quat = body_poses(motion, c.WRIST_BODIES)
    time = np.arange(motion.num_frames) / float(motion.fps)
    return HandTrajectory(time, pos, quat, motion.hand_joint_pos, "g1", source)


def _interp_hand_joints(time: np.ndarray, hand: np.ndarray | None, t: np.ndarray) -> np.ndarray:
    """Dex3 joints `(F, 14)` at times `t`: each joint linearly through its finite samples (held past the ends),
    0 (open) for a joint with none."""
    out = np.zeros((len(t), c.NUM_HAND_JOINTS))
    if hand is None:
        return out
    for j in range(c.NUM_HAND_JOINTS):
        ok = np.isfinite(hand[:, j])
        if ok.any():
            out[:, j] = np.interp(t, time[ok], hand[ok, j])
    return out


def resample_hand_trajectory(traj: HandTrajectory, fps: float = PLAN_FPS) -> WristTargets:
    """`traj` on the grid `time[0] + k / fps` (k = 0 .. floor(duration * fps)), in G1 wrist frames.

    A grid time between two samples is known for a hand when both samples track it: the position is
    interpolated linearly and the orientation by slerp; a grid time on a sample (the first, or a grid point
    that falls on one) takes that sample. Untracked samples therefore leave the grid frames around them
    unknown, which the planners fill in (the inpainting model's known mask)."""
    from wbm.motion.plan import human_wrist_to_g1_wrist  # inside: wbm.motion.plan imports this module

    time = traj.time
    F = int(math.floor((time[-1] - time[0]) * fps + 1e-4)) + 1  # 1e-4 frames: times written rounded
    t = time[0] + np.arange(F) / fps
    i1 = np.clip(np.searchsorted(time, t, side="right"), 1, len(time) - 1)
    i0 = i1 - 1
    w = np.clip((t - time[i0]) / (time[i1] - time[i0]), 0.0, 1.0)  # (F,)
    on0, on1 = t - time[i0] <= SNAP_S, time[i1] - t <= SNAP_S  # a grid time on a sample needs only that sample
    w = np.where(on0, 0.0, np.where(on1, 1.0, w))
    known_s = traj.known
    known = (known_s[i0] | on1[:, None]) & (known_s[i1] | on0[:, None])  # (F, 2)
    pos_s = np.nan_to_num(traj.wrist_pos)
    quat_s = np.where(known_s[..., None], traj.wrist_quat, np.array([1.0, 0.0, 0.0, 0.0]))
    if traj.wrist_frame == "mano":
        pos_s, quat_s = human_wrist_to_g1_wrist(pos_s, quat_s)
    pos = (1.0 - w)[:, None, None] * pos_s[i0] + w[:, None, None] * pos_s[i1]
    quat = np.asarray(quat_slerp(quat_s[i0], quat_s[i1], np.broadcast_to(w[:, None], (F, 2))))
    quat = np.stack([quat_sign_continuous(quat[:, k]) for k in range(2)], 1)
    pos = np.where(known[..., None], pos, np.nan)
    quat = np.where(known[..., None], quat, np.nan)
    hand = _interp_hand_joints(time, traj.hand_joint_pos, t) if traj.hand_joint_pos is not None else None
    return WristTargets(pos, quat, known, hand, float(fps), float(time[0]))


def standing_wrist_standoff() -> float:
    """Horizontal distance (m) from the standing G1's pelvis forward to its wrists' midpoint (0.097 m: every
    library clip starts there); the default placement puts the robot's standing wrists at the trajectory's
    first wrist midpoint."""
    pos, _ = stand_target_poses()
    return float(pos.mean(axis=0)[0])


def robot_frame_from_hand_targets(targets: WristTargets, standoff: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World pose of the robot frame for wrist targets with no objects: pos (3,) on the floor, yaw quat (4,) wxyz.

    Start: each hand's first known pose. Facing: horizontally perpendicular to the left-to-right wrist line (the
    left hand on the robot's left), when both hands are known and at least 5 cm apart horizontally; else the
    mean horizontal direction of the wrists' x axes (G1 frame: along the fingers); else +x. The pelvis stands
    `standoff` m (default `standing_wrist_standoff`) behind the start wrists' midpoint along the facing."""
    standoff = standing_wrist_standoff() if standoff is None else float(standoff)
    first = [int(np.argmax(targets.known[:, k])) if targets.known[:, k].any() else None for k in range(2)]
    pts = [targets.pos[f, k] for k, f in enumerate(first) if f is not None]
    quats = [targets.quat[f, k] for k, f in enumerate(first) if f is not None]
    mid = np.mean(pts, axis=0)
    heading = np.zeros(2)
    if len(pts) == 2:
        lr = (pts[0] - pts[1])[:2]
        if np.linalg.norm(lr) >= 0.05:
            heading = np.array([lr[1], -lr[0]])  # (left - right) turned by -90 deg
    if np.linalg.norm(heading) < 1e-9:
        heading = np.sum([np.asarray(quat_rotate(q, np.array([1.0, 0.0, 0.0])))[:2] for q in quats], axis=0)
    if np.linalg.norm(heading) < 1e-6:
        heading = np.array([1.0, 0.0])
    heading = heading / np.linalg.norm(heading)
    yaw = math.atan2(heading[1], heading[0])
    return robot_frame_at(mid[0] - standoff * heading[0], mid[1] - standoff * heading[1], yaw)


def robot_frame_at(x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The robot frame at (x, y) on the floor facing `yaw` (rad, about z): pos (3,), quat (4,) wxyz."""
    return np.array([float(x), float(y), 0.0]), np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def fill_unknown_targets(pos: np.ndarray, quat: np.ndarray, known: np.ndarray, rest_pos: np.ndarray,
                         rest_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Targets `(F, 2, 3)`, `(F, 2, 4)` with every unknown entry filled, for a planner that takes no mask (the
    IK): between known frames by linear / slerp interpolation, before the first and after the last held, and a
    hand never known at `rest_pos[k]`, `rest_quat[k]` (the standing wrists)."""
    pos, quat = np.array(pos, dtype=np.float64), np.array(quat, dtype=np.float64)
    F = pos.shape[0]
    frames = np.arange(F)
    for k in range(2):
        idx = np.flatnonzero(known[:, k])
        if idx.size == 0:
            pos[:, k], quat[:, k] = rest_pos[k], rest_quat[k]
            continue
        j1 = np.clip(np.searchsorted(idx, frames, side="left"), 0, idx.size - 1)
        j0 = np.clip(np.where(idx[j1] > frames, j1 - 1, j1), 0, idx.size - 1)
        a, b = idx[j0], idx[j1]
        w = np.where(b > a, (frames - a) / np.maximum(b - a, 1), 0.0).clip(0.0, 1.0)
        pos[:, k] = (1.0 - w)[:, None] * pos[a, k] + w[:, None] * pos[b, k]
        quat[:, k] = np.asarray(quat_normalize(quat_slerp(quat[a, k], quat[b, k], w)))
    return pos, quat


# ---------------------------------------------------------------------------
# What `wbm plan` reads

PLAN_INPUTS = ("wbm.demo", HAND_TRAJ_FORMAT, "wbm.motion")
PLAN_INPUT_WANTED = ("a demo (format wbm.demo), a hand trajectory (format wbm.hand_traj, or a CSV with a "
                     "time,left_wrist_x,... header) or a G1 motion (format wbm.motion, or a LAFAN1 / BONES-SEED G1 CSV)")


def plan_input_kind(path: str | os.PathLike) -> str:
    """What `wbm plan` was given: "demo", "hand_traj" or "motion" (a G1 clip); `HandTrajFormatError` else.

    A CSV is a hand trajectory when its header names `time` or a wrist column, else a G1 motion CSV;
    an npz by its `format` field."""
    path = pathlib.Path(path)
    if path.suffix.lower() == ".csv" and path.is_file():
        return "hand_traj" if is_hand_traj_csv(path) else "motion"
    if not path.exists():
        raise HandTrajFormatError(f"{path}: no such file (expected {PLAN_INPUT_WANTED})")
    fmt = npz_format(path, PLAN_INPUTS, HandTrajFormatError, wanted=PLAN_INPUT_WANTED)
    return {"wbm.demo": "demo", HAND_TRAJ_FORMAT: "hand_traj", "wbm.motion": "motion"}[fmt]


def scale_about_start(traj: HandTrajectory, scale: float) -> HandTrajectory:
    """`traj` with its wrist positions scaled by `scale` about the floor point under the first tracked wrists'
    midpoint (heights from the floor, horizontal offsets from that point): an adult's motion shrunk to the
    1.3 m G1's size, say. Orientations and times unchanged."""
    if scale <= 0 or not math.isfinite(scale):
        raise HandTrajFormatError(f"{traj.source}: scale {scale}, expected a positive number")
    if scale == 1.0:
        return traj
    tracked = [k for k in range(2) if traj.known[:, k].any()]
    mid = np.mean([traj.wrist_pos[int(np.argmax(traj.known[:, k])), k] for k in tracked], axis=0)
    anchor = np.array([mid[0], mid[1], 0.0])
    return dataclasses.replace(traj, wrist_pos=anchor + scale * (traj.wrist_pos - anchor))


def targets_to_plan(path: str | os.PathLike, kind: str, standoff: float | None = None,
                    robot_frame: tuple[float, float, float] | None = None, fps: float = PLAN_FPS,
                    wrist_frame: str | None = None, scale: float = 1.0
                    ) -> tuple[WristTargets, np.ndarray, np.ndarray, dict]:
    """The wrist targets of a hand trajectory or a G1 motion file at `fps`, the robot frame they are planned in
    (pos (3,), quat (4,)) and the settings that chose it.

    `wrist_frame` ("g1" / "mano") overrides a hand trajectory's own; `scale` scales it (`scale_about_start`).
    Placement: `robot_frame` (x, y, yaw rad) when given; else a hand trajectory by
    `robot_frame_from_hand_targets(standoff)`, a motion by its own pelvis at the first frame (heading only, as
    `wbm eval plan`), or by `robot_frame_from_hand_targets` when `standoff` is given."""
    from wbm.motion.plan import robot_frame_from_motion  # inside: wbm.motion.plan imports this module

    path = pathlib.Path(path)
    if kind == "hand_traj":
        traj = load_hand_traj(path)
    elif kind == "motion":
        from wbm.motion.loaders import load_motion_any

        motion = load_motion_any(path)
        traj = hand_traj_from_motion(motion, str(path))
    else:
        raise ValueError(f"targets_to_plan: kind {kind!r}, expected 'hand_traj' or 'motion'")
    if kind == "hand_traj" and wrist_frame is not None:
        if wrist_frame not in WRIST_FRAMES:
            raise HandTrajFormatError(f"{path}: wrist frame {wrist_frame!r}, expected one of {WRIST_FRAMES}")
        traj = dataclasses.replace(traj, wrist_frame=wrist_frame)
    traj = scale_about_start(traj, scale)
    targets = resample_hand_trajectory(traj, fps)
    settings: dict = {"input": kind, "wrist_frame": traj.wrist_frame, "scale": float(scale)}
    if robot_frame is not None:
        robot_pos, robot_quat = robot_frame_at(*robot_frame)
        settings["placement"] = {"robot_frame": [float(v) for v in robot_frame]}
    elif kind == "motion" and standoff is None:
        robot_pos, robot_quat = robot_frame_from_motion(motion)
        settings["placement"] = "the clip's pelvis at its first frame"
    else:
        standoff = standing_wrist_standoff() if standoff is None else float(standoff)
        robot_pos, robot_quat = robot_frame_from_hand_targets(targets, standoff)
        settings["placement"] = {"standoff": standoff}
    return targets, robot_pos, robot_quat, settings
