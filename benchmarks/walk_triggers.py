"""Which library clips the walking planner walks, per program, and by which trigger.

    python benchmarks/walk_triggers.py                  # print the table
    python benchmarks/walk_triggers.py --record         # and append it to docs/benchmarks.md

Every clip of the motion library (`data/motions` and `data/motions_general`, or the folders given) is moved into the
robot frame of its first frame (as `wbm eval plan` plans it) and its wrist poses (`*_wrist_yaw_link`) are handed to
`wbm.motion.walking.targets_travel`, the check both planners make before planning. A clip that walks is put down to
the turn trigger (`walking.body_turn` above `WalkConfig.turn_trigger_rad`) or else to the reach trigger (targets out
of the planted feet's reach, `stepping.out_of_reach_frames`, while they move). Programs whose reference keeps the feet
planted should not walk; `walk`, `side_walk`, `pivot` (and the stepping `step`, `turn`, `step_reach`) step in their
reference. Also listed: the largest turn of the wrists' facing (`support_path`'s heading) and of the body
(`body_turn`) over the program's clips. No solver runs: seconds for the whole library.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.report import append_table

REPO = Path(__file__).resolve().parents[1]


def _shown(folder: Path) -> str:
    return str(folder.relative_to(REPO)) if folder.is_relative_to(REPO) else str(folder)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="*", type=Path,
                    default=[REPO / "data" / "motions", REPO / "data" / "motions_general"])
    ap.add_argument("--notes", default="")
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()

    from robots.g1_dex3 import constants as c
    from wbm.motion import stepping, walking
    from wbm.motion.format import load_motion
    from wbm.motion.kinematics import body_poses
    from wbm.motion.plan import motion_to_robot_frame, robot_frame_from_motion

    step_cfg, cfg = stepping.stepping_config(), walking.walk_config()
    feet0, _ = stepping.stand_feet()
    count = collections.defaultdict(collections.Counter)
    facing = collections.defaultdict(float)
    turned = collections.defaultdict(float)
    for folder in args.folders:
        for path in sorted(folder.glob("*.npz")):
            program = path.stem.split("_", 1)[1]
            motion = load_motion(path)
            ref = motion_to_robot_frame(motion, *robot_frame_from_motion(motion))
            targets, _ = body_poses(ref, c.WRIST_BODIES)  # (T, 2, 3)
            support = walking.support_path(targets, motion.fps, feet0, cfg)
            turn = float(np.abs(walking.body_turn(targets, support, motion.fps, cfg)).max())
            walks = walking.targets_travel(targets, motion.fps, feet0, step_cfg, cfg)
            count[program]["clips"] += 1
            count[program]["walk"] += walks
            count[program]["turn"] += walks and turn > cfg.turn_trigger_rad
            count[program]["reach"] += walks and turn <= cfg.turn_trigger_rad
            facing[program] = max(facing[program], float(np.abs(support[:, 2] - support[0, 2]).max()))
            turned[program] = max(turned[program], turn)
    rows = [[p, n["clips"], n["walk"], n["turn"], n["reach"], facing[p], turned[p]] for p, n in count.items()]
    rows.append(["all", *(sum(n[k] for n in count.values()) for k in ("clips", "walk", "turn", "reach")), "", ""])
    append_table(
        "Library clips that walk, per program (walking planner's triggers)",
        ["program", "clips", "walk", "by the turn trigger", "by the reach trigger", "facing turn max (rad)",
         "body turn max (rad)"],
        rows,
        notes=("`benchmarks/walk_triggers.py` (module docstring): `walking.targets_travel` on every clip's wrists in "
               f"its robot frame; folders {', '.join(_shown(f) for f in args.folders)}. " + args.notes),
        record=args.record,
    )


if __name__ == "__main__":
    main()
