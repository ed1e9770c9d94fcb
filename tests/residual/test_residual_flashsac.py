"""The real task in MJX on the CPU with FlashSAC: a few iterations of one variant, then a resume.

2 envs x 4 collection steps per iteration with a warm-up of 9 transitions: the
first iteration only collects, the second updates. The resume (a third
iteration) starts from the checkpoint without the replay buffer and refills it
(8 transitions: no update).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from wbm.residual.config import TERM_NAMES, sharpa_residual_config
from wbm.residual.learners import residual_flashsac_config
from wbm.residual.train import RunConfig, read_csv_rows, train_variants, variant_grid
from wbm.rl.flashsac_config import FlashSACNetworkConfig

from residual_data import BOX_LIFT
from xla_effort import FAST_COMPILE, least_xla_optimization


def _run(out, iterations: int) -> RunConfig:
    return RunConfig(
        task=sharpa_residual_config(str(BOX_LIFT)),
        learner=residual_flashsac_config(
            2, num_steps=4, updates_per_collection=2, batch_size=8, buffer_capacity=2 * 32, learning_starts=9,
            precision="fp32", network=FlashSACNetworkConfig(actor_width=16, critic_width=16, num_atoms=21),
        ),
        variants=variant_grid(["cws"], [0]),
        out=str(out),
        max_iterations=iterations,
        final_eval=False,
        checkpoint_minutes=1e9,
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory, box_env):
    out = tmp_path_factory.mktemp("residual_flashsac")
    # Compile-bound: 2 + 1 iterations of 2 envs; the init and the iteration also without the fusion emitters
    # (tests/xla_effort.py; this file, with the cheaper progress plot, 273.7 -> 208.6 CPU s from an empty cache).
    with least_xla_optimization():
        first = train_variants(_run(out, 2), env=box_env, compiler_options=FAST_COMPILE)
        resumed = train_variants(_run(out, 3), env=box_env, compiler_options=FAST_COMPILE)
    return out, first, resumed


@pytest.mark.slow  # the Sharpa MJX step compiles for minutes on a 2-core CPU
def test_flashsac_residual_trains_logs_and_resumes(trained):
    from safetensors.numpy import load_file

    from wbm.rl.checkpoint import latest_checkpoint, load_policy

    out, first, resumed = trained
    assert first["algo"] == "flashsac" and first["iterations"] == 2 and resumed["resumed"]
    rows = read_csv_rows(out / "cws_s0" / "progress.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    for r in rows:
        for term in TERM_NAMES:
            # the raw terms the replay stores, times the curriculum weights, are the logged weighted terms
            assert r[f"env/reward/{term}"] == pytest.approx(r[f"curriculum/w/{term}"] * r[f"env/term/{term}"], rel=1e-4, abs=1e-6)
    assert [r["sac/learning"] for r in rows] == [0.0, 1.0, 0.0]
    assert math.isfinite(rows[1]["loss/critic"]) and math.isfinite(rows[1]["sac/alpha"])
    assert [r["replay/size"] for r in rows] == [8.0, 16.0, 8.0]  # the resume refilled an empty buffer
    ckpt = latest_checkpoint(out / "cws_s0" / "checkpoints")
    tensors = load_file(str(ckpt / "train_state.safetensors"))
    assert not any(k.startswith(("envs/", "buffer/")) for k in tensors)
    assert any(k.startswith("target_critic/") for k in tensors) and "log_alpha" in tensors
    header = json.loads((ckpt / "config.json").read_text())
    assert header["algo"] == "flashsac" and header["metadata"]["algo"] == "flashsac"
    policy = load_policy(ckpt)
    action = np.asarray(policy(np.zeros(policy.obs_size, np.float32)))
    assert action.shape == (56,) and np.all(np.abs(action) <= 1.0)


def test_the_command_line_takes_the_robots_recipe_where_an_option_is_unset():
    """`wbm train residual` parses `--flashsac.*` into the library's `FlashSACConfig`, starting from the recipe
    of the robot `--robot` names: unset options keep the recipe, set ones win (also a value that is the other
    robot's recipe, which comparing with one default could not tell from unset)."""
    from wbm import cli
    from wbm.residual.learners import flashsac_recipe

    _, sharpa = cli.parse(["train", "residual"])
    _, g1 = cli.parse(["train", "residual", "--robot", "g1_dex3"])
    s, g = sharpa.flashsac, g1.flashsac
    assert (g.updates_per_collection, g.n_step, g.network.init_std, g.target_sigma, g.action_scale) == (4, 7, 0.05, 0.07, 10.0)
    assert (s.updates_per_collection, s.n_step, s.network.init_std, s.target_sigma, s.action_scale) == (8, 3, 0.1, 0.1, 1.0)
    assert (g.replay_obs_dtype, g.buffer_capacity, s.replay_obs_dtype, s.buffer_capacity) == ("auto", 10_000_000, "float32", 4_194_304)
    # the release's std bounds and residual mean multipliers: Sharpa std <= 0.15, mean at 0.1 x lr; G1 <= e^-0.3, 1
    assert (math.exp(s.network.log_std_max), s.residual_mean_lr_scale) == (pytest.approx(0.15), 0.1)
    assert (g.network.log_std_min, g.network.log_std_max, g.residual_mean_lr_scale) == (-12.3, -0.30, 1.0)
    assert s.num_envs == g.num_envs == 2048 and s.reset_pool and g.reset_pool and sharpa.replay_to_device
    assert (s, g) == (flashsac_recipe("sharpa"), flashsac_recipe("g1_dex3"))
    _, given = cli.parse(["train", "residual", "--robot=g1_dex3", "--flashsac.n-step", "3", "--flashsac.num-envs", "8",
                          "--flashsac.network.log-std-max", "-0.5", "--flashsac.replay-obs-dtype", "float16"])
    f = given.flashsac
    assert (f.n_step, f.num_envs, f.network.log_std_max, f.replay_obs_dtype) == (3, 8, -0.5, "float16")
    assert (f.updates_per_collection, f.network.init_std, f.action_scale) == (4, 0.05, 10.0)  # the rest: G1's
    _, ppo = cli.parse(["train", "residual", "--algo", "ppo", "--ppo.num-envs", "4", "--ppo.network.actor-hidden", "32"])
    assert (ppo.ppo.num_envs, ppo.ppo.network.actor_hidden, ppo.ppo.network.init_std, ppo.ppo.reset_pool) == (4, (32,), 0.1, True)
