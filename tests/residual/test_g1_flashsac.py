"""`wbm train residual --robot g1_dex3 --algo flashsac` on the CPU: 2 envs, 2 iterations, then a resume.

The G1 + Dex3 residual task with the release's learner (tests/residual/test_g1_chain.py runs the whole
chain with PPO): the replay stores the raw per-term rewards and re-weights them at sampling time, so
every logged weighted term is its curriculum weight times its raw term; the first iteration only
collects (warm-up of 9 transitions, 8 per iteration), the second updates, and the resumed third
refills an empty buffer. The checkpoint records its tracker's weights, and an evaluation on another tracker
is refused.
"""

from __future__ import annotations

import dataclasses

import json
import math
import pathlib
import shutil

import pytest

from residual_data import BOX_LIFT


@pytest.mark.slow  # the G1 + Dex3 MJX step compiles for minutes on a 2-core CPU
def test_g1_flashsac_residual_trains_relabels_and_resumes(tmp_path):
    from wbm.commands.residual import TrainResidual
    from wbm.residual.g1_config import G1_TERM_NAMES
    from wbm.residual.learners import flashsac_recipe
    from wbm.residual.train import read_csv_rows
    from wbm.rl.checkpoint import header_config, latest_checkpoint, read_header
    from wbm.errors import UsageError
    from wbm.residual.evaluate import load_checkpoint_env
    from wbm.tracker.policy import TrackerPolicy, save_untrained_tracker

    tracker = save_untrained_tracker(tmp_path / "tracker", seed=0, hidden=(32,))
    out = tmp_path / "job"
    recipe = flashsac_recipe("g1_dex3", num_envs=2)
    options = dataclasses.replace(
        recipe, num_steps=4, updates_per_collection=2, batch_size=8, buffer_capacity=2 * 32, learning_starts=9, n_step=3,
        precision="fp32", network=dataclasses.replace(recipe.network, actor_width=16, critic_width=16),
    )
    for iterations in (2, 3):
        TrainResidual.for_robot(
            "g1_dex3", demo=BOX_LIFT, out=out, tracker=tracker, algo="flashsac", flashsac=options, replay_to_device=False,
            iterations=iterations, final_eval=False, checkpoint_minutes=1e9,
        ).run()

    rows = read_csv_rows(out / "cws_s0" / "progress.csv")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert [r["sac/learning"] for r in rows] == [0.0, 1.0, 0.0]
    assert [r["replay/size"] for r in rows] == [8.0, 16.0, 8.0]  # the resume refilled an empty buffer
    assert math.isfinite(rows[1]["loss/critic"]) and math.isfinite(rows[1]["value/q_mean"])
    for r in rows:
        assert r["env/nan_resets"] == 0.0
        for term in G1_TERM_NAMES:
            assert r[f"env/reward/{term}"] == pytest.approx(r[f"curriculum/w/{term}"] * r[f"env/term/{term}"], rel=1e-4, abs=1e-6), term
    results = json.loads((out / "results.json").read_text())
    assert results["robot"] == "g1_dex3" and results["algo"] == "flashsac"
    header = read_header(latest_checkpoint(out / "cws_s0" / "checkpoints"))
    assert header["algo"] == "flashsac" and header["action_size"] == 43
    learner = header_config(header)  # options left unset: the release's G1 recipe, not Sharpa's (0.1 / 0.1)
    assert (learner.target_sigma, learner.network.init_std, learner.action_scale) == (0.07, 0.05, 10.0)
    assert learner.network.log_std_max == pytest.approx(-0.30) and learner.residual_mean_lr_scale == 1.0  # not Sharpa's ln 0.15 / 0.1
    assert (learner.n_step, learner.updates_per_collection, learner.buffer_capacity) == (3, 2, 2 * 32)  # given ones win

    # The checkpoint names its frozen tracker's weights; a tracker retrained in place is refused, not run under it.
    assert header["metadata"]["tracker_sha256"] == TrackerPolicy.load(tracker).weights_sha256
    other = save_untrained_tracker(tmp_path / "other", seed=1, hidden=(32,))
    shutil.copyfile(pathlib.Path(other) / "policy.safetensors", pathlib.Path(tracker) / "policy.safetensors")
    with pytest.raises(UsageError, match="trained on the tracker whose weights"):
        load_checkpoint_env(out / "cws_s0")
