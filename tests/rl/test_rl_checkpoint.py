"""Checkpoints: round trip, load_policy, pruning, atomic layout, exact resume, clear errors."""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from safetensors.numpy import load_file, save_file

from wbm.rl.checkpoint import (
    CheckpointError,
    load_checkpoint,
    load_policy,
    load_train_state,
    mean_action,
    omit_policy_tensors_from_state,
    unflatten_tree,
)
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.loop import train_loop
from wbm.rl.toy import PointMass

from xla_effort import least_xla_optimization

CONFIG = PPOConfig(
    num_envs=16,
    num_steps=8,
    num_iterations=4,
    num_epochs=2,
    num_minibatches=2,
    network=NetworkConfig(actor_hidden=(16, 16), critic_hidden=(16, 16)),
)
STEPS = CONFIG.num_envs * CONFIG.num_steps


def shrink_goals(curriculum, info):
    """A curriculum that depends on the iteration and a metric, so resume must restore both paths."""
    return dict(curriculum, goal_scale=curriculum["goal_scale"] * 0.9 + 0.01 * jnp.tanh(info.metrics["env/distance"]))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    env = PointMass()
    key = jax.random.PRNGKey(42)
    full_steps, resumed_steps = [], []
    with least_xla_optimization():  # compile-bound: 4 + 2 + 2 PPO iterations of the point mass (tests/xla_effort.py)
        return _runs(root, env, key, full_steps, resumed_steps)


def _runs(root, env, key, full_steps, resumed_steps):
    full = train_loop(
        CONFIG, env, key, 4, lambda s, m: full_steps.append((s, m)), root / "full", checkpoint_every=1,
        keep_checkpoints=2, curriculum_fn=shrink_goals, metadata={"task": "point_mass", "joints": ["x", "y"]},
    )
    train_loop(CONFIG, env, key, 2, None, root / "split", checkpoint_every=2, curriculum_fn=shrink_goals)
    resumed = train_loop(
        CONFIG, env, key, 4, lambda s, m: resumed_steps.append((s, m)), root / "split", checkpoint_every=2,
        curriculum_fn=shrink_goals,
    )
    return {"root": root, "env": env, "full": full, "resumed": resumed, "full_steps": full_steps, "resumed_steps": resumed_steps}


def test_resume_reproduces_the_uninterrupted_run_bit_for_bit(runs):
    full, resumed = runs["full"], runs["resumed"]
    names = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(full)[0]]
    for name, a, b in zip(names, jax.tree_util.tree_leaves(full), jax.tree_util.tree_leaves(resumed)):
        assert np.array_equal(np.asarray(a), np.asarray(b)), f"TrainState{name} differs after resume"
    assert int(resumed.iteration) == 4
    assert 0.9**4 < float(resumed.curriculum["goal_scale"]) < 0.9**4 + 0.04
    # The envs saw the curriculum of each iteration (1 at first, then shrinking), set between iterations.
    seen = [m["env/goal_scale"] for _, m in runs["full_steps"]]
    np.testing.assert_allclose(seen, [m["curriculum/goal_scale"] for _, m in runs["full_steps"]], rtol=1e-5)
    assert seen[0] == 1.0 and all(a > b for a, b in zip(seen, seen[1:]))
    # The resumed call reported only iterations 3 and 4, with the same metrics as the full run.
    assert [s for s, _ in runs["resumed_steps"]] == [3 * STEPS, 4 * STEPS]
    for (s_full, m_full), (s_res, m_res) in zip(runs["full_steps"][2:], runs["resumed_steps"]):
        assert s_full == s_res
        for k in m_full:
            if not k.startswith("time/"):
                assert m_full[k] == m_res[k], k
    assert all(np.isfinite(v) for _, m in runs["full_steps"] for v in m.values())


