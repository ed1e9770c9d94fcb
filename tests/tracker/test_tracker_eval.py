"""Held-out evaluation in MuJoCo C with the tiny run's policy, its rollout files, the CLI wiring."""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np
import pytest
import tyro

from wbm.errors import UsageError
from wbm.sim.rollout import load_rollout
from wbm.tracker.evaluate import evaluate_tracker
from wbm.tracker.terms import TERMINATIONS
from wbm.tracker.train import CHECKPOINTS, replot


@pytest.mark.slow  # reads the `trained` fixture (see test_tracker_training.py)
def test_eval_on_the_held_out_clip_in_mujoco_c_writes_results_and_rollouts(trained, motions_dir, tmp_path):
    run, _, _ = trained
    out = tmp_path / "eval"
    by_sim = evaluate_tracker(run / CHECKPOINTS, motions_dir, out, ("mujoco_c",), log=lambda s: None)
    (result,) = by_sim["mujoco_c"]
    held_out = json.loads((run / "run.json").read_text())["train_clips"]
    assert result.clip not in held_out  # never trained on
    assert result.steps == 201 and 1 <= result.steps_tracked <= result.steps  # 0095_torso_turn: 202 frames at 50 Hz
    assert result.success == (result.steps_tracked == result.steps and result.failure == "")
    assert result.failure in ("", *TERMINATIONS, "nan")
    for k in ("mpjpe_local_mm", "mpjpe_global_mm", "wrist_err_global_mm", "anchor_pos_err_m", "foot_slide_cm_per_frame"):
        assert np.isfinite(getattr(result, k)) and getattr(result, k) >= 0.0, k
    assert result.ref_foot_slide_cm_per_frame < 0.05  # the reference keeps its feet planted

    summary = json.loads((out / "results.json").read_text())["summary"]["mujoco_c"]
    assert summary["clips"] == 1 and summary["success_rate"] == float(result.success)
    assert "| mujoco_c | 1 |" in (out / "results.md").read_text()

    r = load_rollout(out / "rollouts" / "mujoco_c" / f"{result.clip}.npz")
    assert r.simulator == "mujoco_c" and r.num_frames == result.steps_tracked + 1
    assert r.ref_joint_pos is not None and r.ref_base_pos.shape == r.base_pos.shape
    # Frame 0 is the reset: exactly on the reference (evaluation has no reset noise).
    np.testing.assert_allclose(r.joint_pos[0, 0], r.ref_joint_pos[0, 0], atol=1e-5)
    np.testing.assert_allclose(r.base_pos[0, 0], r.ref_base_pos[0, 0], atol=1e-5)
    assert r.metrics["mpjpe_global_mm"].shape == (1, r.num_frames)


def test_the_cli_builds_the_tracker_commands_with_nested_overrides():
    from wbm.cli import _as_union, command_tree

    cmd = tyro.cli(
        _as_union(command_tree()),
        args=["train", "tracker", "--ppo.num-envs", "8", "--env.physics.iterations", "2", "--train.iterations", "5",
              "--env.future-steps", "1", "3", "--max-minutes", "9"],
        config=(tyro.conf.OmitSubcommandPrefixes,),
    )
    assert (cmd.ppo.num_envs, cmd.env.physics.iterations, cmd.train.iterations) == (8, 2, 5)
    assert cmd.env.future_steps == (1, 3) and cmd.max_minutes == 9.0
    cmd = tyro.cli(
        _as_union(command_tree()), args=["eval", "tracker", "ckpt", "--sim", "both"], config=(tyro.conf.OmitSubcommandPrefixes,)
    )
    assert str(cmd.checkpoint) == "ckpt" and cmd.sim == "both"


@pytest.mark.slow
def test_curves_can_be_redrawn_from_the_csv(trained):
    pytest.importorskip("matplotlib")
    run, _, _ = trained
    png = run / "curves.png"
    png.unlink(missing_ok=True)
    assert replot(run) and png.stat().st_size > 10_000


