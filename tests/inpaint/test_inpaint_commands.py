"""`wbm train inpaint`, `wbm plan` (inpaint, the default) and `wbm eval plan` end to end, small."""

import json
import shutil

import numpy as np
from inpaint_data import MOTIONS, REPO

from wbm.cli import main


def test_wbm_train_inpaint_writes_a_loadable_run_and_resumes(tmp_path):
    motions = tmp_path / "motions"
    motions.mkdir()
    for name in ("0000_reach", "0001_lift", "0004_torso_turn"):
        shutil.copy(MOTIONS / f"{name}.npz", motions / f"{name}.npz")
    out = tmp_path / "run"
    args = ["train", "inpaint", "--motions", str(motions), "--out", str(out), "--tokenizer-steps", "4", "--pose-steps", "2",
            "--batch-size", "4", "--ship", str(tmp_path / "ship")]
    main(args)
    for f in ("config.json", "model.safetensors", "train_state.json", "train_state.safetensors", "log.csv", "losses.png"):
        assert (out / f).is_file(), f
    state = json.loads((out / "train_state.json").read_text())
    assert state["stage"] == "done" and state["tokenizer_step"] == 4 and state["pose_step"] == 2
    main(args[:-2] + ["--pose-steps", "3"])  # resume: one more stage-2 step, stage 1 untouched
    state = json.loads((out / "train_state.json").read_text())
    assert state["tokenizer_step"] == 4 and state["pose_step"] == 3
    rows = (out / "log.csv").read_text().splitlines()
    assert rows[0].startswith("stage,step") and len(rows) > 3
    from wbm.inpaint.model import load_inpaint_model

    shipped = json.loads((tmp_path / "ship" / "config.json").read_text())
    assert shipped["weights_dtype"] == "float16"
    load_inpaint_model(tmp_path / "ship")


def test_wbm_plan_uses_the_hybrid_inpainting_planner_by_default(tmp_path, capsys, monkeypatch):
    from wbm.motion.metrics import motion_metrics
    from wbm.motion.plan import load_plan

    demo = tmp_path / "pour.npz"
    shutil.copy(REPO / "data" / "demos" / "pour.npz", demo)
    shutil.copy(REPO / "data" / "demos" / "pour.dex3_ref.npz", tmp_path / "pour.dex3_ref.npz")
    monkeypatch.chdir(tmp_path)
    main(["plan", str(demo), "--checkpoint", str(REPO / "data" / "checkpoints" / "inpaint")])
    plan = load_plan(tmp_path / "runs" / "plans" / "pour.plan.npz")  # default outputs go under runs/
    assert plan.planner == "inpaint" and plan.hand_reference == "dex3_ref"
    assert np.isfinite(plan.motion.joint_pos).all() and plan.planner_settings["checkpoint"].endswith("inpaint")
    assert plan.planner_settings["refine"] == "wholebody" and plan.planner_settings["wholebody"]["self_collisions"]
    printed = capsys.readouterr().out
    assert "inpaint (wholebody): wrist error above 2.0 cm or 10 deg on" in printed, printed
    # Measured: 0.03 cm mean, 0.5 cm max on pour (the raw network: 3.3 / 6.7 cm), no velocity-limit violation.
    m = motion_metrics(plan.motion, plan.target_pos, plan.target_quat)
    assert m["wrist_pos_err_mean_m"] < 0.01 and m["joint_vel_violations"] == 0


def test_wbm_eval_plan_writes_the_table(tmp_path, capsys):
    out = tmp_path / "results.md"
    main(["eval", "plan", "--planners", "inpaint", "--max-clips", "2", "--keyframe-every", "0", "--out", str(out)])
    text = out.read_text()
    printed = capsys.readouterr().out.splitlines()  # piped (not a terminal): whole markdown rows, no bar leftovers
    rows = [line for line in text.splitlines() if line.startswith("| inpaint |")]
    assert rows and all(row in printed for row in rows), printed
    assert not any("━" in line for line in printed)
    assert "| reference |" in text and "| inpaint |" in text and "| inpaint (raw) |" in text and "| inpaint (arms) |" in text
    assert "| tpose (196) | inpaint |" in text and "| side_reach (166) | inpaint (raw) |" in text  # the default probes
    raw = json.loads(out.with_suffix(".json").read_text())
    assert len(raw["clips"]) == 2
    inpaint = next(r for r in raw["results"] if r["name"] == "inpaint")
    assert inpaint["metrics"]["wrist_pos_err_mean_m"] < 0.03 and inpaint["frames_per_second"] > 0
