"""The whole G1 chain on the CPU, through the commands: demo -> plan -> tracker -> residual -> eval -> view.

One test, as a user would run it: `wbm train residual --robot g1_dex3` on a
shipped demo with no plan (it plans with the shipped inpainting model) and an
untrained tracker checkpoint (none is shipped yet), 2 envs x 2 iterations of
the release's learner (FlashSAC) with small networks: the session's `g1_job`
(conftest.py), which tests/residual/test_g1_flashsac.py resumes, so the G1
iteration compiles once per run; `wbm eval residual` of the job in MuJoCo C;
`wbm view --screenshot` of the rollout (robot, object, contacts, the plan as a
ghost). The residual PPO learner is the Sharpa tests' (test_residual_training.py).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from residual_data import BOX_LIFT
from residual_jobs import G1_JOB_ITERATIONS, g1_train_command


def test_demo_to_plan_to_tracker_to_residual_to_eval_to_view(g1_job, tmp_path):
    from wbm.motion.plan import file_sha256, load_plan, robot_to_world
    from wbm.commands.residual import EvalResidual
    from wbm.residual.config import ResidualEvalConfig
    from wbm.residual.train import read_csv_rows
    from wbm.rl.checkpoint import latest_checkpoint, read_header
    from wbm.sim.rollout import load_rollout

    out, tracker = g1_job
    # No tracker at the default path and none given: a clear error that says how to get one.
    with pytest.raises(SystemExit, match="wbm train tracker"):
        g1_train_command(tmp_path / "job", tmp_path / "missing", 1).run()

    # Plan: the shipped inpainting model's, of this demo.
    plan = load_plan(out / "plan.npz")
    assert plan.planner == "inpaint" and plan.demo_sha256 == file_sha256(BOX_LIFT) and plan.hand_reference == "dex3_ref"
    # Residual: two FlashSAC iterations of the G1 task, every reward term logged and finite.
    rows = read_csv_rows(out / "cws_s0" / "progress.csv")
    assert [int(r["iteration"]) for r in rows] == list(range(1, G1_JOB_ITERATIONS + 1)) == [1, 2]
    for r in rows:
        for term in ("pelvis_pos", "body", "object_pos", "progress", "palm_pos", "cws", "missed", "unintended", "termination"):
            assert f"env/reward/{term}" in r, term
        assert r["env/nan_resets"] == 0.0
        for k, v in r.items():  # the learner's update metrics are NaN until learning starts (the first iteration)
            assert math.isfinite(v) or (math.isnan(v) and r["sac/learning"] == 0.0 and not k.startswith(("env/", "curriculum/"))), k
        assert r["curriculum/w/force_closure"] == 0.0 and r["curriculum/w/cws"] == 10.0
        for k in ("contacts/left", "contacts/right", "residual/body", "residual/fingers", "err/wrist_pos", "object/lift"):
            assert f"env/{k}" in r, k  # the diagnostics of progress.csv
    assert [r["sac/learning"] for r in rows] == [0.0, 1.0]  # so the second row is finite throughout
    results = json.loads((out / "results.json").read_text())
    assert results["robot"] == "g1_dex3" and results["algo"] == "flashsac" and results["iterations"] == 2
    assert results["env_steps_per_run"] == 2 * 2 * 4  # envs x iterations x steps
    ckpt = latest_checkpoint(out / "cws_s0" / "checkpoints")
    meta = read_header(ckpt)["metadata"]
    assert meta["robot"] == "g1_dex3" and meta["task"]["plan"] == str(out / "plan.npz") and meta["task"]["tracker"] == str(tracker)
    assert read_header(ckpt)["action_size"] == 43 and meta["action_layout"] == {"body": [0, 29], "fingers": [29, 43]}

    # Evaluation in MuJoCo C: metrics and a rollout with the plan as its reference robot.
    dest = tmp_path / "eval"
    steps = 30  # evaluation starts are immediate: 30 frames of the plan
    EvalResidual(checkpoint=out / "cws_s0", eval=ResidualEvalConfig(episodes=1, steps=steps, rollout_episodes=1), out=dest).run()
    summary = json.loads((dest / "summary.json").read_text())
    for k in ("completion_ratio", "task_success", "add_auc", "sp_sr", "mp_sr", "mppe_cm"):
        assert k in summary
    assert summary["episodes"] == 1 and summary["frames"] == steps + 1 and summary["simulator"] == "mujoco_c"
    roll = load_rollout(dest / "rollout.npz")
    assert roll.robot == "g1_dex3" and roll.base_names == ("pelvis",) and roll.joint_pos.shape == (1, steps + 1, 43)
    assert roll.contact_mask is not None and roll.contact_mask.shape[2:] == (2, 1, 7)  # per hand, part, Dex3 link
    root_w, _ = robot_to_world(plan.motion.root_pos[0], plan.motion.root_quat[0], plan.world_from_robot_pos, plan.world_from_robot_quat)
    np.testing.assert_allclose(roll.ref_base_pos[0, 0, 0], root_w, atol=1e-4)  # the ghost is the plan, in the demo's world
    np.testing.assert_allclose(roll.base_pos[0, 0, 0], root_w, atol=1e-4)  # and the robot starts on it
    assert np.abs(roll.object_pos[0, 0] - roll.ref_object_pos[0, 0]).max() <= 0.01 * np.sqrt(2) + 1e-4
    assert roll.metadata["table"]["height"] == pytest.approx(0.75)

    # View: the rollout renders (robot, box, table, the plan as a translucent robot).
    from PIL import Image

    from wbm.viewer import render
    from wbm.commands.view import View
    from wbm.viewer.scene_graph import build_scene_graph

    try:
        render.gl_backend()
    except render.RenderError as e:
        pytest.skip(f"no offscreen GL backend for the view screenshot: {e}")
    graph = build_scene_graph([dest / "rollout.npz"])
    (layer,) = graph.layers
    assert layer.kind == "rollout" and layer.num_frames == steps + 1
    roles = {m.role for m in layer.meshes}
    assert {"robot", "robot_ref", "object", "object_ref", "table"} <= roles  # the plan as a ghost robot, the box and its ghost
    shot = tmp_path / "g1.png"
    View(files=(dest / "rollout.npz",), screenshot=shot, frame=steps, width=160, height=120, mesh_cell=0.01).run()
    with Image.open(shot) as img:
        assert img.size == (160, 120)
        pixels = np.asarray(img.convert("RGB"), np.int16)
    assert pixels.reshape(-1, 3).std(0).max() > 10  # not a blank frame
