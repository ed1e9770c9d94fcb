"""`wbm plan HAND_TRAJ` against planning the clip itself, on the held-out clips of `data/motions`.

    python benchmarks/plan_hand_traj.py                  # print the table
    python benchmarks/plan_hand_traj.py --max-clips 5    # the first five clips only

Each held-out clip (the split training never sees, at 30 fps) is planned three ways with the hybrid planner
(the default of `wbm plan`):

* `clip`: as `wbm eval plan` does: the clip moved into its own robot frame (its pelvis at the first frame),
  targets = its `*_wrist_yaw_link` poses (MuJoCo FK), all known;
* `CSV`: its world-frame wrist poses and Dex3 joints written as a hand-trajectory CSV
  (`wbm.motion.hand_traj.save_hand_traj_csv`, 6 decimals), read back and planned by `wbm plan`'s code path
  (`targets_to_plan`: the robot placed from the trajectory's start, default standoff; `plan_wrist_targets`);
* `CSV, irregular + gap`: the same CSV with every sample time but the ends moved by a uniform +-0.4 frame
  (seeded) and the right hand untracked (empty cells) from 1/3 to 1/2 of the clip; resampled to 30 fps by the
  loader, the errors are measured on the known frames against the resampled targets;
* `clip from 1/3` and `CSV from 1/3`: the same two from a third into the clip, where the hands are away from
  the standing pose every clip starts in (a human trajectory starts anywhere): the clip in the frame of its
  pelvis there, the CSV placed from its hands (the planner's lead-in brings the standing robot to them).

Columns: the wrist position error of the plan against its own targets (mean over the known frame-wrists, max),
the clip's error minus the CSV's (per clip, max over clips), and the placement's offset from the clip's own
robot frame (position, yaw).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def irregular_with_gap(traj, seed: int):
    """`traj` with jittered inner sample times (+-0.4 of the mean step) and the right hand untracked over
    [T/3, T/2)."""
    import dataclasses

    rng = np.random.default_rng(seed)
    T = traj.num_samples
    step = float(np.mean(np.diff(traj.time)))
    time = traj.time.copy()
    time[1:-1] += rng.uniform(-0.4, 0.4, T - 2) * step
    pos, quat = traj.wrist_pos.copy(), traj.wrist_quat.copy()
    pos[T // 3: T // 2, 1] = np.nan
    quat[T // 3: T // 2, 1] = np.nan
    return dataclasses.replace(traj, time=time, wrist_pos=pos, wrist_quat=quat)


def yaw_gap_deg(q1, q2) -> float:
    """|yaw(q1) - yaw(q2)| wrapped to [0, 180] deg."""
    from wbm.math import quat_yaw

    d = float(quat_yaw(np.asarray(q1))) - float(quat_yaw(np.asarray(q2)))
    return abs(math.degrees(math.atan2(math.sin(d), math.cos(d))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-clips", type=int, default=None)
    args = ap.parse_args()

    import torch

    from wbm.inpaint.evaluate import EVAL_FPS, evaluation_windows, held_out_clips
    from wbm.inpaint.planner import InpaintPlanner
    from wbm.motion.hand_traj import hand_traj_from_motion, save_hand_traj_csv, targets_to_plan
    from wbm.motion.kinematics import body_poses
    from wbm.motion.plan import plan_wrist_targets
    from robots.g1_dex3 import constants as c

    torch.set_num_threads(1)
    names, clips = held_out_clips(REPO / "data" / "motions", EVAL_FPS, 0.1, args.max_clips)
    planner = InpaintPlanner.load(REPO / "data" / "checkpoints" / "inpaint")
    rows = {"clip": [], "CSV": [], "CSV, irregular + gap": [], "clip from 1/3": [], "CSV from 1/3": []}
    from wbm.motion.format import slice_motion

    diffs, offsets, offsets_late = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, clip) in enumerate(zip(names, clips)):
            (w,) = evaluation_windows([name], [clip], window_frames=clip.num_frames)
            m = planner.plan_batch(w.target_pos[None], w.target_quat[None], None, w.hand_joint_pos[None])[0]
            pos, _ = body_poses(m, c.WRIST_BODIES)
            err_clip = np.linalg.norm(pos - w.target_pos, axis=-1)  # (T, 2)
            rows["clip"].append(err_clip.ravel())
            late = slice_motion(clip, clip.num_frames // 3, clip.num_frames)
            (w3,) = evaluation_windows([name], [late], window_frames=late.num_frames)
            m3 = planner.plan_batch(w3.target_pos[None], w3.target_quat[None], None, w3.hand_joint_pos[None])[0]
            rows["clip from 1/3"].append(np.linalg.norm(body_poses(m3, c.WRIST_BODIES)[0] - w3.target_pos, axis=-1).ravel())
            traj = hand_traj_from_motion(clip)
            for label, t in (("CSV", traj), ("CSV, irregular + gap", irregular_with_gap(traj, k)),
                             ("CSV from 1/3", hand_traj_from_motion(late))):
                path = Path(tmp) / f"{name}.csv"
                save_hand_traj_csv(path, t)
                targets, rp, rq, settings = targets_to_plan(path, "hand_traj", fps=planner.fps)
                plan = plan_wrist_targets(targets, rp, rq, "inpaint", planner, source_path=str(path), settings=settings)
                known = np.ones(plan.wrist_pos_err.shape, bool) if plan.target_known is None else plan.target_known
                rows[label].append(plan.wrist_pos_err[known])
                if label == "CSV from 1/3":
                    offsets_late.append((np.linalg.norm(rp - w3.world_from_robot_pos),
                                         yaw_gap_deg(rq, w3.world_from_robot_quat)))
                if label == "CSV":
                    n = min(len(err_clip), len(plan.wrist_pos_err))
                    diffs.append(np.abs(err_clip[:n].mean() - plan.wrist_pos_err[:n].mean()))
                    offsets.append((np.linalg.norm(rp - w.world_from_robot_pos),
                                    yaw_gap_deg(rq, w.world_from_robot_quat)))
            print(f"{name}: clip {100 * err_clip.mean():.3f} / {100 * err_clip.max():.2f} cm, CSV "
                  f"{100 * rows['CSV'][-1].mean():.3f} / {100 * rows['CSV'][-1].max():.2f} cm, irregular+gap "
                  f"{100 * rows['CSV, irregular + gap'][-1].mean():.3f} / {100 * rows['CSV, irregular + gap'][-1].max():.2f} cm, "
                  f"from 1/3: clip {100 * rows['clip from 1/3'][-1].mean():.3f} / {100 * rows['clip from 1/3'][-1].max():.2f}, "
                  f"CSV {100 * rows['CSV from 1/3'][-1].mean():.3f} / {100 * rows['CSV from 1/3'][-1].max():.2f} cm",
                  flush=True)
    off, late = np.array(offsets), np.array(offsets_late)
    print(f"\n{len(names)} held-out clips, {sum(cl.num_frames for cl in clips)} frames; hybrid planner, 2-core CPU\n")
    print("| input | wrist err mean (cm) | wrist err max (cm) |")
    print("|---|---|---|")
    for label, errs in rows.items():
        e = np.concatenate(errs)
        print(f"| {label} | {100 * e.mean():.3f} | {100 * e.max():.2f} |")
    print(f"\nper-clip |mean error clip - CSV| max {100 * max(diffs):.3f} cm; placement offset from the clip's own "
          f"frame: max {1000 * off[:, 0].max():.2f} mm, {off[:, 1].max():.3f} deg; from 1/3, placed from the hands: "
          f"median {100 * np.median(late[:, 0]):.1f} cm / {np.median(late[:, 1]):.1f} deg, max {100 * late[:, 0].max():.1f} cm / "
          f"{late[:, 1].max():.1f} deg from the pelvis there")


if __name__ == "__main__":
    main()