def test_checkpoint_round_trip_and_layout(runs):
    root, full = runs["root"] / "full", runs["full"]
    assert sorted(p.name for p in root.iterdir()) == ["iter_00000003", "iter_00000004"]  # pruned to 2, no temp dirs
    ckpt = load_checkpoint(root)  # the run's root resolves to its newest checkpoint
    assert ckpt.iteration == 4 and ckpt.env_steps == 4 * STEPS
    assert ckpt.obs_sizes == {"policy": 4, "critic": 6} and ckpt.action_size == 2
    assert ckpt.config == CONFIG
    assert ckpt.metadata == {"task": "point_mass", "joints": ["x", "y"]}
    for a, b in zip(jax.tree_util.tree_leaves(full.params), jax.tree_util.tree_leaves(ckpt.params)):
        assert np.array_equal(np.asarray(a), b)
    assert float(ckpt.normalizer["policy"].count) == 4 * STEPS
    header = json.loads((root / "iter_00000004" / "config.json").read_text())
    assert header["format"] == "wbm.rl.checkpoint" and header["version"] == 1
    assert header["normalizer"]["critic"]["mean"] == pytest.approx(np.asarray(full.normalizer["critic"].mean).tolist())


def test_load_policy_is_the_deterministic_normalized_mean(runs):
    full = runs["full"]
    policy = load_policy(runs["root"] / "full" / "iter_00000004")
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, 4)) * 3.0
    expected = mean_action(CONFIG, full.params, full.normalizer, obs)
    np.testing.assert_allclose(np.asarray(policy(obs)), np.asarray(expected), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(policy(obs[2])), np.asarray(expected[2]), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(policy({"policy": obs, "critic": jnp.zeros((5, 6))})), np.asarray(expected), rtol=1e-6)
    # Normalization is applied: a policy without it gives a different action.
    unnormalized = mean_action(dataclasses.replace(CONFIG, normalize_obs=False), full.params, full.normalizer, obs)
    assert not np.allclose(np.asarray(unnormalized), np.asarray(expected))
    with pytest.raises(ValueError, match="expected 4"):
        policy(jnp.zeros((5, 6)))


def test_resume_with_another_config_is_refused(runs):
    changed = dataclasses.replace(CONFIG, entropy_coef=0.01)
    with pytest.raises(CheckpointError, match="entropy_coef"):
        train_loop(changed, runs["env"], jax.random.PRNGKey(42), 5, None, runs["root"] / "full")


def test_damaged_checkpoints_give_clear_errors(runs, tmp_path):
    import shutil

    bad = tmp_path / "iter_00000004"
    shutil.copytree(runs["root"] / "full" / "iter_00000004", bad)
    tensors = load_file(str(bad / "policy.safetensors"))
    tensors["params/actor/0/w"] = np.zeros((3, 3), np.float32)
    save_file(tensors, str(bad / "policy.safetensors"))
    with pytest.raises(CheckpointError, match=r"params/actor/0/w.*expected float32\[4, 16\]"):
        load_checkpoint(bad)
    header = json.loads((bad / "config.json").read_text())
    (bad / "config.json").write_text(json.dumps({**header, "version": 99}))
    with pytest.raises(CheckpointError, match="version"):
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match="neither a checkpoint"):
        load_checkpoint(tmp_path / "nothing_here")


def test_a_state_that_leaves_its_policy_tensors_to_the_policy_file_loads_the_same(runs, tmp_path):
    """The committed tracker state omits what its policy file holds bit for bit (`omit_policy_tensors_from_state`):
    the state file shrinks by exactly those tensors and the whole TrainState loads as before."""
    import shutil

    source = runs["root"] / "full" / "iter_00000004"
    kept = shutil.copytree(source, tmp_path / "iter_00000004")
    omitted = omit_policy_tensors_from_state(kept)
    policy, before, after = (load_file(str(d / f)) for d, f in (
        (source, "policy.safetensors"), (source, "train_state.safetensors"), (kept, "train_state.safetensors")))
    assert omitted == sorted(policy) and any(n.startswith("params/critic/") for n in omitted)
    assert sorted(after) == sorted(set(before) - set(policy))
    assert omit_policy_tensors_from_state(kept) == []  # nothing left to omit: a second pass changes nothing
    loaded, reference = load_train_state(kept, runs["full"]), load_train_state(source, runs["full"])
    names = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(reference)[0]]
    for name, a, b in zip(names, jax.tree_util.tree_leaves(reference), jax.tree_util.tree_leaves(loaded)):
        assert np.array_equal(np.asarray(a), np.asarray(b)), f"TrainState{name} differs"
    # A policy file that lost one of them is named in the error, with the tensor.
    tensors = load_file(str(kept / "policy.safetensors"))
    del tensors["params/critic/0/w"]
    save_file(tensors, str(kept / "policy.safetensors"))
    with pytest.raises(CheckpointError, match=r"policy.safetensors: lacks 1 tensor.*state_in_policy.*params/critic/0/w"):
        load_train_state(kept, runs["full"])


