"""Write the shipped example hand trajectory, `data/hand_traj/pour_wrists.csv`.

    python tools/example_hand_traj.py

What a video hand tracker gives: the human wrists of the `pour` demo (`data/demos/pour.npz`, MANO wrist frames,
so the file declares `# wrist_frame: mano`) with its retargeted Dex3 finger joints (`pour.dex3_ref.npz`), at
sample times jittered by a seeded +-0.3 frame (an irregular 30 Hz stream) and the left hand lost from 2.0 s
to 2.4 s (empty cells). No objects: the robot is placed from the hands alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "data" / "hand_traj" / "pour_wrists.csv"


def main() -> None:
    from wbm.demo.format import load_demo
    from wbm.demo.retarget import load_dex3_hand_reference
    from wbm.motion.hand_traj import HandTrajectory, save_hand_traj_csv

    demo = load_demo(REPO / "data" / "demos" / "pour.npz")
    hand, _ = load_dex3_hand_reference(REPO / "data" / "demos" / "pour.dex3_ref.npz", demo.num_frames)
    T = demo.num_frames
    rng = np.random.default_rng(0)
    time = np.arange(T) / demo.fps
    time[1:-1] += rng.uniform(-0.3, 0.3, T - 2) / demo.fps
    pos, quat = demo.wrist_pos.astype(np.float64).copy(), demo.wrist_quat.astype(np.float64).copy()
    lost = (time >= 2.0) & (time < 2.4)
    pos[lost, 0], quat[lost, 0] = np.nan, np.nan
    traj = HandTrajectory(time, pos, quat, np.asarray(hand, dtype=np.float64), "mano", str(OUT))
    save_hand_traj_csv(OUT, traj)
    print(f"wrote {OUT}: {T} samples over {time[-1]:.2f} s, left hand lost on {int(lost.sum())}")


if __name__ == "__main__":
    main()
