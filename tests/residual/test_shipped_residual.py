"""The shipped Sharpa `cws` policy (`data/checkpoints/residual/box_lift`) still lifts and holds the box in MuJoCo C.

Trained on a GPU in MJX (docs/results.md, second GPU run), judged in MuJoCo C: one evaluation episode from frame 0
at VOC 0 with the box shifted by up to 1 cm must lift the box to the reference's height (15 cm) and keep every
frame within the paper's failure line. It fails if the task, the scene or the simulator settings drift from
what the policy was trained on (the MJX / MuJoCo C gap this policy was the first to close).
"""

from __future__ import annotations

import pathlib

import numpy as np

from wbm.residual.config import ResidualEvalConfig
from wbm.residual.evaluate import evaluate_checkpoint

REPO = pathlib.Path(__file__).resolve().parents[2]
SHIPPED = REPO / "data" / "checkpoints" / "residual" / "box_lift"


def test_the_shipped_cws_policy_lifts_the_box_in_mujoco_c(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)  # the checkpoint names its demo relative to the repository
    summary = evaluate_checkpoint(SHIPPED, ResidualEvalConfig(episodes=1, object_noise=0.01, rollout_episodes=1), out=tmp_path)
    assert summary["completion_ratio"] == 1.0 and summary["invalid_frames"] == 0
    rollout = np.load(tmp_path / "rollout.npz")
    box_z = rollout["object_pos"][0, :, 0, 2]  # (T,) the box's height
    ref_z = rollout["ref_object_pos"][0, :, 0, 2]
    assert ref_z.max() - ref_z[0] > 0.14  # the reference lifts the box 15 cm
    assert box_z.max() - box_z[0] > 0.12, f"the box rose only {100 * (box_z.max() - box_z[0]):.1f} cm"
