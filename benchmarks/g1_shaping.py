"""Shape a tracker command for a G1 plan (issue 25): body joints that put the frozen tracker's wrists on the plan's.

Iterative reference shaping (`wbm.residual.shaping`): roll the frozen tracker out on the command (first: the
plan) in MuJoCo C from frame 0 at VOC 0 with a zero residual and the objects present, correct the waist and arm
joints by a damped least-squares step toward the plan's wrists, smooth, repeat. Prints one row per iteration
(wrist error mean / max, pelvis error, the object's rise, first failure, hand links touching, the body-joint
reward against the plan's and the command's joints, the correction's size and rate) and writes the best
iteration's command, in the plan format, atomically:

    python benchmarks/g1_shaping.py --plan data/plans/box_lift.plan.npz --out data/plans/box_lift.command.npz
    python benchmarks/g1_shaping.py --demo data/demos/mug_pick_place.npz --plan data/plans/mug_pick_place.plan.npz

Then train or evaluate on it: `wbm train residual --robot g1_dex3 --g1.tracker-command FILE ...`,
`python benchmarks/g1_feasibility.py --tracker-command FILE`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--demo", default=str(ROOT / "data" / "demos" / "box_lift.npz"))
    ap.add_argument("--plan", default=str(ROOT / "data" / "plans" / "box_lift.plan.npz"))
    ap.add_argument("--tracker", default=str(ROOT / "data" / "checkpoints" / "tracker"))
    ap.add_argument("--out", default=None, help="the command file (default: runs/plans/<plan stem>.command.npz)")
    ap.add_argument("--shaping", default="{}", help="JSON overrides of ShapingConfig (joints: names of constants groups, "
                    'e.g. {"iterations": 5, "gain": 0.5, "joints": ["WAIST_JOINTS", "ARM_JOINTS"]})')
    ap.add_argument("--json", default=None, help="also write the rows here")
    return ap.parse_args(argv)


def shaping_config(overrides: dict):
    from robots.g1_dex3 import constants as c
    from wbm.residual.shaping import ShapingConfig

    kw = dict(overrides)
    fields = {f.name for f in dataclasses.fields(ShapingConfig)}
    unknown = sorted(set(kw) - fields)
    if unknown:
        raise SystemExit(f"--shaping: unknown fields {unknown}; expected some of {sorted(fields)}")
    if "joints" in kw:
        bad = [g for g in kw["joints"] if not isinstance(getattr(c, g, None), tuple)]
        if bad:
            raise SystemExit(f"--shaping: joints {bad} are not joint groups of robots.g1_dex3.constants (e.g. WAIST_JOINTS)")
        kw["joints"] = tuple(j for group in kw["joints"] for j in getattr(c, group))
    return ShapingConfig(**kw)


COLUMNS = (
    "iteration", "wrist_err_cm", "wrist_err_max_cm", "pelvis_err_cm", "max_lift_m", "first_failure_frame", "contacts_left",
    "contacts_right", "object_err_cm", "body_term_vs_plan", "body_term_vs_command", "correction_max_rad",
    "correction_rate_max", "step_scale", "kept", "seconds",
)


def main(argv=None) -> None:
    args = parse_args(argv)
    from wbm.fileio import atomic_write_text, check_output_file
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.shaping import command_path_for, save_tracker_command, shape_tracker_command

    out = check_output_file(pathlib.Path(args.out) if args.out else command_path_for(args.plan, "runs/plans"), (".npz",))
    cfg = shaping_config(json.loads(args.shaping))
    t0 = time.monotonic()
    times = []

    def log(line: str) -> None:
        times.append(time.monotonic() - t0)
        print(f"[{times[-1]:.0f} s] {line}", flush=True)

    command, rows = shape_tracker_command(g1_residual_config(args.demo, args.plan, tracker=args.tracker), cfg, log=log)
    for row, t1, t_prev in zip(rows, times, [0.0, *times[:-1]]):
        row["seconds"] = t1 - t_prev
    save_tracker_command(out, command)
    best = command.motion.meta["tracker_command"]["iteration"]
    fmt = lambda v: "–" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))  # noqa: E731
    print(f"{pathlib.Path(args.plan).name}, shaping {dataclasses.asdict(cfg)}")
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for row in rows:
        print("| " + " | ".join(fmt(row.get(k)) for k in COLUMNS) + " |")
    print(f"wrote {out} (iteration {best}: wrists {rows[best]['wrist_err_cm']:.1f} cm mean, the plan's "
          f"{rows[0]['wrist_err_cm']:.1f} cm)")
    if args.json:
        atomic_write_text(pathlib.Path(args.json), json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
