"""`wbm eval plan`: planners side by side on motion clips (the shipped library's held-out split, or yours).

Clips. Without `motions`, the held-out clips of `data/motions`
(`wbm.motion.loaders.is_held_out`, the split training never sees). With
`motions` (files and folders of motion.npz / LAFAN1 G1 CSV / BONES-SEED G1 CSV,
read by `wbm.motion.loaders.load_motion_set`, resampled to 30 fps) every clip,
unless `held_out` asks for the held-out split.

Windows. Each clip is cut into consecutive windows of `window_frames` frames (a
shorter last window is kept when it has at least `MIN_WINDOW_FRAMES`). A window
is moved into the robot frame a planner works in (`wbm.motion.plan`: the pelvis
above the origin, facing +x, floor at z = 0): the frame is the window's own
pelvis at its first frame, projected to the floor, heading (yaw) only
(`robot_frame_from_motion`). The targets are the moved window's
`*_wrist_yaw_link` poses (MuJoCo FK), all known. Every planner plans the window
from those targets alone. Rows:

* `reference`: the window itself (the motion quality of the data);
* `ik`: the placo whole-body IK (`wbm.motion.ik`, the library's generator: on its
  own clips it is the accuracy ceiling);
* `inpaint`: the hybrid planner, the default of `wbm plan` (the network, then the
  whole-body placo refinement `wbm.motion.refine`);
* `inpaint (raw)`: the network's output without a refinement (the model's own accuracy);
* `inpaint (arms)`: the network with the damped-least-squares arm refinement that was
  the default before issue 19 (no step or velocity limit);
* `inpaint (keyframes)`: only every `keyframe_every`-th frame known (errors on all
  frames against the full trajectory: in-betweening).

Probes (`probes`, `wbm.motion.probes`): wrist target trajectories out of the
table-top workspace (T-pose, overhead, side reach), built in the robot frame. They
have no reference motion (MPJPE and joint errors: n/a) and are scored per probe.

Where the IK is evaluated, the frames it reaches (wrist error within its
unreachable thresholds, `IKConfig`: 2 cm, 10 deg) are counted and every planner's
wrist error is also given on those frames alone (`IK-reached` columns): a target the
IK cannot reach with its feet fixed is no fair test of the others' accuracy.

Scores (`score_window`): `wbm.motion.metrics.motion_metrics` (wrist error, foot
slide, ground penetration, COM outside support, joint-limit and
joint-velocity-limit violations, jerk; feet touch below `SUPPORT_HEIGHT`, 4 cm,
for both the support and the slide) and `motion_errors` against the moved window (MPJPE global
and root-relative, joint error by group). Aggregates are frame-weighted means
over windows (max columns: over all frames; violation counts: summed); planning
speed is total frames / total planning wall time at batch 1 on the given device.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import time
from typing import Callable, Sequence

import numpy as np

from robots.g1_dex3 import constants as c
from wbm.errors import UsageError
from wbm.fileio import atomic_write_json, atomic_write_text
from wbm.motion.format import Motion, slice_motion
from wbm.motion.kinematics import body_poses
from wbm.motion.loaders import load_motion_library, load_motion_set
from wbm.motion.metrics import SUPPORT_HEIGHT, motion_errors, motion_metrics
from wbm.motion.plan import motion_to_robot_frame, robot_frame_from_motion
from wbm.motion.probes import probe_targets

EVAL_FPS = 30.0  # the inpainting model's rate; clips are resampled to it
MIN_WINDOW_FRAMES = 8
DEFAULT_MOTIONS = pathlib.Path("data/motions")

# (metric key, column title, how to aggregate over windows, scale to the column's unit)
ACCURACY_COLUMNS: tuple[tuple[str, str, str, float], ...] = (
    ("wrist_pos_err_mean_m", "wrist err mean (cm)", "mean", 100.0),
    ("wrist_pos_err_max_m", "wrist err max (cm)", "max", 100.0),
    ("ik_reached_frames", "IK-reached frames", "sum", 1.0),
    ("wrist_pos_err_ik_reached_mean_m", "wrist err mean, IK-reached (cm)", "mean_reached", 100.0),
    ("wrist_pos_err_ik_reached_max_m", "wrist err max, IK-reached (cm)", "max", 100.0),
    ("wrist_rot_err_mean_rad", "wrist rot err (deg)", "mean", 180.0 / np.pi),
    ("mpjpe_root_rel_m", "MPJPE root-rel (cm)", "mean", 100.0),
    ("mpjpe_global_m", "MPJPE global (cm)", "mean", 100.0),
    ("joint_err_legs_rad", "legs err (deg)", "mean", 180.0 / np.pi),
    ("joint_err_waist_rad", "waist err (deg)", "mean", 180.0 / np.pi),
    ("joint_err_arms_rad", "arms err (deg)", "mean", 180.0 / np.pi),
)
QUALITY_COLUMNS: tuple[tuple[str, str, str, float], ...] = (
    ("foot_slide_mean_cm_per_frame", "foot slide (cm/frame)", "mean", 1.0),
    ("ground_penetration_max_m", "ground penetration max (cm)", "max", 100.0),
    ("com_outside_frac", "COM outside support", "mean", 1.0),
    ("joint_limit_violation_frac", "joint-limit violations", "mean", 1.0),
    ("joint_vel_violations", "joint-velocity-limit violations (frame steps)", "sum", 1.0),
    ("joint_jerk_mean_abs_rad_s3", "jerk (rad/s^3)", "mean", 1.0),
)
METRIC_COLUMNS = ACCURACY_COLUMNS + QUALITY_COLUMNS


@dataclasses.dataclass(frozen=True)
class EvalWindow:
    """One evaluation window: frames [start, stop) of clip `name`, in its robot frame.

    Attributes:
        reference: the window moved into the robot frame (T frames, 30 fps); None for a probe (no reference).
        target_pos, target_quat: (T, 2, 3), (T, 2, 4) its `*_wrist_yaw_link` poses, robot frame.
        world_from_robot_pos, world_from_robot_quat: (3,), (4,) the robot frame in the clip's world.
    """

    name: str
    start: int
    stop: int
    reference: Motion | None
    target_pos: np.ndarray
    target_quat: np.ndarray
    world_from_robot_pos: np.ndarray
    world_from_robot_quat: np.ndarray

    @property
    def num_frames(self) -> int:
        return self.stop - self.start

    @property
    def fps(self) -> float:
        return EVAL_FPS if self.reference is None else float(self.reference.fps)

    @property
    def hand_joint_pos(self) -> np.ndarray | None:
        return None if self.reference is None else self.reference.hand_joint_pos


@dataclasses.dataclass(frozen=True)
class PlannerResult:
    name: str
    metrics: dict[str, float]  # aggregated, raw units (see METRIC_COLUMNS)
    frames: int
    seconds: float
    per_window: tuple[dict[str, float], ...] = ()  # raw metrics of each window, in window order

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def _aggregate(per_window: Sequence[dict[str, float]]) -> dict[str, float]:
    """Frame-weighted means (`mean_reached`: weighted by the IK-reached frames), max, sums over windows; NaN
    where no window has the metric (probes have no MPJPE)."""
    out = {}
    for key, _, how, _ in METRIC_COLUMNS:
        vals = np.array([m.get(key, np.nan) for m in per_window], dtype=np.float64)
        weight_key = "ik_reached_frames" if how == "mean_reached" else "num_frames"
        weights = np.array([m.get(weight_key, np.nan) for m in per_window], dtype=np.float64)
        has = np.isfinite(vals) & np.isfinite(weights)
        if not has.any():
            out[key] = float("nan")
        elif how == "max":
            out[key] = float(vals[has].max())
        elif how == "sum":
            out[key] = float(vals[has].sum())
        else:
            out[key] = float((vals[has] * weights[has]).sum() / weights[has].sum()) if weights[has].sum() > 0 else float("nan")
    return out


def held_out_clips(motions_dir: str | os.PathLike, fps: float, held_out_fraction: float, max_clips: int | None):
    """Names and clips of the held-out split of a library folder (the default evaluation)."""
    lib = load_motion_library(motions_dir, fps=fps, held_out_fraction=held_out_fraction).test()
    if len(lib) == 0:
        raise UsageError(f"{motions_dir}: no held-out clips at held_out_fraction={held_out_fraction}")
    names, clips = list(lib.names), list(lib.clips)
    if max_clips is not None:
        names, clips = names[:max_clips], clips[:max_clips]
    return names, clips


def evaluation_clips(
    motions: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
    held_out: bool = False,
    held_out_fraction: float = 0.1,
    max_clips: int | None = None,
) -> tuple[list[str], list[Motion]]:
    """The clips `wbm eval plan` scores, at 30 fps: without `motions`, the held-out clips of
    `data/motions`; with `motions` (files / folders), all of them, or their held-out split
    when `held_out`."""
    if motions is None or (not isinstance(motions, (str, os.PathLike)) and len(motions) == 0):
        return held_out_clips(DEFAULT_MOTIONS, EVAL_FPS, held_out_fraction, max_clips)
    lib = load_motion_set(motions, fps=EVAL_FPS, held_out_fraction=held_out_fraction)
    if held_out:
        lib = lib.test()
        if len(lib) == 0:
            given = str(motions) if isinstance(motions, (str, os.PathLike)) else ", ".join(str(m) for m in motions)
            raise UsageError(f"{given}: no held-out clips at held_out_fraction={held_out_fraction} (leave out --held-out "
                             f"to evaluate every clip)")
    names, clips = list(lib.names), list(lib.clips)
    if max_clips is not None:
        names, clips = names[:max_clips], clips[:max_clips]
    return names, clips


def evaluation_windows(names: Sequence[str], clips: Sequence[Motion], window_frames: int = 300) -> list[EvalWindow]:
    """Cut each clip into windows of `window_frames` frames, each moved into its own robot frame (module docstring)."""
    if window_frames < MIN_WINDOW_FRAMES:
        raise UsageError(f"window_frames {window_frames}: expected at least {MIN_WINDOW_FRAMES}")
    windows = []
    for name, clip in zip(names, clips):
        if clip.num_frames < MIN_WINDOW_FRAMES:
            raise UsageError(f"clip {name}: {clip.num_frames} frames at {clip.fps:g} fps, expected at least {MIN_WINDOW_FRAMES}")
        for start in range(0, clip.num_frames, window_frames):
            stop = min(start + window_frames, clip.num_frames)
            if stop - start < MIN_WINDOW_FRAMES:
                continue
            piece = slice_motion(clip, start, stop)
            robot_pos, robot_quat = robot_frame_from_motion(piece)
            ref = motion_to_robot_frame(piece, robot_pos, robot_quat)
            tp, tq = body_poses(ref, c.WRIST_BODIES)  # (T, 2, 3), (T, 2, 4)
            windows.append(EvalWindow(name, start, stop, ref, tp, tq, robot_pos, robot_quat))
    return windows


def score_window(motion: Motion, window: EvalWindow, ik_reached: np.ndarray | None = None) -> dict[str, float]:
    """`motion_metrics` (against the window's wrist targets) and `motion_errors` (against its reference, when it
    has one) of a planned `motion`. A foot counts as in contact (foot slide) by the same test as the support
    polygon, `SUPPORT_HEIGHT`: a user's clip stands with its soles 1-3 cm up, and a 1 cm test would measure no
    slide there. With `ik_reached (T,)` bool, the frames the IK reaches: their count and the wrist position
    error on them (`*_ik_reached_*`, NaN when there are none)."""
    out = motion_metrics(motion, window.target_pos, window.target_quat, contact_height=SUPPORT_HEIGHT)
    if window.reference is not None:
        out.update(motion_errors(motion, window.reference))
    if ik_reached is not None:
        pos, _ = body_poses(motion, c.WRIST_BODIES)
        err = np.linalg.norm(pos - window.target_pos, axis=-1)[np.asarray(ik_reached, dtype=bool)]  # (R, 2)
        out["ik_reached_frames"] = float(err.shape[0])
        out["wrist_pos_err_ik_reached_mean_m"] = float(err.mean()) if err.size else float("nan")
        out["wrist_pos_err_ik_reached_max_m"] = float(err.max()) if err.size else float("nan")
    return out


def evaluate_windows(
    windows: Sequence[EvalWindow],
    planners: Sequence[str] = ("inpaint", "ik"),
    checkpoint: str | os.PathLike | None = None,
    device: str = "cpu",
    keyframe_every: int = 10,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[PlannerResult]:
    """Plan every window with each planner and score it (module docstring)."""
    unknown = [p for p in planners if p not in ("inpaint", "ik")]
    if unknown:
        raise UsageError(f"evaluate_planners: unknown planners {unknown}; expected 'inpaint' and/or 'ik'")
    if not windows:
        raise UsageError("evaluate_planners: no windows to evaluate")
    progress = progress or (lambda *a: None)
    results: list[PlannerResult] = []
    reached: list[np.ndarray] | None = None  # per window (T,) bool: frames the IK reaches

    def score(name: str, motions: Sequence[Motion], seconds: Sequence[float]) -> None:
        per_window = []
        for k, (m, w) in enumerate(zip(motions, windows)):
            per_window.append({**score_window(m, w, None if reached is None else reached[k]), "plan_seconds": seconds[k]})
        results.append(PlannerResult(name, _aggregate(per_window), sum(m.num_frames for m in motions), float(sum(seconds)),
                                     tuple(per_window)))

    ik_motions = None
    if "ik" in planners:  # first: its reached frames score everyone
        from wbm.motion.ik import WholeBodyIK, ik_config

        solver = WholeBodyIK(ik_config(on_unreachable="report"))
        ik_motions, secs, reached = [], [], []
        for k, w in enumerate(windows):
            t0 = time.perf_counter()
            res = solver.plan(w.target_pos, w.target_quat, w.fps, hand_joint_pos=w.hand_joint_pos)
            secs.append(time.perf_counter() - t0)
            ik_motions.append(res.motion)
            reached.append(~(res.report.unreachable | res.report.qp_failed))
            progress("ik", k + 1, len(windows))
    if all(w.reference is not None for w in windows):
        score("reference", [w.reference for w in windows], [0.0] * len(windows))
    if ik_motions is not None:
        score("ik", ik_motions, secs)
    if "inpaint" in planners:
        from wbm.inpaint.model import DEFAULT_CHECKPOINT
        from wbm.inpaint.planner import InpaintPlanner, planner_config

        ckpt = checkpoint or DEFAULT_CHECKPOINT
        variants = [("inpaint", planner_config(), None), ("inpaint (raw)", planner_config(refine="none"), None),
                    ("inpaint (arms)", planner_config(refine="arms"), None)]
        if keyframe_every > 1:
            variants.append((f"inpaint (keyframes every {keyframe_every})", planner_config(), keyframe_every))
        base = InpaintPlanner.load(ckpt, device=device)
        for name, cfg, every in variants:
            planner = InpaintPlanner(base.model, cfg, device, checkpoint=str(ckpt))
            planner.plan_batch(windows[0].target_pos[None, :8], windows[0].target_quat[None, :8])  # warm-up (allocations)
            out, secs = [], []
            for k, w in enumerate(windows):
                known = np.ones((w.num_frames, 2), dtype=bool)
                if every:
                    known[:] = False
                    known[::every] = True
                    known[-1] = True
                hand = w.hand_joint_pos
                t0 = time.perf_counter()
                out.append(planner.plan_batch(w.target_pos[None], w.target_quat[None], known[None],
                                              None if hand is None else hand[None])[0])
                secs.append(time.perf_counter() - t0)
                progress(name, k + 1, len(windows))
            score(name, out, secs)
    return results


def evaluate_planners(
    motions: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
    planners: Sequence[str] = ("inpaint", "ik"),
    checkpoint: str | os.PathLike | None = None,
    device: str = "cpu",
    held_out_fraction: float = 0.1,
    max_clips: int | None = None,
    keyframe_every: int = 10,
    progress: Callable[[str, int, int], None] | None = None,
    held_out: bool = False,
    window_frames: int = 300,
) -> tuple[list[PlannerResult], list[EvalWindow]]:
    """`evaluation_clips` -> `evaluation_windows` -> `evaluate_windows`; returns the results and the windows."""
    names, clips = evaluation_clips(motions, held_out, held_out_fraction, max_clips)
    windows = evaluation_windows(names, clips, window_frames)
    return evaluate_windows(windows, planners, checkpoint, device, keyframe_every, progress), windows


def probe_windows(probes: Sequence[str]) -> list[EvalWindow]:
    """One window per probe (`wbm.motion.probes`): its targets in the robot frame (= the world), no reference."""
    windows = []
    for name in probes:
        tp, tq = probe_targets(name, EVAL_FPS)
        windows.append(EvalWindow(name, 0, len(tp), None, tp, tq, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
    return windows


def evaluate_probes(
    probes: Sequence[str],
    planners: Sequence[str] = ("inpaint", "ik"),
    checkpoint: str | os.PathLike | None = None,
    device: str = "cpu",
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, list[PlannerResult]]:
    """Every planner on every probe (no keyframe row); -> the results of each probe, by probe name."""
    windows = probe_windows(probes)
    results = evaluate_windows(windows, planners, checkpoint, device, 0, progress)
    out: dict[str, list[PlannerResult]] = {}
    for k, w in enumerate(windows):
        out[w.name] = [PlannerResult(r.name, _aggregate([r.per_window[k]]), w.num_frames, r.per_window[k]["plan_seconds"],
                                     (r.per_window[k],)) for r in results]
    return out


def _cell(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"


# Columns of the probe table (keys of METRIC_COLUMNS).
PROBE_COLUMNS = ("wrist_pos_err_mean_m", "wrist_pos_err_max_m", "ik_reached_frames", "wrist_pos_err_ik_reached_mean_m",
                 "wrist_pos_err_ik_reached_max_m", "wrist_rot_err_mean_rad", "mpjpe_root_rel_m",
                 "joint_jerk_mean_abs_rad_s3", "joint_vel_violations", "foot_slide_mean_cm_per_frame", "com_outside_frac")
PROBES_TITLE = ("Probes (`wbm.motion.probes`: out-of-workspace wrist targets in the robot frame, no reference "
                "motion; IK-reached = frames the IK brings within 2 cm and 10 deg):")


@dataclasses.dataclass(frozen=True)
class ResultTable:
    """One table of results, its cells as printed.

    Attributes:
      keys: `(C,)` what each column holds: "planner", "probe", a `METRIC_COLUMNS` key, or "speed".
      header: `(C,)` column titles.
      rows: `(R, C)` cells.
      title: a line above the table ("" for none).
    """

    keys: tuple[str, ...]
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    title: str = ""

    def select(self, keys: Sequence[str]) -> "ResultTable":
        """The columns whose key is in `keys`, in this table's order."""
        cols = [i for i, k in enumerate(self.keys) if k in keys]
        return ResultTable(tuple(self.keys[i] for i in cols), tuple(self.header[i] for i in cols),
                           tuple(tuple(row[i] for i in cols) for row in self.rows), self.title)

    def markdown(self) -> str:
        lines = [self.title, ""] if self.title else []
        lines += ["| " + " | ".join(self.header) + " |", "|" + "|".join("---" for _ in self.header) + "|"]
        return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in self.rows])