@pytest.mark.slow
def test_the_trained_tracker_exports_to_onnx_with_its_joint_metadata(trained, tmp_path):
    pytest.importorskip("onnxruntime")
    from wbm.commands.export import ExportOnnx

    run, _, _ = trained
    out = tmp_path / "tracker.onnx"
    ExportOnnx(checkpoint=run, out=out).run()  # --check: onnxruntime vs the JAX policy on 64 observations
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert int(meta["obs_size"]) == 245 and int(meta["action_size"]) == 29
    assert len(json.loads(meta["joint_names"])) == 29


@pytest.mark.slow  # reads the `trained` fixture (see test_tracker_training.py)
def test_eval_of_a_users_own_csv_clip_evaluates_it_whole(trained, tmp_path):
    """`wbm eval tracker --motions my_clip.csv`: the clip is evaluated (it ended in 'the motion library
    subset is empty' when only the held-out split was kept)."""
    from robots.g1_dex3 import constants as c
    from wbm.motion.format import load_motion
    from wbm.motion.loaders import is_held_out
    from tracker_helpers import MOTIONS

    m = load_motion(MOTIONS / "0004_torso_turn.npz")
    quat_xyzw = np.concatenate([m.root_quat[:, 1:], m.root_quat[:, :1]], axis=1)
    rows = np.concatenate([m.root_pos, quat_xyzw, m.joint_pos], axis=1)[:40]  # LAFAN1 layout, 40 frames at 30 fps
    csv = tmp_path / "my_turn.csv"
    csv.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    assert not is_held_out("my_turn", 0.5) and rows.shape[1] == 7 + c.NUM_BODY_JOINTS
    run, _, _ = trained
    by_sim = evaluate_tracker(run / CHECKPOINTS, [csv], tmp_path / "eval", ("mujoco_c",), log=lambda s: None, held_out=False)
    (result,) = by_sim["mujoco_c"]
    assert result.clip == "my_turn" and result.steps == 65  # 40 frames at 30 fps = 1.3 s -> 66 frames at 50 Hz
    assert "# Tracker evaluation\n" in (tmp_path / "eval" / "results.md").read_text()


@pytest.mark.slow  # plans the probe (~10 s) and rolls 325 steps out in MuJoCo C
def test_the_shipped_tracker_turns_on_the_spot_planned_from_the_travelling_probe(tmp_path):
    """`wbm eval tracker data/checkpoints/tracker --probes turn_spot`: the probe is written as a hand trajectory,
    planned as `wbm plan` plans one (footsteps and a 180-degree turn), and the shipped tracker follows the plan to
    its end in MuJoCo C, facing the other way (measured 2026-12-24 on installment 4: anchor 0.06 m, 69 mm wrists)."""
    from wbm.commands.tracker import EvalTracker
    from wbm.math import quat_to_matrix

    out = tmp_path / "eval"
    EvalTracker(checkpoint=pathlib.Path("data/checkpoints/tracker"), probes=("turn_spot",), out=out,
                jax_cache=None).run()
    plan = out / "probes" / "turn_spot.plan.npz"
    assert plan.is_file() and (out / "probes" / "turn_spot.npz").is_file()
    (clip,) = json.loads((out / "results.json").read_text())["clips"]["mujoco_c"]
    assert clip["clip"] == "turn_spot.plan" and clip["success"], clip
    assert clip["steps_tracked"] == clip["steps"] > 300  # 6.5 s at 50 Hz
    roll = load_rollout(out / "rollouts" / "mujoco_c" / "turn_spot.plan.npz")
    heading = np.asarray(quat_to_matrix(roll.base_quat[0, -1, 0]))[:, 0]  # the pelvis' x axis, last frame
    assert heading[0] < -0.85, heading  # turned about 180 deg (within ~30 deg)
    assert clip["anchor_pos_err_m"] < 0.2


