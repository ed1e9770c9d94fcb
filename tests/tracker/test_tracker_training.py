"""A tiny PPO run of the tracker (the shared MJX compile), its checkpoints, `TrackerPolicy`, MJX vs MuJoCo C;
a tiny FlashSAC run (one more compile) that resumes and logs PPO's columns."""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from safetensors.numpy import load_file

from tracker_helpers import c_view, info_at
from xla_effort import fast_compile_xla_flags
from wbm.rl.checkpoint import checkpoint_dirs, mean_action
from wbm.tracker.policy import TrackerPolicy
from wbm.tracker.config import TrainOptions
from wbm.rl.progress import read_csv_rows
from wbm.tracker.train import CHECKPOINTS, export_tracker

# Every test here reads the `trained` fixture: one `wbm train tracker` subprocess that compiles the
# MJX task (~2 min of XLA compile on 2 CPU cores, ~3.5 min wall when the machine is shared).
pytestmark = pytest.mark.slow


def test_a_few_ppo_iterations_run_without_nan_and_log_throughput(trained):
    run, ts, lines = trained
    rows = read_csv_rows(run / "progress.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    for r in rows:
        bad = [k for k, v in r.items() if not math.isfinite(v)]
        assert not bad, f"non-finite metrics {bad}"
        assert r["env/nan_resets"] == 0.0
        for k in ("env/mpjpe_local_mm", "env/reward/body_pos", "curriculum/sampling_entropy", "loss/value"):
            assert k in r, k
    assert any("env steps/s" in line for line in lines)  # throughput is printed from the first iterations
    obs = ts.envs.state.obs
    assert obs["policy"].shape == (2, 245) and obs["critic"].shape == (2, 451)
    assert bool(jnp.all(jnp.isfinite(obs["policy"]))) and bool(jnp.all(jnp.isfinite(ts.envs.state.data.qpos)))
    # Reset and step ran batched: both envs advanced through their clips.
    frames = np.asarray(ts.envs.state.info.task.frame)
    assert frames.shape == (2,)


def test_checkpoints_carry_the_tracker_contract(trained):
    run, _, _ = trained
    ckpts = checkpoint_dirs(run / CHECKPOINTS)
    assert [it for it, _ in ckpts] == [1, 2]
    header = json.loads((ckpts[-1][1] / "config.json").read_text())
    assert header["metadata"]["tracker"]["future_steps"] == [1, 2, 5, 10]
    assert header["metadata"]["env_config"]["episode_seconds"] == 0.06
    # This run kept its env state for the tests (--train.save-env-state); training leaves it out.
    assert header["env_state"] is True and TrainOptions().save_env_state is False
    assert any(k.startswith("envs/") for k in load_file(str(ckpts[-1][1] / "train_state.safetensors")))


def test_tracker_policy_round_trip_and_export(trained, tmp_path):
    run, ts, _ = trained
    policy = TrackerPolicy.load(run / CHECKPOINTS)
    obs = ts.envs.state.obs["policy"]
    expected = mean_action(policy.checkpoint.config, ts.params, ts.normalizer, obs)
    np.testing.assert_allclose(np.asarray(policy.action(obs)), np.asarray(expected), atol=1e-6)
    assert policy.obs_size == 245 and policy.future_steps == (1, 2, 5, 10)
    jitted = jax.jit(policy.policy)(obs[0])
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(policy.policy(obs[0])), atol=1e-6)

    ship = export_tracker(run, tmp_path / "ship")
    files = sorted(p.name for p in ship.iterdir())
    assert "train_state.safetensors" not in files and {"config.json", "policy.safetensors"} <= set(files)
    assert sum(p.stat().st_size for p in ship.iterdir() if p.suffix != ".png") < 1_000_000
    shipped = TrackerPolicy.load(ship)
    np.testing.assert_array_equal(np.asarray(shipped.action(obs)), np.asarray(policy.action(obs)))
    assert "curriculum" not in json.loads((ship / "config.json").read_text())


def test_build_obs_matches_the_task_and_policy_targets_match_its_control(trained, eval_env):
    run, _, _ = trained
    env, policy = eval_env, TrackerPolicy.load(run / CHECKPOINTS)
    clip, frame = 1, 30
    rng = np.random.default_rng(1)
    q, v = env.reference_qpos(clip)[frame], env.reference_qvel(clip)[frame]
    q = q.copy()
    q[env.body_qadr] += rng.uniform(-0.05, 0.05, 29)
    last = rng.normal(size=29).astype(np.float32)
    view = c_view(env, q, v)
    info = info_at(env, clip, frame, last_action=last)
    obs = np.asarray(env.observe(view, info, None)["policy"])

    sl = env.table.clip_slice(clip)
    a = env.anchor_index
    window = policy.reference_window(
        env.table.frames["joint_pos"][sl], env.table.frames["body_pos_w"][sl, a], env.table.frames["body_quat_w"][sl, a], frame
    )
    built = policy.build_obs(
        view.qpos[3:7], view.qvel[3:6], view.qpos[env.body_qadr], view.qvel[env.body_dadr], last,
        view.xpos[env.tracked_ids[a]], view.xquat[env.tracked_ids[a]], *window,
    )
    np.testing.assert_allclose(np.asarray(built), obs, atol=1e-6)

    raw = policy.action(obs)
    ctrl, stepped = env.control(info, raw, None, jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(ctrl)[env.body_act], np.asarray(policy.policy(obs)), atol=1e-5)
    assert int(stepped.task.frame) == int(info.task.frame) + 1


