"""Readers of public G1 motion files and of motion libraries (directories of clips).

Two public layouts (see `shared/facts/reference_numbers.md`):

* **LAFAN1 G1 retargeting CSV** (Unitree's LAFAN1 retargeting release): no header,
  30 fps, 36 columns per row: root x, y, z (m), root quaternion **x, y, z, w**,
  then the 29 G1 body joint angles (rad) in URDF order (`constants.BODY_JOINTS`).
* **BONES-SEED G1 CSV**: a header row `Frame, root_translateX, root_translateY,
  root_translateZ, root_rotateX, root_rotateY, root_rotateZ, <joint>_dof...`,
  120 fps, root translation in **cm**, root rotation in **degrees** as extrinsic
  X-Y-Z Euler angles (R = Rz Ry Rx), joint angles in **degrees**.

BONES-SEED joint-column mapping (an assumption, stated so it can be checked):
a column `<name>_dof` is the G1 MuJoCo/URDF joint `<name>` (public converters
strip the `_dof` suffix: `left_hip_pitch_joint_dof` -> `left_hip_pitch_joint`).
A stem without the `_joint` suffix (`left_hip_pitch_dof`) is read as
`left_hip_pitch_joint`. Columns are matched by name, not by position; extra
`_dof` columns for joints the G1 29-DoF model lacks (e.g. head joints) are
ignored and listed in `meta["ignored_columns"]`; a missing G1 joint is an error.

Unit mix-ups are caught by range: a joint angle past pi + 0.2 rad can only be
degrees (every G1 limit is within +-3.09 rad); a BONES-SEED clip whose joint
angles all stay within +-pi "degrees" is almost surely in radians; a LAFAN root
height above 3 m is centimetres.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
from typing import Iterable, Sequence

import numpy as np

from robots.g1_dex3.constants import BODY_JOINTS, NUM_BODY_JOINTS
from wbm.math import euler_xyz_to_quat, quat_normalize, quat_xyzw_to_wxyz
from wbm.motion.format import Motion, MotionFormatError, load_motion, resample_motion, save_motion, validate_motion

LAFAN1_FPS = 30.0
BONES_SEED_FPS = 120.0
LAFAN1_NUM_COLUMNS = 7 + NUM_BODY_JOINTS  # 36
BONES_ROOT_COLUMNS = (
    "Frame",
    "root_translateX",
    "root_translateY",
    "root_translateZ",
    "root_rotateX",
    "root_rotateY",
    "root_rotateZ",
)
_RAD_LIMIT = np.pi + 0.2  # no G1 joint range goes past 3.09 rad
_QUAT_NORM_TOL = 1e-2  # CSVs are printed with few digits


def _decimals(cell: str) -> int:
    """Digits after the decimal point of a printed number (`-0.303772e-01` -> 6)."""
    mantissa = cell.strip().lower().split("e", 1)[0]
    return len(mantissa.split(".", 1)[1]) if "." in mantissa else 0


def _read_numeric_rows(path: pathlib.Path, skip_header: bool) -> tuple[list[str] | None, np.ndarray]:
    """Rows of a comma-separated file as a float array `(T, C)`; every row must
    have the same column count (the error names the first offending line).

    A file cut short (a copy or download that stopped) ends without a newline; its
    last row is refused when it has fewer columns, or when its last value has fewer
    decimals than every other row prints in that column (`-0.30` for `-0.303772`).
    """
    text = path.read_text(encoding="utf-8-sig")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise MotionFormatError(f"{path}: empty file")
    cut = not text.endswith(("\n", "\r"))
    header = None
    if skip_header:
        header = [c.strip() for c in lines[0].split(",")]
        lines = lines[1:]
        if not lines:
            raise MotionFormatError(f"{path}: header only, no frames")
    num_cols = len(header) if header is not None else len(lines[0].split(","))
    rows = np.empty((len(lines), num_cols), dtype=np.float64)
    first_line = 2 if skip_header else 1
    cut_hint = " (the file does not end with a newline: it looks cut short)"
    for i, ln in enumerate(lines):
        cells = ln.split(",")
        last = i == len(lines) - 1
        if len(cells) != num_cols:
            raise MotionFormatError(
                f"{path}: line {i + first_line} has {len(cells)} columns, expected {num_cols}"
                + (" (as in the header)" if header is not None else " (as in the first line)")
                + (cut_hint if last and cut else "")
            )
        try:
            rows[i] = [float(c) for c in cells]
        except ValueError:
            raise MotionFormatError(
                f"{path}: line {i + first_line} has a non-numeric value: {ln[:80]!r}" + (cut_hint if last and cut else "")
            ) from None
    if cut and len(lines) > 1:
        end = lines[-1].split(",")[-1]
        printed = min(_decimals(ln.rsplit(",", 1)[-1]) for ln in lines[:-1])
        if _decimals(end) < printed:
            raise MotionFormatError(
                f"{path}: line {len(lines) - 1 + first_line}, column {num_cols} reads {end.strip()!r} with "
                f"{_decimals(end)} decimals where every other row prints {printed} or more{cut_hint}"
            )
    return header, rows


def _check_finite(path: pathlib.Path, field: str, arr: np.ndarray, first_line: int) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise MotionFormatError(
            f"{path}: {field} has NaN/inf at line {int(row) + first_line}, column {int(col) + 1}, expected finite values"
        )


def load_lafan1_csv(path: str | os.PathLike, fps: float = LAFAN1_FPS) -> Motion:
    """Read a LAFAN1 G1 retargeting CSV (no header, 36 columns, xyzw, rad) as a Motion.

    Raises:
        MotionFormatError: wrong column count, NaN, a non-unit quaternion,
            joint angles in degrees, root height in centimetres.
    """
    path = pathlib.Path(path)
    first = path.read_text(encoding="utf-8-sig").lstrip().split("\n", 1)[0]
    if first.split(",")[0].strip().lower() == "frame":
        raise MotionFormatError(f"{path}: has a header row starting with 'Frame'; that is the BONES-SEED layout (use load_bones_seed_csv)")
    _, rows = _read_numeric_rows(path, skip_header=False)
    if rows.shape[1] != LAFAN1_NUM_COLUMNS:
        raise MotionFormatError(
            f"{path}: has {rows.shape[1]} columns, expected {LAFAN1_NUM_COLUMNS} "
            f"(root xyz, root quaternion xyzw, {NUM_BODY_JOINTS} joints)"
        )
    _check_finite(path, "row", rows, first_line=1)
    root_pos = rows[:, 0:3]
    quat_xyzw = rows[:, 3:7]
    joint_pos = rows[:, 7:]
    norms = np.linalg.norm(quat_xyzw, axis=-1)
    bad = np.abs(norms - 1.0) > _QUAT_NORM_TOL
    if bad.any():
        i = int(np.argmax(bad))
        raise MotionFormatError(f"{path}: root quaternion (columns 4-7, xyzw) has norm {norms[i]:.4f} at line {i + 1}, expected 1")
    peak = np.abs(joint_pos).max(axis=0)
    if peak.max() > _RAD_LIMIT:
        j = int(np.argmax(peak))
        raise MotionFormatError(
            f"{path}: joint column {j + 8} ({BODY_JOINTS[j]}) reaches {peak[j]:.2f}, expected radians "
            f"(|q| <= {_RAD_LIMIT:.2f}); the file looks like degrees"
        )
    if np.median(root_pos[:, 2]) > 3.0:
        raise MotionFormatError(
            f"{path}: root z has median {np.median(root_pos[:, 2]):.1f}, expected metres (a standing pelvis is ~0.8); looks like centimetres"
        )
    root_quat = np.asarray(quat_normalize(quat_xyzw_to_wxyz(quat_xyzw)), dtype=np.float64)
    return Motion(
        fps=float(fps),
        root_pos=root_pos,
        root_quat=root_quat,
        joint_pos=joint_pos,
        meta={"name": path.stem, "source": str(path), "layout": "lafan1_g1_csv"},
    )


def bones_column_to_joint(column: str) -> str:
    """`left_hip_pitch_joint_dof` or `left_hip_pitch_dof` -> `left_hip_pitch_joint`."""
    stem = column[: -len("_dof")]
    return stem if stem.endswith("_joint") else stem + "_joint"


def load_bones_seed_csv(path: str | os.PathLike, fps: float = BONES_SEED_FPS) -> Motion:
    """Read a BONES-SEED G1 CSV (header, cm, degrees, extrinsic XYZ Euler) as a Motion (SI, wxyz).

    Raises:
        MotionFormatError: missing header columns or G1 joints, ragged rows, NaN,
            non-contiguous `Frame`, values that look like radians or metres.
    """
    path = pathlib.Path(path)
    header, rows = _read_numeric_rows(path, skip_header=True)
    assert header is not None
    missing_root = [c for c in BONES_ROOT_COLUMNS if c not in header]
    if missing_root:
        raise MotionFormatError(f"{path}: header lacks {missing_root}, expected the columns {list(BONES_ROOT_COLUMNS)} then <joint>_dof")
    if len(set(header)) != len(header):
        dup = sorted({c for c in header if header.count(c) > 1})
        raise MotionFormatError(f"{path}: header has duplicate columns {dup}")
    dof_columns = {bones_column_to_joint(c): i for i, c in enumerate(header) if c.endswith("_dof")}
    missing = [j for j in BODY_JOINTS if j not in dof_columns]
    if missing:
        raise MotionFormatError(
            f"{path}: header lacks the G1 joint columns {[j + '_dof' for j in missing]}, "
            f"expected <joint>_dof for all {NUM_BODY_JOINTS} joints of constants.BODY_JOINTS"
        )
    ignored = [c for c in header if c not in BONES_ROOT_COLUMNS and (not c.endswith("_dof") or bones_column_to_joint(c) not in BODY_JOINTS)]
    _check_finite(path, "row", rows, first_line=2)
    col = {c: i for i, c in enumerate(header)}
    frames = rows[:, col["Frame"]]
    if len(frames) > 1 and not np.all(np.diff(frames) == 1):
        i = int(np.argmax(np.diff(frames) != 1))
        raise MotionFormatError(f"{path}: Frame jumps from {frames[i]:g} to {frames[i + 1]:g} at line {i + 3}, expected consecutive frames")
    root_cm = rows[:, [col["root_translateX"], col["root_translateY"], col["root_translateZ"]]]
    euler_deg = rows[:, [col["root_rotateX"], col["root_rotateY"], col["root_rotateZ"]]]
    joint_deg = rows[:, [dof_columns[j] for j in BODY_JOINTS]]
    if np.abs(joint_deg).max() <= np.pi and len(frames) > 1:
        raise MotionFormatError(
            f"{path}: every <joint>_dof value stays within +-pi (max {np.abs(joint_deg).max():.3f}), expected degrees; the file looks like radians"
        )
    if np.abs(root_cm[:, 2]).max() < 3.0:
        raise MotionFormatError(
            f"{path}: root_translateZ never exceeds 3 (max {np.abs(root_cm[:, 2]).max():.3f}), expected centimetres; the file looks like metres"
        )
    root_quat = np.asarray(euler_xyz_to_quat(np.deg2rad(euler_deg)), dtype=np.float64)
    return Motion(
        fps=float(fps),
        root_pos=root_cm / 100.0,
        root_quat=root_quat,
        joint_pos=np.deg2rad(joint_deg),
        meta={"name": path.stem, "source": str(path), "layout": "bones_seed_g1_csv", "ignored_columns": ignored},
    )


MOTION_LAYOUTS = ("auto", "npz", "lafan1", "bones_seed")
LAYOUT_NAMES = {"npz": "motion.npz", "lafan1": "LAFAN1 G1 CSV", "bones_seed": "BONES-SEED G1 CSV"}


def detect_layout(path: str | os.PathLike) -> str:
    """`npz`, `lafan1` or `bones_seed` for a motion file (by its suffix, and for a CSV by
    whether its first row is the BONES-SEED `Frame,...` header)."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise MotionFormatError(f"{path}: is a folder, expected a motion file (.npz or a G1 motion .csv)")
    if not path.is_file():
        raise MotionFormatError(f"{path}: no such file (expected a motion .npz or a G1 motion .csv)")
    if path.suffix.lower() == ".npz":
        return "npz"
    if path.suffix.lower() == ".csv":
        first = path.read_text(encoding="utf-8-sig").lstrip().split("\n", 1)[0]
        return "bones_seed" if first.split(",")[0].strip() == "Frame" else "lafan1"
    raise MotionFormatError(f"{path}: unknown motion file type '{path.suffix}', expected .npz or .csv")


