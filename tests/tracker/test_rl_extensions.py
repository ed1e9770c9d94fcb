"""The `wbm.rl` additions the tracker needs, on the toy point mass (seconds, no MJX).

* `CurriculumInfo.rollout_metrics`: the curriculum function sees every (step, env) metric;
* array-valued curriculum entries work and are not logged as metrics;
* `checkpoint_env_state=False`: small checkpoints without the env batch, resumed with fresh resets;
* `should_stop`: the loop stops early with a checkpoint, and a later call continues;
* lazy `wbm.rl` exports: `wbm.rl.config` is importable without jax.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from safetensors.numpy import load_file

from wbm.rl.checkpoint import STATE_FILE, checkpoint_dirs
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.loop import train_loop
from wbm.rl.batch import init_env_batch
from wbm.rl.toy import PointMass

CONFIG = PPOConfig(
    num_envs=8,
    num_steps=6,
    num_iterations=4,
    num_epochs=1,
    num_minibatches=2,
    network=NetworkConfig(actor_hidden=(8,), critic_hidden=(8,)),
)
EDGES = (0.5, 1.0, 2.0)  # distance histogram bins: [0, .5), [.5, 1), [1, 2), [2, inf)


@dataclasses.dataclass(frozen=True)
class HistogramPointMass(PointMass):
    """The point mass with array entries in its curriculum (like the tracker's sampling tables)."""

    def default_curriculum(self):
        return {
            "goal_scale": jnp.asarray(1.0, jnp.float32),
            "hist": jnp.zeros((len(EDGES) + 1,), jnp.float32),
            "rollout_sum": jnp.asarray(0.0, jnp.float32),
            "mean_times_count": jnp.asarray(0.0, jnp.float32),
        }


def histogram_update(curriculum, info):
    d = info.rollout_metrics["distance"]  # (T, N): every step of every env
    index = jnp.searchsorted(jnp.asarray(EDGES), d.reshape(-1), side="right")
    out = dict(curriculum)
    out["hist"] = curriculum["hist"] + jnp.zeros(len(EDGES) + 1).at[index].add(1.0)
    out["rollout_sum"] = jnp.sum(d)
    out["mean_times_count"] = info.metrics["env/distance"] * d.size
    return out


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a few toy PPO iterations (tests/xla_effort.py)
def test_curriculum_sees_rollout_metrics_and_array_entries_are_not_logged(tmp_path):
    rows = []
    ts = train_loop(
        CONFIG, HistogramPointMass(), jax.random.PRNGKey(0), 3, lambda s, m: rows.append(m), checkpoint_every=100,
        curriculum_fn=histogram_update,
    )
    cur = jax.device_get(ts.curriculum)
    # The histogram counted every (step, env) of the 3 rollouts exactly once.
    assert float(np.sum(cur["hist"])) == 3 * CONFIG.num_steps * CONFIG.num_envs
    # rollout_metrics is the un-averaged array behind the logged mean.
    np.testing.assert_allclose(float(cur["rollout_sum"]), float(cur["mean_times_count"]), rtol=1e-5)
    assert float(cur["rollout_sum"]) > 0.0
    assert all("curriculum/goal_scale" in r and "curriculum/rollout_sum" in r for r in rows)
    assert not any(k.startswith("curriculum/hist") for r in rows for k in r)


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a few toy PPO iterations (tests/xla_effort.py)
def test_checkpoints_without_env_state_resume_from_fresh_resets(tmp_path):
    env = HistogramPointMass()
    key = jax.random.PRNGKey(3)
    root = tmp_path / "run"
    first = train_loop(
        CONFIG, env, key, 2, None, root, checkpoint_every=2, curriculum_fn=histogram_update, checkpoint_env_state=False
    )
    (it, path), = checkpoint_dirs(root)
    assert it == 2
    header = json.loads((path / "config.json").read_text())
    assert header["env_state"] is False
    names = load_file(str(path / STATE_FILE)).keys()
    assert not any(n.startswith("envs/") for n in names)
    assert any(n.startswith("params/") for n in names) and any(n.startswith("opt_state/") for n in names)

    # Nothing left to train: the call returns the resumed state, with fresh envs keyed by the checkpoint.
    loaded = train_loop(CONFIG, env, key, 2, None, root, curriculum_fn=histogram_update, checkpoint_env_state=False)
    expected = init_env_batch(CONFIG, env, jax.random.fold_in(first.key, first.iteration))
    np.testing.assert_array_equal(np.asarray(loaded.envs.state.info.pos_w), np.asarray(expected.state.info.pos_w))
    assert not np.allclose(np.asarray(loaded.envs.state.info.pos_w), np.asarray(first.envs.state.info.pos_w))
    for a, b in zip(jax.tree_util.tree_leaves(loaded.params), jax.tree_util.tree_leaves(first.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(np.asarray(loaded.envs.episode_length).max()) == 0

    resumed = train_loop(
        CONFIG, env, key, 4, None, root, checkpoint_every=2, curriculum_fn=histogram_update, checkpoint_env_state=False
    )
    assert int(resumed.iteration) == 4
    # The loop state came back: the histogram keeps counting from iteration 2.
    assert float(np.sum(resumed.curriculum["hist"])) == 4 * CONFIG.num_steps * CONFIG.num_envs


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a few toy PPO iterations (tests/xla_effort.py)
def test_should_stop_ends_the_loop_with_a_checkpoint_and_resume_continues(tmp_path):
    env = HistogramPointMass()  # the same programs as the tests above: their compiles are reused
    root = tmp_path / "run"
    calls = []

    def stop():
        calls.append(1)
        return len(calls) >= 2  # stop after the second chunk

    kw = dict(checkpoint_every=100, curriculum_fn=histogram_update)
    ts = train_loop(CONFIG, env, jax.random.PRNGKey(1), 4, None, root, should_stop=stop, **kw)
    assert int(ts.iteration) == 2
    assert [it for it, _ in checkpoint_dirs(root)] == [2]
    ts = train_loop(CONFIG, env, jax.random.PRNGKey(1), 4, None, root, **kw)
    assert int(ts.iteration) == 4


def test_rl_config_imports_without_jax():
    code = "import sys, wbm.rl.config, wbm.commands.tracker; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=str(_root()))
    assert out.stdout.strip() == "False", out.stderr


def _root():
    import pathlib

    return pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.usefixtures("least_optimized_xla")  # compile-bound: a few toy PPO iterations (tests/xla_effort.py)
def test_a_reset_pool_restarts_every_episode_of_a_rollout_from_its_envs_pool_state():
    from wbm.rl.ppo import init_train_state, rollout

    env = PointMass(episode_steps=2)  # 6 steps per rollout: episodes start at t = 0 (init), 2 and 4
    for pooled in (True, False):
        config = dataclasses.replace(CONFIG, reset_pool=pooled)
        ts = init_train_state(config, env, jax.random.PRNGKey(5))
        _, tr = jax.jit(lambda t: rollout(config, env, t.params, t.normalizer, t.envs, t.key))(ts)
        start = np.asarray(tr.obs["policy"])[[0, 2, 4]]  # (3, N, D) first observation of each episode
        assert np.asarray(tr.truncated)[[1, 3, 5]].all()
        assert not np.allclose(start[0], start[1])  # the first reset is the init's, not the pool's
        if pooled:
            np.testing.assert_array_equal(start[1], start[2])  # both later episodes: the same pool state
        else:
            assert not np.allclose(start[1], start[2])  # a fresh reset every time
    ts = train_loop(dataclasses.replace(CONFIG, reset_pool=True), env, jax.random.PRNGKey(6), 2)
    assert int(ts.iteration) == 2 and all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(ts.params))