def test_mjx_and_mujoco_c_observe_the_same_state(trained):
    """The task's observation of the fresh MJX resets the run ended on vs MuJoCo C at the same qpos/qvel."""
    from wbm.tracker.config import env_config_from_dict
    from wbm.tracker.reference import table_from_library
    from wbm.motion.loaders import load_motion_library
    from wbm.tracker.task import TrackingEnv

    run, ts, _ = trained
    meta = TrackerPolicy.load(run / CHECKPOINTS).checkpoint.metadata
    cfg = env_config_from_dict(meta["env_config"])
    library = load_motion_library(json.loads((run / "run.json").read_text())["motions"], fps=cfg.fps, held_out_fraction=cfg.held_out_fraction)
    env = TrackingEnv(table_from_library(library.train(), cfg.fps, cfg.tracked_bodies), cfg)
    state = jax.device_get(ts.envs.state)
    fresh = np.nonzero(np.asarray(state.info.step) == 0)[0]
    assert fresh.size >= 1  # 3-step episodes and 2 x 3 steps: the last step reset the envs
    for i in fresh:
        info = jax.tree_util.tree_map(lambda x: x[i], state.info)
        view = c_view(env, state.data.qpos[i], state.data.qvel[i])
        obs = jax.device_get(env.observe(view, info, None))
        # The critic group holds the clean policy observation (the policy group has observation noise).
        np.testing.assert_allclose(obs["critic"], state.obs["critic"][i], atol=2e-4)
        np.testing.assert_allclose(obs["policy"], state.obs["policy"][i], atol=2e-4)  # same noise key in both


ROOT = pathlib.Path(__file__).resolve().parents[2]
EPISODE_STEPS, HELD_OUT_FRACTION = 3, 0.5  # as conftest.py's tiny run


def _flashsac_cli_args(iterations: int) -> list[str]:
    """A 2-env FlashSAC tracker run: 3 steps per iteration, learning from the 4th step (8 >= 7 transitions, 4 >= n
    steps per env: n-step 3, not the G1 recipe's 7), i.e. the second iteration."""
    return [
        "--algo", "flashsac", "--flashsac.num-envs", "2", "--flashsac.num-steps", str(EPISODE_STEPS),
        "--flashsac.updates-per-collection", "1", "--flashsac.batch-size", "4", "--flashsac.buffer-capacity", "64",
        "--flashsac.learning-starts", "7", "--flashsac.n-step", "3", "--flashsac.precision", "fp32",
        "--flashsac.network.actor-width", "16", "--flashsac.network.critic-width", "16",
        "--flashsac.network.num-atoms", "11", "--env.held-out-fraction", str(HELD_OUT_FRACTION),
        "--env.episode-seconds", str(EPISODE_STEPS * 0.02), "--env.reset.no-lift-to-floor",
        "--train.iterations", str(iterations), "--train.checkpoint-every", "1",
    ]


def test_flashsac_tracker_trains_resumes_and_writes_the_ppo_columns(trained, motions_dir, tmp_path):
    """`wbm train tracker --algo flashsac` end to end (one more MJX compile): 2 iterations, then a rerun of the
    same command with 3 resumes from iteration 2 with an empty buffer; its CSV has every column PPO's has."""
    ppo_run, _, _ = trained
    run = tmp_path / "sac"
    env_vars = dict(os.environ, PYTHONPATH=str(ROOT))
    # -O0 without XLA's fusion emitters, as the `trained` fixture: the first command from an empty cache 243.1 ->
    # 152.3 CPU s, the same printed returns (docs/benchmarks.md, "Issue 31, seventh pass").
    env_vars["XLA_FLAGS"] = fast_compile_xla_flags(env_vars.get("XLA_FLAGS"))
    cmd = [sys.executable, "-m", "wbm.cli", "train", "tracker", "--motions", str(motions_dir), "--out", str(run), "--no-progress-bar"]
    for iterations in (2, 3):
        proc = subprocess.run(cmd + _flashsac_cli_args(iterations), cwd=ROOT, env=env_vars, capture_output=True, text=True, timeout=1200)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert ", flashsac, 2 envs x 3 steps" in proc.stdout
    rows = read_csv_rows(run / "progress.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert [r["replay/size"] for r in rows] == [6.0, 12.0, 6.0]  # the resumed run refills its buffer
    assert [r["sac/learning"] for r in rows] == [0.0, 1.0, 0.0]
    assert math.isnan(rows[0]["loss/critic"]) and math.isfinite(rows[1]["loss/critic"])
    for r in rows:
        assert r["env/nan_resets"] == 0.0
        for k in ("sac/alpha", "policy/entropy", "value/q_mean", "time/updates_per_s"):
            assert k in r, k
    ppo_columns = set(read_csv_rows(ppo_run / "progress.csv")[0])
    shared = {k for k in ppo_columns if k.startswith(("episode/", "env/", "reward/", "curriculum/", "time/env"))}
    assert shared and shared <= set(rows[0]), sorted(shared - set(rows[0]))
    assert [it for it, _ in checkpoint_dirs(run / CHECKPOINTS)][-1] == 3
    header = json.loads((checkpoint_dirs(run / CHECKPOINTS)[-1][1] / "config.json").read_text())
    assert header["algo"] == "flashsac"