def load_motion_any(path: str | os.PathLike, layout: str = "auto", fps: float | None = None) -> Motion:
    """A `motion.npz`, a LAFAN1 G1 CSV or a BONES-SEED G1 CSV; `layout="auto"` tells them
    apart by `detect_layout`. `fps`: the CSV's frame rate (default: its layout's, 30 or 120);
    a motion.npz carries its own."""
    path = pathlib.Path(path)
    if layout not in MOTION_LAYOUTS:
        raise MotionFormatError(f"{path}: layout {layout!r}, expected one of {MOTION_LAYOUTS}")
    layout = detect_layout(path) if layout == "auto" else layout
    if layout == "npz":
        motion = load_motion(path)
        if "name" not in motion.meta:
            motion = dataclasses.replace(motion, meta={**motion.meta, "name": path.stem})
        return motion
    if layout == "bones_seed":
        return load_bones_seed_csv(path, fps or BONES_SEED_FPS)
    return load_lafan1_csv(path, fps or LAFAN1_FPS)


def is_held_out(name: str, held_out_fraction: float) -> bool:
    """Deterministic split: a clip is held out when the first 8 hex digits of the
    SHA-1 of its name, as a fraction of 2^32, fall below `held_out_fraction`.
    Adding or removing other clips never moves a clip across the split."""
    h = int(hashlib.sha1(name.encode("utf-8")).hexdigest()[:8], 16)
    return h / 2.0**32 < held_out_fraction


