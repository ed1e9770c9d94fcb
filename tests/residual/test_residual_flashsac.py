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
from wbm.residual.train import RunConfig, read_csv_rows, residual_flashsac_config, train_variants, variant_grid
from wbm.rl.flashsac_config import FlashSACNetworkConfig

from residual_data import BOX_LIFT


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
    first = train_variants(_run(out, 2), env=box_env)
    resumed = train_variants(_run(out, 3), env=box_env)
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


def test_flashsac_options_take_the_robots_recipe_where_unset():
    from wbm.commands.residual import RECIPE_OPTIONS, FlashSacOptions

    g1 = FlashSacOptions().for_robot("g1_dex3")
    assert (g1.updates_per_collection, g1.n_step, g1.init_std, g1.target_sigma) == (4, 7, 0.05, 0.07)
    assert g1.replay_obs_dtype == "auto" and g1.capacity_for_robot("g1_dex3") == (10_000_000, True)  # a cap: auto
    sharpa = FlashSacOptions().for_robot("sharpa")
    assert (sharpa.updates_per_collection, sharpa.n_step, sharpa.init_std, sharpa.target_sigma) == (8, 3, 0.1, 0.1)
    assert sharpa.replay_obs_dtype == "float32" and sharpa.capacity_for_robot("sharpa") == (4_194_304, True)
    # the release's std bounds and residual mean multipliers: Sharpa std <= 0.15, mean at 0.1 x lr; G1 <= e^-0.3, 1
    assert (sharpa.max_std, sharpa.residual_mean_lr_scale) == (pytest.approx(0.15), 0.1)
    assert (g1.max_std, g1.residual_mean_lr_scale) == (pytest.approx(math.exp(-0.30)), 1.0)
    # and the run's learner gets them: `wbm train residual` builds it with `learner_config`
    sharpa_learner, sized = FlashSacOptions().learner_config("sharpa", 2048)
    assert sized and sharpa_learner.residual_mean_lr_scale == 0.1 and sharpa_learner.num_envs == 2048
    assert math.exp(sharpa_learner.network.log_std_max) == pytest.approx(0.15) and sharpa_learner.network.init_std == 0.1
    g1_learner, _ = FlashSacOptions(max_std=0.5, residual_mean_lr_scale=0.3).learner_config("g1_dex3", 8)
    assert g1_learner.network.log_std_min == -12.3 and math.exp(g1_learner.network.log_std_max) == pytest.approx(0.5)
    assert g1_learner.residual_mean_lr_scale == 0.3 and g1_learner.action_scale == 10.0
    assert FlashSacOptions(buffer_capacity=2000).capacity_for_robot("sharpa") == (2000, False)  # exactly that
    given = FlashSacOptions(n_step=5, replay_obs_dtype="float16").for_robot("g1_dex3")
    assert (given.n_step, given.replay_obs_dtype, given.updates_per_collection) == (5, "float16", 4)
    # the recipe fills every robot-dependent option, and only those are unset by default
    assert all(getattr(FlashSacOptions(), k) is None for k in RECIPE_OPTIONS)
    assert not [f for f in dataclasses.fields(FlashSacOptions) if getattr(FlashSacOptions(), f.name) is None and f.name not in RECIPE_OPTIONS]
    for robot in ("sharpa", "g1_dex3"):
        assert all(getattr(FlashSacOptions().for_robot(robot), k) is not None for k in RECIPE_OPTIONS)
