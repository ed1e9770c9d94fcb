"""The real task in MJX on the CPU: two contact-reward variants side by side for a few PPO iterations.

One module fixture trains `cws` and `none` together (2 envs each, 4 steps per
iteration, 2 iterations: the only MJX compiles of these tests), then resumes for
a third iteration; the tests read its CSVs, checkpoints and results, and
evaluate a checkpoint in MuJoCo C through `wbm eval residual`.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wbm.residual.config import TERM_NAMES, sharpa_residual_config
from wbm.residual.learners import residual_ppo_config
from wbm.residual.train import RunConfig, read_csv_rows, train_variants, variant_grid

from residual_data import BOX_LIFT
from xla_effort import FAST_COMPILE, least_xla_optimization


def _run(out, iterations: int) -> RunConfig:
    return RunConfig(
        task=sharpa_residual_config(str(BOX_LIFT)),
        # The default network (512-256-128): its vmapped init froze the 2-core CPU before the fix in wbm.rl.networks.
        learner=residual_ppo_config(2, 4, num_minibatches=2, num_epochs=1),
        variants=variant_grid(["cws", "none"], [0]),
        out=str(out),
        max_iterations=iterations,
        final_eval=False,  # the MJX evaluation is one more MJX compile; the CPU smoke command runs it
        checkpoint_minutes=1e9,
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory, box_env):
    out = tmp_path_factory.mktemp("residual_run")
    # Compile-bound: 2 + 1 iterations of 2 envs; the init and the iteration also without the fusion emitters
    # (tests/xla_effort.py: this training 339 -> 231 CPU s from an empty cache, the same losses to 3-4 digits).
    with least_xla_optimization():
        first = train_variants(_run(out, 2), env=box_env, compiler_options=FAST_COMPILE)
        # the same compiled programs (`variant_trainer` cache: the same compiler options)
        resumed = train_variants(_run(out, 3), env=box_env, compiler_options=FAST_COMPILE)
    return out, first, resumed


def test_ppo_iterations_log_every_reward_term_without_nan(trained):
    out, first, resumed = trained
    for name in ("cws_s0", "none_s0"):
        rows = read_csv_rows(out / name / "progress.csv")
        assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
        for r in rows:
            for term in TERM_NAMES:
                assert f"env/reward/{term}" in r, term
            assert all(math.isfinite(v) for v in r.values())
            assert r["env/nan_resets"] == 0.0
    cws = read_csv_rows(out / "cws_s0" / "progress.csv")
    none = read_csv_rows(out / "none_s0" / "progress.csv")
    for a, b in zip(cws, none):
        # Same program, different data: the weights decide which contact terms pay.
        assert a["env/reward/cws"] == pytest.approx(10.0 * a["env/contact/cws"], rel=1e-4, abs=1e-6)
        assert b["env/reward/cws"] == 0.0 and b["env/reward/missed"] == 0.0 and b["env/reward/unintended"] == 0.0
        assert a["curriculum/w/cws"] == 10.0 and b["curriculum/w/cws"] == 0.0
    # The plan is data too: the resumed run (3 iterations) re-planned without recompiling.
    assert [r["curriculum/plan_env_steps"] for r in cws] == [2 * 2 * 4, 2 * 2 * 4, 3 * 2 * 4]


def test_checkpoints_are_small_and_resume(trained):
    from safetensors.numpy import load_file

    from wbm.rl.checkpoint import latest_checkpoint, load_policy

    out, first, resumed = trained
    assert first["iterations"] == 2 and not first["resumed"]
    assert resumed["iterations"] == 3 and resumed["resumed"]
    assert resumed["env_steps_per_run"] == 3 * 2 * 4
    for name in ("cws_s0", "none_s0"):
        ckpt = latest_checkpoint(out / name / "checkpoints")
        assert ckpt.name == "iter_00000003"
        tensors = load_file(str(ckpt / "train_state.safetensors"))
        assert not any(k.startswith("envs/") for k in tensors)  # no env states in checkpoints
        assert "opt_state/0/mu/actor/0/w" in tensors or any(k.startswith("opt_state/") for k in tensors)
        header = json.loads((ckpt / "config.json").read_text())
        assert header["metadata"]["contact_reward"] == name.split("_")[0]
        policy = load_policy(ckpt)
        action = np.asarray(policy(np.zeros(policy.obs_size, np.float32)))
        assert action.shape == (56,) and np.all(np.isfinite(action))
    results = json.loads((out / "results.json").read_text())
    assert results["runs"]["cws_s0"]["contact_reward"] == "cws"
    assert (out / "results.md").read_text().count("| cws_s0 |") == 1


# Compile-bound: 2 episodes x 4 MuJoCo C steps, 96 small compiles (the command alone from an empty cache 61.6 ->
# 50.3 CPU s at the least optimization, the same summary; docs/benchmarks.md, "Issue 31, seventh pass").
@pytest.mark.usefixtures("least_optimized_xla")
def test_eval_command_in_mujoco_c_writes_a_rollout(trained, tmp_path):
    from wbm.commands.residual import EvalResidual
    from wbm.residual.config import ResidualEvalConfig
    from wbm.sim.rollout import load_rollout

    out, _, _ = trained
    dest = tmp_path / "eval"
    EvalResidual(checkpoint=out / "cws_s0", eval=ResidualEvalConfig(episodes=2, steps=4, rollout_episodes=1), out=dest).run()
    summary = json.loads((dest / "summary.json").read_text())
    for k in ("completion_ratio", "task_success", "frames_before_failure", "add_auc", "sp_sr", "mp_sr", "jpe_deg", "rpe_cm", "mppe_cm"):
        assert k in summary
    assert summary["episodes"] == 2 and summary["frames"] == 5 and summary["simulator"] == "mujoco_c"
    r = load_rollout(dest / "rollout.npz")
    assert r.robot == "sharpa_bimanual" and r.num_episodes == 1 and r.num_frames == 5
    assert r.ref_object_pos is not None and r.ref_base_pos is not None and r.contact_mask is not None
    assert "add" in r.metrics and "object_pos_err" in r.metrics
    from wbm.demo.format import load_demo

    assert r.metadata["table_height"] == pytest.approx(load_demo(BOX_LIFT).metadata["table_height"])  # `wbm view` draws it
    # From frame 0 the objects start on their reference (no offset beyond --object-noise).
    assert np.abs(r.object_pos[:, 0] - r.ref_object_pos[:, 0]).max() <= 0.01 * np.sqrt(2) + 1e-4


def test_bundle_round_trip(trained, tmp_path):
    import tarfile

    from wbm.residual.train import export_bundle
    from wbm.rl.checkpoint import latest_checkpoint, load_policy

    out, _, _ = trained
    files = export_bundle(out, tmp_path / "bundle", max_part_bytes=4_000_000)  # a 512-256-128 policy is 3.7 MB
    tars = [f for f in files if f.suffix == ".tar"]
    assert len(files) <= 8 and all(f.stat().st_size <= 4_000_000 for f in tars)  # what a GPU machine hands back
    restored = tmp_path / "restored"
    for t in tars:
        with tarfile.open(t) as tar:
            tar.extractall(restored, filter="data")
    for name in ("cws_s0", "none_s0"):
        ckpt = latest_checkpoint(restored / name / "checkpoints")
        assert ckpt is not None and ckpt.name == "iter_00000003"
        assert load_policy(ckpt).obs_size == 551
        assert (restored / name / "progress.csv").read_text() == (out / name / "progress.csv").read_text()


# Compiled as the fixture (the small programs beside the training's): with the eval test at the least optimization
# this test at the default effort took 78.2 s (16.5 s before: it likely found programs the eval had compiled at the
# default effort), at the least optimization 26.7 s at load ~4 (the file 300.4 / 354.0 / 267.2 CPU s; seventh pass).
@pytest.mark.usefixtures("least_optimized_xla")
def test_sigterm_during_training_saves_a_checkpoint_and_the_run_resumes(box_env, tmp_path):
    """A scheduler's SIGTERM (or Ctrl-C) mid-run: the runs stop with a checkpoint of the last iteration, no
    results are written, and the same command continues from there (the compiled programs are the fixture's)."""
    import os
    import signal

    from wbm.rl.checkpoint import latest_checkpoint
    from wbm.terminal import PlainConsole

    class TerminateAfterTheFirstIteration(PlainConsole):
        def print(self, text: str) -> None:
            super().print(text)
            if text.startswith("compiled and ran the first iteration"):  # printed once, after the first
                os.kill(os.getpid(), signal.SIGTERM)

    # After the first iteration, not the second (docs/benchmarks.md, "Issue 31, sixth pass"); the stop, its
    # checkpoint and the resume are the same. The fixture's compiler options: its compiled programs.
    with pytest.raises(KeyboardInterrupt):
        train_variants(
            _run(tmp_path, 50), env=box_env, console=TerminateAfterTheFirstIteration(), compiler_options=FAST_COMPILE
        )
    for name in ("cws_s0", "none_s0"):
        assert latest_checkpoint(tmp_path / name / "checkpoints").name == "iter_00000001"
        assert [int(r["iteration"]) for r in read_csv_rows(tmp_path / name / "progress.csv")] == [1]
    assert not (tmp_path / "results.json").exists()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is the run's alone
    resumed = train_variants(_run(tmp_path, 2), env=box_env, compiler_options=FAST_COMPILE)
    assert resumed["resumed"] and resumed["iterations"] == 2