@dataclasses.dataclass(frozen=True, eq=False)
class MotionLibrary:
    """A set of named clips with a train / held-out split.

    Attributes:
        names: (N,) clip names (unique).
        clips: (N,) motions, all at the same fps when built by `load_motion_library(fps=...)`.
        held_out: (N,) True for clips kept out of training (see `is_held_out`).
    """

    names: tuple[str, ...]
    clips: tuple[Motion, ...]
    held_out: tuple[bool, ...]

    def __len__(self) -> int:
        return len(self.clips)

    @property
    def num_frames(self) -> int:
        return sum(c.num_frames for c in self.clips)

    def subset(self, held_out: bool) -> "MotionLibrary":
        keep = [i for i, h in enumerate(self.held_out) if h == held_out]
        return MotionLibrary(
            names=tuple(self.names[i] for i in keep),
            clips=tuple(self.clips[i] for i in keep),
            held_out=tuple(held_out for _ in keep),
        )

    def train(self) -> "MotionLibrary":
        return self.subset(False)

    def test(self) -> "MotionLibrary":
        return self.subset(True)

    def get(self, name: str) -> Motion:
        try:
            return self.clips[self.names.index(name)]
        except ValueError:
            raise KeyError(f"no clip named {name!r} in the library ({len(self)} clips)") from None