def _speed(r: PlannerResult) -> str:
    return "\u2014" if r.seconds == 0 else f"{r.frames_per_second:,.0f}"


def result_tables(results: Sequence[PlannerResult], device: str,
                  probe_results: dict[str, Sequence[PlannerResult]] | None = None) -> list[ResultTable]:
    """The tables of `results` (a row per planner): accuracy against the clips, then motion quality with the
    planning speed; then, with `probe_results`, a row per (probe, planner) with `PROBE_COLUMNS` and the speed."""
    speed = f"planning speed (frames/s, {device}, batch 1)"
    tables = []
    for columns, with_speed in ((ACCURACY_COLUMNS, False), (QUALITY_COLUMNS, True)):
        keys = ["planner"] + [key for key, _, _, _ in columns] + (["speed"] if with_speed else [])
        header = ["planner"] + [title for _, title, _, _ in columns] + ([speed] if with_speed else [])
        rows = [tuple([r.name] + [_cell(r.metrics[key] * scale) for key, _, _, scale in columns]
                      + ([_speed(r)] if with_speed else [])) for r in results]
        tables.append(ResultTable(tuple(keys), tuple(header), tuple(rows)))
    if probe_results:
        columns = {key: (title, scale) for key, title, _, scale in METRIC_COLUMNS}
        keys = ("probe", "planner", *PROBE_COLUMNS, "speed")
        header = ("probe (frames)", "planner", *(columns[k][0] for k in PROBE_COLUMNS), f"frames/s ({device}, batch 1)")
        rows = tuple(tuple([f"{probe} ({r.frames})", r.name] + [_cell(r.metrics[k] * columns[k][1]) for k in PROBE_COLUMNS]
                           + [_speed(r)]) for probe, rs in probe_results.items() for r in rs)
        tables.append(ResultTable(keys, header, rows, PROBES_TITLE))
    return tables


