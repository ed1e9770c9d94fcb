"""`wbm plan` on the shipped demos: accuracy, motion quality and frames/s of each planner.

    python benchmarks/plan_demos.py                     # print the table
    python benchmarks/plan_demos.py --record            # and append it to docs/benchmarks.md

Each demo of `data/demos` (with its Dex3 reference beside it) is planned by the code
path of `wbm plan`: `wbm.inpaint.planner.plan_from_demo` for the inpainting planner
with each refinement (`wholebody` = the hybrid, the default; `none` = the raw
network; `arms` = the older arm steps), `wbm.motion.plan.plan_from_wrists` for the
IK. Every planner is built and warmed up on one demo first (model and URDF loading
are not timed); frames/s = demo frames / wall time of the planning call, at batch 1,
torch on one CPU thread. The rounds (`--repeats`) interleave the planners, so a
change in the machine's load touches all of them; the table keeps the median round.
Metrics: `wbm.motion.metrics.motion_metrics` against the plan's own wrist targets
(jerk, joint-velocity-limit violations: frame steps over the URDF limit, foot slide
with the 4 cm contact height of `wbm eval plan`, COM outside support, the COM's and the cart-table ZMP's margins
to the support polygon: `wbm.motion.metrics.zmp_xy`); "frames above
2 cm / 10 deg" = the plan's `unreachable` frames (what `wbm plan` reports).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.report import append_table

REPO = Path(__file__).resolve().parents[1]
DEMOS = ("box_lift", "bowl_handover", "mug_pick_place", "pour", "lid_open_close")


def planners(self_collisions: bool):
    """name -> plan(demo_path) -> Plan, the code paths of `wbm plan`."""
    from wbm.demo.format import load_demo
    from wbm.demo.retarget import default_dex3_ref, load_dex3_hand_reference
    from wbm.inpaint.planner import InpaintPlanner, plan_from_demo, planner_config
    from wbm.motion.ik import ik_config
    from wbm.motion.plan import plan_from_wrists
    from wbm.motion.refine import refine_config

    base = InpaintPlanner.load(REPO / "data" / "checkpoints" / "inpaint")
    out = {}
    for name, refine in (("inpaint (hybrid)", "wholebody"), ("inpaint (raw)", "none"), ("inpaint (arms)", "arms")):
        cfg = planner_config(refine=refine, wholebody=refine_config(self_collisions=self_collisions))
        planner = InpaintPlanner(base.model, cfg, checkpoint=base.checkpoint)
        out[name] = lambda path, p=planner: plan_from_demo(path, p)
    cfg = ik_config(on_unreachable="report", self_collisions=self_collisions)

    def ik(path):
        demo = load_demo(path)
        hand, g1_wrist = load_dex3_hand_reference(default_dex3_ref(path), demo.num_frames)
        return plan_from_wrists(demo.wrist_pos, demo.wrist_quat, demo.object_pos, demo.fps, hand_joint_pos=hand,
                                g1_wrist_w=g1_wrist, ik_config=cfg, demo_path=str(path))

    out["ik"] = ik
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="timing rounds over all demos (median kept)")
    ap.add_argument("--no-self-collisions", action="store_true", help="IK and hybrid without self-collision avoidance")
    ap.add_argument("--notes", default="", help="extra text under the table (e.g. the machine's load)")
    ap.add_argument("--record", action="store_true", help="append the table to docs/benchmarks.md (default: print only)")
    args = ap.parse_args()

    import torch

    from wbm.motion.metrics import SUPPORT_HEIGHT, motion_metrics

    torch.set_num_threads(1)
    paths = [REPO / "data" / "demos" / f"{d}.npz" for d in DEMOS]
    plan_fns = planners(not args.no_self_collisions)
    for fn in plan_fns.values():
        fn(paths[0])  # warm-up: solver construction, allocations
    seconds = {(n, d): [] for n in plan_fns for d in DEMOS}
    plans = {}
    for _ in range(args.repeats):
        for name, fn in plan_fns.items():
            for d, path in zip(DEMOS, paths):
                t0 = time.perf_counter()
                plans[name, d] = fn(path)
                seconds[name, d].append(time.perf_counter() - t0)
    rows = []
    for name in plan_fns:
        total_f = total_s = 0.0
        for d in DEMOS:
            plan = plans[name, d]
            m = motion_metrics(plan.motion, plan.target_pos, plan.target_quat, contact_height=SUPPORT_HEIGHT)
            s = float(np.median(seconds[name, d]))
            total_f, total_s = total_f + plan.motion.num_frames, total_s + s
            rows.append([d, name, 100 * m["wrist_pos_err_mean_m"], 100 * m["wrist_pos_err_max_m"],
                         float(np.degrees(m["wrist_rot_err_mean_rad"])), int(plan.unreachable.sum()),
                         m["joint_jerk_mean_abs_rad_s3"], int(m["joint_vel_violations"]),
                         m["foot_slide_mean_cm_per_frame"], m["com_outside_frac"], 100 * m["com_margin_min_m"],
                         m["zmp_outside_frac"], 100 * m["zmp_margin_min_m"], plan.motion.num_frames / s])
        rows.append(["all five", name, "", "", "", "", "", "", "", "", "", "", "", total_f / total_s])
    append_table(
        "wbm plan on the shipped demos: hybrid vs raw network vs arm steps vs IK",
        ["demo", "planner", "wrist err mean (cm)", "wrist err max (cm)", "wrist rot err (deg)",
         "frames above 2 cm / 10 deg", "jerk (rad/s^3)", "joint-velocity-limit violations", "foot slide (cm/frame)",
         "COM outside support", "COM margin min (cm)", "ZMP outside support", "ZMP margin min (cm)",
         "frames/s (cpu, batch 1)"],
        rows,
        notes=("`benchmarks/plan_demos.py` (module docstring): the `wbm plan` code path per demo, planners built and "
               f"warmed up first, median of {args.repeats} interleaved rounds, torch on 1 CPU thread; self-collisions "
               f"{'off' if args.no_self_collisions else 'on'} (IK and hybrid). " + args.notes),
        record=args.record,
    )


if __name__ == "__main__":
    main()