@pytest.mark.usefixtures("least_optimized_xla")  # the `runs` programs, compiled as there (tests/xla_effort.py)
def test_checkpoint_seconds_writes_a_checkpoint_once_the_interval_has_passed(tmp_path):
    """A GPU installment checkpoints by the clock: with an interval of 0 s every iteration is saved,
    although `checkpoint_every` alone would save only at the end."""
    env = PointMass()
    train_loop(CONFIG, env, jax.random.PRNGKey(0), 3, None, tmp_path / "clock", checkpoint_every=100,
               keep_checkpoints=0, checkpoint_seconds=0.0)
    train_loop(CONFIG, env, jax.random.PRNGKey(0), 3, None, tmp_path / "count", checkpoint_every=100, keep_checkpoints=0)
    saved = lambda d: sorted(p.name for p in (tmp_path / d).iterdir())  # noqa: E731
    assert saved("clock") == ["iter_00000001", "iter_00000002", "iter_00000003"]
    assert saved("count") == ["iter_00000003"]


def test_a_tensor_older_checkpoints_lack_is_filled_only_where_a_default_is_given():
    leaf = jax.ShapeDtypeStruct
    template = {"curriculum": {"plan": leaf((), jnp.float32), "anchor": leaf((2,), jnp.float32)}}
    tensors = {"curriculum/plan": np.asarray(5.0, np.float32)}  # written before "anchor" existed
    tree = unflatten_tree(template, tensors, "", "old.safetensors", {"curriculum/anchor": 0.0})
    np.testing.assert_array_equal(tree["curriculum"]["anchor"], np.zeros(2, np.float32))
    assert tree["curriculum"]["anchor"].dtype == np.float32 and float(tree["curriculum"]["plan"]) == 5.0
    with pytest.raises(CheckpointError, match="old.safetensors: tensor 'curriculum/anchor' is missing"):
        unflatten_tree(template, tensors, "", "old.safetensors", {"curriculum/other": 0.0})


# One `train_loop` run in a fresh process: argv = (run folder, iterations); the tiny config of this file.
_RUN_IN_A_NEW_PROCESS = """
import sys
import jax
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.loop import train_loop
from wbm.rl.toy import PointMass
config = PPOConfig(num_envs=4, num_steps=4, num_iterations=4, num_epochs=1, num_minibatches=2,
                   network=NetworkConfig(actor_hidden=(8,), critic_hidden=(8,)))
train_loop(config, PointMass(), jax.random.PRNGKey(0), int(sys.argv[2]), None, sys.argv[1], checkpoint_every=1)
"""


@pytest.mark.slow  # two fresh processes: jax import + a tiny PPO compile each (~20 s)
def test_a_resume_in_a_new_process_finds_the_fresh_runs_compiled_iteration(tmp_path):
    """A GPU installment (or a rerun of the same command) resumes in a new process: its iteration must be the
    fresh run's program for the persistent compilation cache, not a second compile of it. Before the states were
    placed alike (`train_loop`), the resumed envs' batch-axis sharding made a second `run_chunk` entry (on the
    G1 FlashSAC tracker, a second ~180 CPU s compile). Two fresh processes, an empty cache of their own, -O0."""
    repo = pathlib.Path(__file__).resolve().parents[2]
    cache = tmp_path / "cache"
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(cache), JAX_DISABLE_MOST_OPTIMIZATIONS="1",
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", PYTHONPATH=str(repo) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for iterations in (1, 2):  # a fresh run of one iteration, then the same command to 2: a resume
        proc = subprocess.run([sys.executable, "-c", _RUN_IN_A_NEW_PROCESS, str(tmp_path / "run"), str(iterations)],
                              env=env, cwd=repo, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["iter_00000001", "iter_00000002"]  # it resumed
    iterations = [p.name for p in cache.iterdir() if p.name.startswith("jit_run_chunk-") and p.name.endswith("-cache")]
    assert len(iterations) == 1, iterations