def test_the_shipped_tracker_keeps_its_wrists_near_the_g1_residuals_plan(tmp_path):
    """`wbm eval tracker --motions data/plans/box_lift.plan.npz`: the G1 residual's plan tracked to its end in MuJoCo C
    with the wrists near the plan's, what a residual trained on this tracker inherits. Measured 2026-12-25: wrists
    42.8 mm on installment 9 (installment 8: 76.3; the 2026-12-21 tracker 12-18 cm on the demos' plans)."""
    from wbm.commands.tracker import EvalTracker

    out = tmp_path / "eval"
    EvalTracker(checkpoint=pathlib.Path("data/checkpoints/tracker"), motions=(pathlib.Path("data/plans/box_lift.plan.npz"),),
                out=out, rollouts=False, jax_cache=None).run()
    (clip,) = json.loads((out / "results.json").read_text())["clips"]["mujoco_c"]
    assert clip["success"] and clip["steps_tracked"] == clip["steps"] == 275, clip
    assert clip["wrist_err_global_mm"] < 55.0, clip


def test_entering_a_clip_mid_way_windows_it_from_that_frame():
    from wbm.motion.format import standing_motion
    from wbm.motion.loaders import MotionLibrary
    from wbm.tracker.evaluate import MIN_WINDOW_S, entered_at

    long, short = standing_motion(250, 50.0), standing_motion(120, 50.0)  # 5.0 s and 2.4 s at 50 Hz
    long = dataclasses.replace(long, root_pos=long.root_pos + np.arange(250)[:, None] * np.array([0.02, 0.0, 0.0]))
    lib = MotionLibrary(names=("walk", "stand"), clips=(long, short), held_out=(True, False))
    out = entered_at(lib, (0.0, 2.0, 4.5))
    # 4.5 s leaves 0.5 s of the long clip (< MIN_WINDOW_S) and nothing of the short one; 2 s leaves 0.4 s of the short.
    assert MIN_WINDOW_S == 1.0 and out.names == ("walk", "walk@2s", "stand")
    assert out.clips[0] is long and out.held_out == (True, True, False)
    window = out.clips[1]
    assert window.num_frames == 150 and window.root_pos[0, 0] == pytest.approx(long.root_pos[100, 0])
    with pytest.raises(UsageError, match="nothing to enter"):
        entered_at(lib, (10.0,))


@pytest.mark.slow  # one 4-s rollout of the shipped tracker in MuJoCo C
def test_the_shipped_tracker_can_be_entered_mid_walk(tmp_path):
    """`wbm eval tracker --start-s 3`: a held-out walk entered at 3 s (the reference moving at ~0.6 m/s): the robot
    starts on that frame with its velocities and keeps walking (measured 2026-12-24 night on installment 4: 40 of
    40 mid-walk entries of a held-out locomotion set held, anchor <= 0.14 m)."""
    from wbm.commands.tracker import EvalTracker

    walk = pathlib.Path("data/motions_general/0612_walk.npz")
    out = tmp_path / "eval"
    EvalTracker(checkpoint=pathlib.Path("data/checkpoints/tracker"), motions=(walk,), start_s=(3.0,), out=out,
                jax_cache=None).run()
    (clip,) = json.loads((out / "results.json").read_text())["clips"]["mujoco_c"]
    assert clip["clip"] == "0612_walk@3s" and clip["steps"] == 400 - 150, clip  # 8 s at 50 Hz, entered at frame 150
    roll = load_rollout(out / "rollouts" / "mujoco_c" / "0612_walk@3s.npz")
    np.testing.assert_allclose(roll.base_pos[0, 0], roll.ref_base_pos[0, 0], atol=1e-5)  # on the reference at 3 s
    assert np.linalg.norm(roll.ref_base_pos[0, 10, 0, :2] - roll.ref_base_pos[0, 0, 0, :2]) > 0.05  # ... and moving
    assert clip["success"] and clip["anchor_pos_err_m"] < 0.2, clip
