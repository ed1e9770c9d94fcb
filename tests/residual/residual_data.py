"""Paths of the shipped demos the residual tests use (a uniquely named module: `conftest` names collide across test folders)."""

import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]
BOX_LIFT = ROOT / "data" / "demos" / "box_lift.npz"
LID = ROOT / "data" / "demos" / "lid_open_close.npz"
# The 2026-12-21 tracker (a float32 actor copy), not data/checkpoints/tracker (retrained by the GPU installments):
# its wrists miss box_lift's plan by 12-15 cm, the case the scripted grasp and the command shaping were built and
# measured on (a tracker that tracks the plan closely leaves them nothing to correct).
TRACKER_2026_12_21 = ROOT / "data" / "checkpoints" / "tracker_2026-12-21"
