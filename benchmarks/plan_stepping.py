"""Stepping in `wbm plan`: the hybrid planner with and without stepping (and the IK beside it) on a target 0.9 m
in front of the robot at chest height, and on the shipped demos (where no step is needed).

    python benchmarks/plan_stepping.py                  # print the table
    python benchmarks/plan_stepping.py --record         # and append it to docs/benchmarks.md

The far reach is the stepping tests' target (`tests/inpaint/test_hybrid_stepping.py`): both wrists from rest to
0.9 m ahead at z = 1.0 m over 4 s, held to 10 s (300 frames at 30 fps). The demos go through `wbm plan`'s code
path (`plan_from_demo` / `plan_from_wrists`). Planners are built and warmed up first; frames/s = frames / wall time
of the planning call at batch 1, torch on one CPU thread; rounds interleave the planners, the median is kept.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.report import append_table

REPO = Path(__file__).resolve().parents[1]
DEMOS = ("box_lift", "bowl_handover", "mug_pick_place", "pour", "lid_open_close")


def far_reach(x=0.9, num_frames=300, ramp=120):
    from wbm.motion.kinematics import stand_target_poses
    from wbm.math import min_jerk

    p0, q0 = stand_target_poses()
    p1 = np.array([[x, 0.2, 1.0], [x, -0.2, 1.0]])
    s = min_jerk(np.arange(num_frames) / ramp)
    return p0[None] + s[:, None, None] * (p1 - p0)[None], np.broadcast_to(q0, (num_frames, 2, 4)).copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--notes", default="")
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()

    import torch

    from wbm.inpaint.planner import InpaintPlanner, plan_from_demo, planner_config
    from wbm.motion.ik import WholeBodyIK, ik_config
    from wbm.motion.metrics import motion_metrics
    from wbm.motion.stepping import plan_with_stepping

    torch.set_num_threads(1)
    base = InpaintPlanner.load(REPO / "data" / "checkpoints" / "inpaint")
    hybrid = {st: InpaintPlanner(base.model, planner_config(stepping=st), checkpoint=base.checkpoint) for st in (True, False)}
    ik = WholeBodyIK(ik_config(on_unreachable="report"))
    pos, quat = far_reach()

    def far_hybrid(st):
        (m,), (r,) = hybrid[st].plan_batch_with_reports(pos[None], quat[None])
        return m, r.pos_err, len(r.footsteps)

    def far_ik(st):
        if st:
            sp = plan_with_stepping(ik, pos, quat, 30.0)
            return sp.result.motion, sp.result.report.pos_err, len(sp.footsteps)
        res = ik.plan(pos, quat, 30.0)
        return res.motion, res.report.pos_err, 0

    cases = {("0.9 m reach", "hybrid", st): (lambda st=st: far_hybrid(st)) for st in (True, False)}
    cases.update({("0.9 m reach", "ik", st): (lambda st=st: far_ik(st)) for st in (True, False)})
    paths = [REPO / "data" / "demos" / f"{d}.npz" for d in DEMOS]
    for st in (True, False):
        def demos(st=st):
            plans = [plan_from_demo(p, hybrid[st]) for p in paths]
            return plans, None, sum(len(p.motion.meta.get("footsteps", [])) for p in plans)
        cases["five demos", "hybrid", st] = demos
    for fn in cases.values():
        fn()  # warm-up
    seconds = {k: [] for k in cases}
    out = {}
    for _ in range(args.repeats):
        for k, fn in cases.items():
            t0 = time.perf_counter()
            out[k] = fn()
            seconds[k].append(time.perf_counter() - t0)
    rows = []
    for k, (res, err, n_steps) in out.items():
        s = float(np.median(seconds[k]))
        if k[0] == "five demos":
            frames = sum(p.motion.num_frames for p in res)
            jerk = float(np.mean([motion_metrics(p.motion, p.target_pos, p.target_quat)["joint_jerk_mean_abs_rad_s3"] for p in res]))
            viol = int(sum(motion_metrics(p.motion)["joint_vel_violations"] for p in res))
            last = max(float(p.wrist_pos_err[-30:].max()) for p in res)
        else:
            frames = res.num_frames
            m = motion_metrics(res, pos, quat)
            jerk, viol, last = m["joint_jerk_mean_abs_rad_s3"], int(m["joint_vel_violations"]), float(err[-30:].max())
        rows.append([k[0], k[1], "on" if k[2] else "off", n_steps, 100 * last, jerk, viol, frames / s])
    append_table(
        "wbm plan with and without stepping",
        ["input", "planner", "stepping", "footsteps", "wrist err, last 30 frames, max (cm)", "jerk (rad/s^3)",
         "joint-velocity-limit violations", "frames/s (cpu, batch 1)"],
        rows,
        notes=(f"`benchmarks/plan_stepping.py`: median of {args.repeats} interleaved rounds, torch on 1 CPU thread; "
               "the 0.9 m reach is 300 frames. " + args.notes),
        record=args.record,
    )


if __name__ == "__main__":
    main()
