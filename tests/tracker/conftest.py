"""Tracker fixtures: a two-clip reference table, the task built on it, and one tiny training run.

The training run (`trained`) is the only MJX compile of the tracker tests: a
2-iteration `wbm train tracker` run on 2 envs; the checkpoint it writes feeds
the policy, export, MJX-vs-MuJoCo-C and evaluation tests.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from tracker_helpers import CLIPS, MOTIONS
from xla_effort import fast_compile_xla_flags
from wbm.motion.format import load_motion
from wbm.motion.loaders import is_held_out
from wbm.rl.config import NetworkConfig
from wbm.tracker.config import (
    TRACKED_BODIES,
    TrackerConfig,
    TrainOptions,
    eval_env_config,
    tracker_env_config,
    tracker_ppo_config,
)
from wbm.tracker.reference import build_reference_table

HELD_OUT_FRACTION = 0.5
ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def table():
    clips = [load_motion(MOTIONS / f"{n}.npz") for n in CLIPS]
    return build_reference_table(CLIPS, clips, 50.0, TRACKED_BODIES)


@pytest.fixture(scope="session")
def eval_env(table):
    from wbm.tracker.task import TrackingEnv

    return TrackingEnv(table, eval_env_config(tracker_env_config()))


@pytest.fixture(scope="session")
def train_env(table):
    from wbm.tracker.task import TrackingEnv

    return TrackingEnv(table, tracker_env_config())


def _names(held_out: bool, count: int) -> list[str]:
    out, i = [], 0
    while len(out) < count:
        name = f"clip_{i:03d}"
        if is_held_out(name, HELD_OUT_FRACTION) == held_out:
            out.append(name)
        i += 1
    return out


EPISODE_STEPS = 3


def tiny_config() -> TrackerConfig:
    """2 envs x 3 steps x 2 iterations; 3-step episodes, so the run ends on fresh resets in every env
    (the MJX-vs-MuJoCo-C observation test reads them). No floor lift: one MJX kinematics less to compile."""
    ppo = dataclasses.replace(
        tracker_ppo_config(),
        num_envs=2,
        num_steps=EPISODE_STEPS,
        num_epochs=1,
        num_minibatches=EPISODE_STEPS,
        network=NetworkConfig(actor_hidden=(32, 32), critic_hidden=(32, 32)),
    )
    base = tracker_env_config()
    env = dataclasses.replace(
        base,
        held_out_fraction=HELD_OUT_FRACTION,
        episode_seconds=EPISODE_STEPS * base.ctrl_dt,
        reset=dataclasses.replace(base.reset, lift_to_floor=False),
    )
    return TrackerConfig(env=env, ppo=ppo, train=dataclasses.replace(TrainOptions(), iterations=2, checkpoint_every=1))


@pytest.fixture(scope="session")
def motions_dir(tmp_path_factory):
    """Two training clips (the squat-reach and the torso turn) and one held-out torso turn."""
    root = tmp_path_factory.mktemp("motions")
    (a, b), (held,) = _names(False, 2), _names(True, 1)
    shutil.copy(MOTIONS / "0003_squat_reach.npz", root / f"{a}.npz")
    shutil.copy(MOTIONS / "0004_torso_turn.npz", root / f"{b}.npz")
    shutil.copy(MOTIONS / "0095_torso_turn.npz", root / f"{held}.npz")
    return root


def tiny_cli_args() -> list[str]:
    """`tiny_config()` as `wbm train tracker` options (the run also keeps its env state, which the tests read)."""
    return [
        "--ppo.num-envs", "2", "--ppo.num-steps", str(EPISODE_STEPS), "--ppo.num-epochs", "1",
        "--ppo.num-minibatches", str(EPISODE_STEPS), "--ppo.network.actor-hidden", "32", "32",
        "--ppo.network.critic-hidden", "32", "32", "--env.held-out-fraction", str(HELD_OUT_FRACTION),
        "--env.episode-seconds", str(EPISODE_STEPS * 0.02), "--env.reset.no-lift-to-floor",
        "--train.iterations", "2", "--train.checkpoint-every", "1", "--train.save-env-state",
    ]


@pytest.fixture(scope="session")
def trained(motions_dir, tmp_path_factory):
    """(run dir, final TrainState, printed lines) of a 2-iteration `wbm train tracker` run.

    The run is a subprocess with XLA's backend optimization off: it halves the minutes the
    MJX step takes to compile on a CPU, and 12 env steps do not need fast code. Also without
    XLA's fusion emitters (tests/xla_effort.py): this command from an empty cache 199.9 ->
    146.5 CPU s, the same printed returns and errors (docs/benchmarks.md, "Issue 31, seventh pass").
    """
    import jax

    from wbm.motion.loaders import load_motion_library
    from wbm.rl.checkpoint import latest_checkpoint, load_train_state
    from wbm.rl.ppo import init_train_state
    from wbm.rl.sharding import env_mesh
    from wbm.tracker.reference import table_from_library
    from wbm.tracker.task import TrackingEnv

    run = tmp_path_factory.mktemp("tracker_run")
    env_vars = dict(os.environ, PYTHONPATH=str(ROOT))
    env_vars["XLA_FLAGS"] = fast_compile_xla_flags(env_vars.get("XLA_FLAGS"))
    cmd = [sys.executable, "-m", "wbm.cli", "train", "tracker", "--motions", str(motions_dir), "--out", str(run), "--no-progress-bar"]
    proc = subprocess.run(cmd + tiny_cli_args(), cwd=ROOT, env=env_vars, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    cfg = tiny_config()
    lib = load_motion_library(motions_dir, fps=cfg.env.fps, held_out_fraction=cfg.env.held_out_fraction).train()
    env = TrackingEnv(table_from_library(lib, cfg.env.fps, cfg.env.tracked_bodies), cfg.env)
    key = jax.random.PRNGKey(cfg.train.seed)
    template = jax.eval_shape(lambda k: init_train_state(cfg.ppo, env, k, env_mesh()), key)
    ts = load_train_state(latest_checkpoint(run / "checkpoints"), template)
    return run, ts, proc.stdout.splitlines()
