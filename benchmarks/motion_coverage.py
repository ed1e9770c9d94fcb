"""How much of human motion a G1 motion library covers (issue 29): root speed, turning and joint speed per program.

A general tracker learns what its library shows. This prints, per program of each library (a clip's
`meta["program"]`; a user's clip without one is its own group), how fast the root travels and turns and how
fast the joints move, and one histogram row per library, so a library can be set beside the ranges of real
human motion retargeted to the G1 (issue 29, five public clips: walking ~1.2 m/s, peak joint speeds
10-27 rad/s) or beside real clips a user has (`--motions my_lafan1_clips/`).

Per clip, at its own fps (finite differences over one frame, then a 5-frame moving average so that one
frame of IK jitter is not a "peak"):
  root speed      horizontal speed of the root (pelvis), m/s;
  yaw rate        |d yaw / dt| of the root, rad/s;
  joint speed     the fastest of the 29 body joints, rad/s;
  root height     max - min of the root's height over the clip (squats, lunges), m.

    python benchmarks/motion_coverage.py                          # the shipped library
    python benchmarks/motion_coverage.py --motions data/motions runs/motions_walk --record
    python benchmarks/motion_coverage.py --motions data/motions data/motions,data/motions_general   # a mix as one
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SMOOTH_FRAMES = 5
ROOT_SPEED_BINS = (0.0, 0.1, 0.3, 0.8, 1.5)  # m/s, lower edges; the last bin is open
JOINT_PEAK_BINS = (0.0, 2.0, 5.0, 10.0, 27.0)  # rad/s, lower edges: 10-27 is issue 29's real-clip range


def _smoothed_rate(x: np.ndarray, fps: float) -> np.ndarray:
    """(T-1, ...) finite-difference rate of `x (T, ...)` per second, moving-averaged over `SMOOTH_FRAMES`."""
    rate = np.diff(x, axis=0) * fps
    k = min(SMOOTH_FRAMES, len(rate))
    kernel = np.ones(k) / k
    return np.apply_along_axis(lambda c: np.convolve(c, kernel, mode="valid"), 0, rate.reshape(len(rate), -1))


def clip_kinematics(motion) -> dict[str, np.ndarray | float]:
    """Per-frame root speed and yaw rate, per-clip peak joint speed and root height range of one `Motion`."""
    from wbm.math.quat import quat_yaw

    fps = float(motion.fps)
    root_speed = np.linalg.norm(_smoothed_rate(np.asarray(motion.root_pos[:, :2], np.float64), fps), axis=-1)
    yaw = np.unwrap(np.asarray(quat_yaw(np.asarray(motion.root_quat, np.float64))))
    yaw_rate = np.abs(_smoothed_rate(yaw[:, None], fps)[:, 0])
    joint_speed = np.abs(_smoothed_rate(np.asarray(motion.joint_pos, np.float64), fps)).max(axis=-1)
    height = np.asarray(motion.root_pos[:, 2])
    return {
        "seconds": (motion.num_frames - 1) / fps,
        "root_speed": root_speed,
        "yaw_rate": yaw_rate,
        "joint_peak": float(joint_speed.max()),
        "height_range": float(height.max() - height.min()),
    }


def _group(motion, name: str) -> str:
    return str(motion.meta.get("program") or name)


def coverage_rows(sources: list[str]) -> tuple[list[list], list[list]]:
    """(per-program rows, per-library histogram rows) for the libraries / files in `sources`."""
    from wbm.motion.loaders import load_motion_set

    program_rows, histogram_rows = [], []
    for source in sources:
        library = load_motion_set(source.split(","))  # "A,B": the folders mixed into one library (as training does)
        groups: dict[str, list[dict]] = {}
        for name, motion in zip(library.names, library.clips):
            groups.setdefault(_group(motion, name), []).append(clip_kinematics(motion))
        for program, clips in sorted(groups.items()):
            speed = np.concatenate([c["root_speed"] for c in clips])
            speed_peak = np.array([c["root_speed"].max() for c in clips])
            joint_peak = np.array([c["joint_peak"] for c in clips])
            program_rows.append([
                source, program, len(clips), sum(c["seconds"] for c in clips),
                float(np.median(speed_peak)), float(speed_peak.max()),
                float((speed > 0.3).mean()), float((speed > 1.0).mean()),
                max(float(c["yaw_rate"].max()) for c in clips),
                float(np.median(joint_peak)), float(joint_peak.max()), float((joint_peak >= 10.0).mean()),
                max(c["height_range"] for c in clips),
            ])
        every = [c for clips in groups.values() for c in clips]
        speed = np.concatenate([c["root_speed"] for c in every])
        joint_peak = np.array([c["joint_peak"] for c in every])
        speed_share = np.histogram(speed, bins=[*ROOT_SPEED_BINS, np.inf])[0] / len(speed)
        joint_share = np.histogram(joint_peak, bins=[*JOINT_PEAK_BINS, np.inf])[0] / len(joint_peak)
        histogram_rows.append([source, len(every), *map(float, speed_share), *map(float, joint_share)])
    return program_rows, histogram_rows


def _shown(source: str) -> str:
    """A library path inside the repository as a user would type it (relative to the root), else as given."""
    if "," in source:
        return " + ".join(_shown(part) for part in source.split(","))
    path = pathlib.Path(source).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else source


def _bin_names(edges: tuple[float, ...], unit: str) -> list[str]:
    return [f"{lo:g}-{hi:g} {unit}" for lo, hi in zip(edges, edges[1:])] + [f">= {edges[-1]:g} {unit}"]


def main(argv=None) -> None:
    from benchmarks.report import append_table

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--motions", nargs="+", default=[str(ROOT / "data" / "motions")],
                    help="motion libraries (folders) or files (.npz, LAFAN1 / BONES-SEED G1 .csv); rows for each "
                    "(A,B: the folders mixed into one library)")
    ap.add_argument("--record", action="store_true", help="also append the tables to docs/benchmarks.md")
    args = ap.parse_args(argv)
    program_rows, histogram_rows = coverage_rows(args.motions)
    for rows in (program_rows, histogram_rows):
        for r in rows:
            r[0] = _shown(r[0])
    append_table(
        "Motion library coverage per program",
        ["library", "program", "clips", "seconds", "root speed peak p50 (m/s)", "root speed peak max (m/s)",
         "frames > 0.3 m/s", "frames > 1.0 m/s", "yaw rate max (rad/s)", "joint speed peak p50 (rad/s)",
         "joint speed peak max (rad/s)", "clips with a joint >= 10 rad/s", "root height range max (m)"],
        program_rows,
        notes="`benchmarks/motion_coverage.py` (module docstring: finite differences, 5-frame moving average). "
        "Real human motion retargeted to the G1 (issue 29, five public clips): walking ~1.2 m/s, peak joint "
        "speeds 10-27 rad/s.",
        record=args.record,
    )
    append_table(
        "Motion library coverage: share of frames by root speed, share of clips by peak joint speed",
        ["library", "clips", *_bin_names(ROOT_SPEED_BINS, "m/s"), *_bin_names(JOINT_PEAK_BINS, "rad/s")],
        histogram_rows,
        notes="Root speed: share of all frames of the library; joint speed: share of clips by their fastest joint.",
        record=args.record,
    )


if __name__ == "__main__":
    main()
