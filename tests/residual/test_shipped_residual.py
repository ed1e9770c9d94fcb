"""The shipped `cws` policies still lift and hold the box in MuJoCo C: the Sharpa hands'
(`data/checkpoints/residual/box_lift`) and the G1 + Dex3's on the frozen tracker (`data/checkpoints/residual_g1/box_lift`).

Trained on a GPU in MJX (docs/results.md: the Sharpa's second GPU run, the G1's fourth), judged in MuJoCo C: one
evaluation episode from frame 0 at VOC 0 with the box shifted by up to 1 cm must lift the box to near the
reference's height (15 cm) and keep every frame within the paper's failure line. It fails if the task, the
scene, the simulator settings, the plan or the tracker a policy runs on drift from what it was trained on, or if
its float16 weights (`wbm export policy`) stop loading as trained. The G1's frozen tracker is shipped with it
(`residual_g1/box_lift/tracker`, the actor of tracker installment 9), its fingerprint checked on load, so that
retraining the shipped tracker (`data/checkpoints/tracker`) does not move the residual onto another base.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from wbm.residual.config import ResidualEvalConfig
from wbm.residual.evaluate import evaluate_checkpoint
from wbm.rl.checkpoint import read_header

REPO = pathlib.Path(__file__).resolve().parents[2]
SHIPPED = {
    "sharpa": REPO / "data" / "checkpoints" / "residual" / "box_lift",
    "g1_dex3": REPO / "data" / "checkpoints" / "residual_g1" / "box_lift",
}


@pytest.mark.parametrize("robot", sorted(SHIPPED))
def test_the_shipped_cws_policy_lifts_the_box_in_mujoco_c(tmp_path, monkeypatch, robot):
    monkeypatch.chdir(REPO)  # the checkpoint names its demo (and the G1's plan and tracker) relative to the repository
    assert read_header(SHIPPED[robot])["policy_weights"] == "float16"  # shipped at half size
    summary = evaluate_checkpoint(SHIPPED[robot], ResidualEvalConfig(episodes=1, object_noise=0.01, rollout_episodes=1), out=tmp_path)
    assert summary["completion_ratio"] == 1.0 and summary["invalid_frames"] == 0
    rollout = np.load(tmp_path / "rollout.npz")
    box_z = rollout["object_pos"][0, :, 0, 2]  # (T,) the box's height
    ref_z = rollout["ref_object_pos"][0, :, 0, 2]
    assert ref_z.max() - ref_z[0] > 0.14  # the reference lifts the box 15 cm
    assert box_z.max() - box_z[0] > 0.12, f"the box rose only {100 * (box_z.max() - box_z[0]):.1f} cm"
