"""`wbm train residual --robot g1_dex3 --algo flashsac` on the CPU: 2 envs, 2 iterations, then a resume.

The G1 + Dex3 residual task with the release's learner. The 2 iterations are the session's `g1_job`
(conftest.py; tests/residual/test_g1_chain.py evaluates and views them), resumed here in a copy in the same
process, which finds the job's env and compiled programs (nothing is traced or compiled again). The replay
stores the raw per-term rewards and re-weights them at sampling time, so every logged weighted term is its
curriculum weight times its raw term; the first iteration only collects (warm-up of 9 transitions, 8 per
iteration), the second updates, and the resumed third refills an empty buffer. The checkpoint records its
tracker's fingerprint, and an evaluation on another tracker is refused.
"""

from __future__ import annotations

import json
import math
import shutil

import pytest

from residual_jobs import G1_JOB_ITERATIONS, g1_train_command, least_g1_compile_effort


@pytest.mark.slow  # the G1 + Dex3 MJX step compiles for minutes on a 2-core CPU
def test_g1_flashsac_residual_trains_relabels_and_resumes(g1_job, tmp_path):
    from wbm.errors import UsageError
    from wbm.residual.evaluate import load_checkpoint_env
    from wbm.residual.g1_config import G1_TERM_NAMES
    from wbm.residual.train import read_csv_rows
    from wbm.rl.checkpoint import header_config, latest_checkpoint, read_header
    from wbm.tracker.policy import TrackerPolicy, save_untrained_tracker

    job, tracker = g1_job
    out = tmp_path / "job"
    shutil.copytree(job, out)
    # The job's own plan file, so that the task config is the job's, and the job's compile options: the env and its
    # compiled programs are reused.
    with least_g1_compile_effort():
        g1_train_command(out, tracker, G1_JOB_ITERATIONS + 1, plan=job / "plan.npz").run()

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

    # The checkpoint names its frozen tracker's weights; another tracker at its path (one retrained in place) is
    # refused, not run under it. (The copy's config is pointed at another tracker: the session's tracker is shared.)
    assert header["metadata"]["tracker_sha256"] == TrackerPolicy.load(tracker).weights_sha256
    other = save_untrained_tracker(tmp_path / "other", seed=1, hidden=(32,))
    ckpt = latest_checkpoint(out / "cws_s0" / "checkpoints")
    saved = json.loads((ckpt / "config.json").read_text())
    saved["metadata"]["task"]["tracker"] = str(other)
    (ckpt / "config.json").write_text(json.dumps(saved))
    with pytest.raises(UsageError, match="trained on the tracker whose weights"):
        load_checkpoint_env(ckpt)