def make_motion_library(
    names: Sequence[str], clips: Sequence[Motion], held_out_fraction: float = 0.1
) -> MotionLibrary:
    """A library from named clips, split by `is_held_out`."""
    if len(names) != len(clips):
        raise ValueError(f"make_motion_library: {len(names)} names for {len(clips)} clips")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if list(names).count(n) > 1})
        raise ValueError(f"make_motion_library: duplicate clip names {dup}")
    return MotionLibrary(
        names=tuple(names),
        clips=tuple(clips),
        held_out=tuple(is_held_out(n, held_out_fraction) for n in names),
    )


def load_motion_library(
    directory: str | os.PathLike,
    fps: float | None = None,
    held_out_fraction: float = 0.1,
    patterns: Iterable[str] = ("*.npz", "*.csv"),
) -> MotionLibrary:
    """Every motion file under `directory` (recursively; `.npz` motions, LAFAN1 and
    BONES-SEED CSVs), optionally resampled to `fps`. Clip names are paths relative
    to `directory` without the suffix, sorted, so the library order is stable.

    Raises:
        MotionFormatError: the first malformed file (its message names it), or no files.
    """
    directory = pathlib.Path(directory)
    if not directory.is_dir():
        raise MotionFormatError(f"{directory}: not a directory of motion files")
    files = sorted({p for pat in patterns for p in directory.rglob(pat) if p.is_file() and not p.name.startswith(".")})
    if not files:
        raise MotionFormatError(f"{directory}: no motion files ({', '.join(patterns)})")
    if (directory / INCOMPLETE_MARKER).exists():
        raise MotionFormatError(
            f"{directory}: a `wbm data motions` run that did not finish ({INCOMPLETE_MARKER} is there, index.json is not); "
            f"rerun `wbm data motions --out {directory}`"
        )
    _read_library_index(directory)
    names, clips = [], []
    for p in files:
        motion = load_motion_any(p)
        if fps is not None:
            motion = resample_motion(motion, fps)
        names.append(p.relative_to(directory).with_suffix("").as_posix())
        clips.append(motion)
    return make_motion_library(names, clips, held_out_fraction)