def _finite_or_none(obj):
    """`obj` with every NaN/inf float replaced by None (strict JSON: n/a metrics)."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_results(path: str | os.PathLike, results: Sequence[PlannerResult], windows: Sequence[EvalWindow], device: str,
                  header: str = "", probe_results: dict[str, Sequence[PlannerResult]] | None = None) -> str:
    """Write the markdown tables (`result_tables`, every column) and a JSON beside them with the raw numbers, per
    window too, atomically; returns the tables' markdown."""
    path = pathlib.Path(path)
    table = "\n\n".join(t.markdown() for t in result_tables(results, device, probe_results))
    text = (header.strip() + "\n\n" if header else "") + table + "\n"
    atomic_write_text(path, text)
    atomic_write_json(path.with_suffix(".json"), _finite_or_none({
        "clips": list(dict.fromkeys(w.name for w in windows)),
        "windows": [{"clip": w.name, "start": w.start, "stop": w.stop,
                     "world_from_robot_pos": w.world_from_robot_pos.tolist(),
                     "world_from_robot_quat": w.world_from_robot_quat.tolist()} for w in windows],
        "device": device,
        "results": [dict(dataclasses.asdict(r), frames_per_second=r.frames_per_second) for r in results],
        "probes": {probe: [dict(dataclasses.asdict(r), frames_per_second=r.frames_per_second) for r in rs]
                   for probe, rs in (probe_results or {}).items()},
    }))
    return table


def describe(results: Sequence[PlannerResult], windows: Sequence[EvalWindow], checkpoint: str, source: str) -> str:
    """The paragraph above the tables: what was evaluated and how."""
    clips = len(dict.fromkeys(w.name for w in windows))
    return (
        f"{source}: {clips} clips, {len(windows)} windows, {results[0].frames} frames at 30 fps. Each window is moved "
        f"into the robot frame of its first frame (pelvis on the floor origin, heading only); targets = its own "
        f"`*_wrist_yaw_link` poses, all known (keyframe row: every k-th frame and the last). Inpainting checkpoint: "
        f"`{checkpoint}`. Aggregates are frame-weighted means over windows (max columns: over all frames; "
        f"velocity-limit violations: frame steps with a body joint over its URDF limit, summed)."
    )
