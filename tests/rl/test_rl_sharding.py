"""Envs sharded over 2 (forced host) devices give the single-device result; sharded checkpoints resume exactly.

Runs in a subprocess: `--xla_force_host_platform_device_count` must be set before jax is imported.
"""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import pytest

from xla_effort import fast_compile_xla_flags

REPO = pathlib.Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent(
    r"""
    import json, re, sys, tempfile
    import numpy as np
    import jax
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])  # the threshold: the suite's, from the environment
    from wbm.rl.config import NetworkConfig, PPOConfig
    from wbm.rl.loop import train_loop
    from wbm.rl.ppo import init_train_state, make_train, train_iteration
    from wbm.rl.sharding import env_mesh
    from wbm.rl.toy import PointMass

    assert len(jax.devices()) == 2, jax.devices()
    config = PPOConfig(num_envs=16, num_steps=8, num_iterations=3, num_epochs=2, num_minibatches=2,
                       network=NetworkConfig(actor_hidden=(16, 16), critic_hidden=(16, 16)))
    env = PointMass(episode_steps=10)  # episodes end within the 24 steps run
    key = jax.random.PRNGKey(5)
    two, one = env_mesh(jax.devices()), env_mesh(jax.devices()[:1])
    ts0 = jax.jit(lambda k: init_train_state(config, env, k, two))(key)
    hlo = jax.jit(lambda s: train_iteration(config, env, s, two)).lower(ts0).compile().as_text()
    collectives = {op: len(re.findall(r"= [^ ]+ " + op + r"(-start)?\(", hlo)) for op in ("all-gather", "all-reduce", "all-to-all")}
    ts2, m2 = jax.jit(make_train(config, env, mesh=two))(key)
    ts1, m1 = jax.jit(make_train(config, env, mesh=one))(key)
    pos = ts2.envs.state.info.pos_w
    out = {
        "collectives": collectives,
        "pos_devices": len(pos.sharding.device_set),
        "pos_shard_shapes": sorted(list(s.data.shape) for s in pos.addressable_shards),
        "param_devices": len(ts2.params.log_std.sharding.device_set),
        "max_param_diff": max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                              for a, b in zip(jax.tree_util.tree_leaves(ts1.params), jax.tree_util.tree_leaves(ts2.params))),
        "max_param_scale": max(float(np.max(np.abs(np.asarray(a)))) for a in jax.tree_util.tree_leaves(ts1.params)),
        "return_1": np.asarray(m1["episode/return"]).tolist(),
        "return_2": np.asarray(m2["episode/return"]).tolist(),
        "pos_diff": float(np.max(np.abs(np.asarray(ts1.envs.state.info.pos_w) - np.asarray(pos)))),
    }
    with tempfile.TemporaryDirectory() as tmp:
        full = train_loop(config, env, key, 3, mesh=two)
        train_loop(config, env, key, 2, None, tmp, checkpoint_every=1, mesh=two)
        resumed = train_loop(config, env, key, 3, None, tmp, checkpoint_every=1, mesh=two)
        out["resume_exact"] = all(np.array_equal(np.asarray(a), np.asarray(b))
                                  for a, b in zip(jax.tree_util.tree_leaves(full), jax.tree_util.tree_leaves(resumed)))
        out["resumed_pos_devices"] = len(resumed.envs.state.info.pos_w.sharding.device_set)
    print("RESULT " + json.dumps(out))
    """
)


@pytest.mark.slow  # a fresh process: jax import + 5 compiles (cached after the first run)
def test_two_device_sharding_matches_one_device():
    env = dict(os.environ)
    env.update(
        XLA_FLAGS=fast_compile_xla_flags("--xla_force_host_platform_device_count=2"),
        JAX_PLATFORMS="cpu",
        PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""),
    )
    cache = pathlib.Path(os.environ.get("JAX_COMPILATION_CACHE_DIR", REPO / ".cache" / "jax"))  # the suite's (tests/conftest.py)
    cache.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(cache)], env=env, cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    line = next(l for l in proc.stdout.splitlines() if l.startswith("RESULT "))
    out = json.loads(line[len("RESULT "):])
    # The envs really are split (8 per device) and the parameters replicated on both.
    assert out["pos_devices"] == 2 and out["pos_shard_shapes"] == [[8, 2], [8, 2]]
    assert out["param_devices"] == 2
    # Only reductions cross devices: the minibatch shuffle and the normalizer update gather nothing.
    assert out["collectives"]["all-reduce"] >= 1 and out["collectives"]["all-gather"] == 0, out["collectives"]
    assert out["collectives"]["all-to-all"] == 0, out["collectives"]
    # Same function, float reductions in another order.
    assert out["max_param_diff"] < 1e-5 * max(1.0, out["max_param_scale"]), out
    assert out["pos_diff"] < 1e-5, out
    assert min(out["return_1"][1:]) != 0.0  # episodes finished, so the returns compare something
    for a, b in zip(out["return_1"], out["return_2"]):
        assert abs(a - b) < 1e-4 * max(1.0, abs(a)), out
    assert out["resume_exact"] and out["resumed_pos_devices"] == 2