def load_motion_set(
    paths: str | os.PathLike | Sequence[str | os.PathLike], fps: float | None = None, held_out_fraction: float = 0.1
) -> MotionLibrary:
    """A library from motion files and folders of them (each folder by `load_motion_library`, its
    clips named relative to it; a file by its stem). Every clip is kept; `.test()` gives the
    held-out split. Raises `MotionFormatError` naming the file, or when two clips share a name."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [pathlib.Path(p) for p in paths]
    if not paths:
        raise MotionFormatError("no motion files or folders given")
    names: list[str] = []
    clips: list[Motion] = []
    for p in paths:
        if p.is_dir():
            lib = load_motion_library(p, fps=fps, held_out_fraction=held_out_fraction)
            names += lib.names
            clips += lib.clips
        else:
            motion = load_motion_any(p)
            names.append(p.stem)
            clips.append(motion if fps is None else resample_motion(motion, fps))
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise MotionFormatError(f"several motion files are named {dup}; clips are named by their file stem and must differ")
    return make_motion_library(names, clips, held_out_fraction)


LIBRARY_INDEX = "index.json"
# `wbm data motions` (`wbm.motion.synth.generate_library`) writes this file first and removes it
# after index.json: a folder holding it is a library whose generation was interrupted.
INCOMPLETE_MARKER = ".incomplete"


def _read_library_index(directory: pathlib.Path) -> dict | None:
    """The folder's `index.json` (written last by `wbm data motions`), checked against the files; None if absent."""
    import json

    path = directory / LIBRARY_INDEX
    if not path.is_file():
        return None
    try:
        index = json.loads(path.read_text())
        listed = [str(e["file"]) for e in index["clips"]]
    except (ValueError, KeyError, TypeError) as e:
        raise MotionFormatError(f"{path}: not a motion library index ({type(e).__name__}: {e}); expected 'clips' with a 'file' each") from None
    missing = [f for f in listed if not (directory / f).is_file()]
    if missing:
        raise MotionFormatError(f"{path}: lists {len(listed)} clips, {len(missing)} of them missing (e.g. {missing[0]}); the library is incomplete")
    return index


def import_motions(
    paths: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    layout: str = "auto",
    fps: float | None = None,
    source_fps: float | None = None,
) -> list[tuple[pathlib.Path, Motion, str]]:
    """Convert motion files (LAFAN1 / BONES-SEED G1 CSVs or motion.npz) to `<out_dir>/<stem>.npz`.

    Every file is read and checked first; nothing is written unless all load (and the
    stems are distinct). `fps` resamples the clips; `source_fps` is the CSVs' own rate
    (default: their layout's). Returns `(written path, motion, layout)` per input, in order.
    """
    paths = [pathlib.Path(p) for p in paths]
    if not paths:
        raise MotionFormatError("no motion files given")
    stems = [p.stem for p in paths]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise MotionFormatError(f"{out_dir}: several inputs would write the same clip {dup} (inputs are named by their stem)")
    if fps is not None and fps <= 0:
        raise MotionFormatError(f"--fps {fps}: expected a positive frame rate")
    out_dir = pathlib.Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise MotionFormatError(f"{out_dir}: exists and is not a folder")
    loaded = []
    for p in paths:
        kind = detect_layout(p) if layout == "auto" else layout
        motion = load_motion_any(p, kind, source_fps)
        if fps is not None:
            motion = resample_motion(motion, fps)
        meta = {**motion.meta, "name": p.stem, "source": str(p), "layout": kind}
        validate_motion(motion, str(p))
        loaded.append((out_dir / f"{p.stem}.npz", dataclasses.replace(motion, meta=meta), kind))
    for out, motion, _ in loaded:
        save_motion(out, motion)
    return loaded
