"""A tracker run resumed onto another library: the per-clip sampling state carried by clip id, new clips
started at the carried mean and sampled, the policy and optimizer continuing; refusals that name the cause.

Reads the session's `trained` run (conftest.py); the end-to-end resume is one more MJX compile."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from tracker_helpers import MOTIONS
from xla_effort import fast_compile_xla_flags
from wbm.motion.loaders import is_held_out, load_motion_library
from wbm.rl.checkpoint import checkpoint_dirs
from wbm.rl.progress import read_csv_rows
from wbm.tracker.config import TrackerConfig, TrackerConfigError, TrainOptions, tracker_env_config
from wbm.tracker.reference import table_from_library
from wbm.tracker.sampling import LAYOUT_KEY, SamplingLayout, build_bins
from wbm.tracker.train import CHECKPOINTS, _record_layout_of_old_checkpoint, _resume_curriculum

pytestmark = pytest.mark.slow

ROOT = pathlib.Path(__file__).resolve().parents[2]
EPISODE_STEPS, HELD_OUT_FRACTION = 3, 0.5  # as conftest.py's tiny run
ALPHA = 0.05  # SamplingOptions().alpha: one iteration moves a visited bin's rate by at most this


def _tiny_cli_args(iterations: int) -> list[str]:
    """conftest.py's tiny PPO run (`tiny_cli_args`) for `iterations` iterations."""
    return [
        "--ppo.num-envs", "2", "--ppo.num-steps", str(EPISODE_STEPS), "--ppo.num-epochs", "1",
        "--ppo.num-minibatches", str(EPISODE_STEPS), "--ppo.network.actor-hidden", "32", "32",
        "--ppo.network.critic-hidden", "32", "32", "--env.held-out-fraction", str(HELD_OUT_FRACTION),
        "--env.episode-seconds", str(EPISODE_STEPS * 0.02), "--env.reset.no-lift-to-floor",
        "--train.iterations", str(iterations), "--train.checkpoint-every", "1", "--train.save-env-state",
    ]


def _train_name(prefix: str) -> str:
    return next(f"{prefix}_{i}" for i in range(1000) if not is_held_out(f"{prefix}_{i}", HELD_OUT_FRACTION))


def _as_old_checkpoint(run: pathlib.Path, rates: np.ndarray) -> pathlib.Path:
    """Turn the run's newest checkpoint into one written before per-clip ids (as the committed state is), its
    sampling failure rates set to `rates`; returns the checkpoint."""
    ckpt = checkpoint_dirs(run / CHECKPOINTS)[-1][1]
    header = json.loads((ckpt / "config.json").read_text())
    header["metadata"].pop(LAYOUT_KEY)
    (ckpt / "config.json").write_text(json.dumps(header, indent=2))
    record = json.loads((run / "run.json").read_text())
    record.pop("train_clip_ids")
    (run / "run.json").write_text(json.dumps(record, indent=2))
    tensors = load_file(str(ckpt / "train_state.safetensors"))
    assert tensors["curriculum/sampling_fail_rate"].shape == rates.shape
    tensors["curriculum/sampling_fail_rate"] = rates
    save_file(tensors, str(ckpt / "train_state.safetensors"), metadata={"format": "wbm.rl.checkpoint", "version": "1"})
    return ckpt


def _one_ema_step_from(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Per bin: `after` is `before` kept (not visited) or moved by one EMA update `(1 - alpha) r + alpha x`, x in [0, 1]."""
    lo, hi = (1 - ALPHA) * before - 1e-6, (1 - ALPHA) * before + ALPHA + 1e-6
    return np.isclose(after, before) | ((after >= lo) & (after <= hi))


def test_a_run_resumes_onto_a_grown_library_carrying_each_clips_sampling_state(trained, motions_dir, tmp_path):
    """2 iterations on 2 clips (the session's run, made into a pre-clip-id checkpoint with distinct failure rates),
    a clip added that sorts first (every old index shifts), then `wbm train tracker` to iteration 3."""
    run = tmp_path / "run"
    shutil.copytree(trained[0], run)
    grown = tmp_path / "grown"
    shutil.copytree(motions_dir, grown)
    added = _train_name("added")  # "added_*" < "clip_*"
    shutil.copy(MOTIONS / "0005_wave.npz", grown / f"{added}.npz")
    old_layout = SamplingLayout.from_json(
        json.loads((checkpoint_dirs(run / CHECKPOINTS)[-1][1] / "config.json").read_text())["metadata"][LAYOUT_KEY], "t"
    )
    planted = np.linspace(0.2, 0.9, old_layout.num_bins).astype(np.float32)  # 0.1 apart: more than one update moves
    old_ckpt = _as_old_checkpoint(run, planted)

    env_vars = dict(os.environ, PYTHONPATH=str(ROOT))
    # -O0 without XLA's fusion emitters (tests/xla_effort.py): this file from empty caches 425 -> 311 CPU s (-O0 alone
    # before; load 1.1-1.6, 2026-12-24).
    env_vars["XLA_FLAGS"] = fast_compile_xla_flags(env_vars.get("XLA_FLAGS"))
    cmd = [sys.executable, "-m", "wbm.cli", "train", "tracker", "--motions", str(grown), "--out", str(run), "--no-progress-bar"]
    proc = subprocess.run(cmd + _tiny_cli_args(3), cwd=ROOT, env=env_vars, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "2 clips carried their sampling state, 1 new" in proc.stdout and f": {added}), 0 dropped" in proc.stdout

    # The old checkpoint got its layout (matched by name and length against its fingerprint) ...
    assert SamplingLayout.from_json(json.loads((old_ckpt / "config.json").read_text())["metadata"][LAYOUT_KEY], "t") == old_layout
    # ... and training went on from it: the same CSV, one more iteration, the same policy shapes.
    assert [int(r["iteration"]) for r in read_csv_rows(run / "progress.csv")] == [1, 2, 3]
    it, ckpt = checkpoint_dirs(run / CHECKPOINTS)[-1]
    assert it == 3
    header = json.loads((ckpt / "config.json").read_text())
    layout = SamplingLayout.from_json(header["metadata"][LAYOUT_KEY], str(ckpt))
    record = json.loads((run / "run.json").read_text())
    assert record["train_clips"][0] == added and record["train_clip_ids"] == list(layout.clip_ids)
    assert layout.clip_ids[1:] == old_layout.clip_ids and layout.clip_bins[1:] == old_layout.clip_bins
    new_bins = layout.clip_bins[0]
    rate = load_file(str(ckpt / "train_state.safetensors"))["curriculum/sampling_fail_rate"]
    assert rate.shape == (layout.num_bins,)
    assert _one_ema_step_from(planted, rate[new_bins:]).all(), (planted, rate)  # each known bin kept its own rate
    assert _one_ema_step_from(np.full(new_bins, planted.mean()), rate[:new_bins]).all(), rate  # new: the carried mean
    # The new clip is sampled like a known one, not only through the uniform share.
    p = np.diff(np.concatenate([[0.0], header["curriculum"]["sampling_cdf"]]))
    assert p[:new_bins].sum() > 0.5 * new_bins / layout.num_bins
    # The checkpoint had an env batch of the old library: the resume started fresh envs and saved them.
    assert header["env_state"] is True and TrainOptions().save_env_state is False


def test_a_resume_carries_by_clip_content_and_refuses_another_observation(trained, train_env, table):
    """The session run's clips are copies of the `table` clips under other names and in the other order: the hook
    carries their rates by content id; a checkpoint whose observation contract differs is refused, naming the field."""
    run, _, _ = trained
    ckpt = checkpoint_dirs(run / CHECKPOINTS)[-1][1]
    header = json.loads((ckpt / "config.json").read_text())
    saved = SamplingLayout.from_json(header["metadata"][LAYOUT_KEY], "t")
    assert set(saved.clip_ids) == set(table.clip_ids) and saved.clip_ids != table.clip_ids
    lines = []
    carry = _resume_curriculum(train_env, table, TrackerConfig(), lines.append)
    carried = carry(ckpt, header)
    saved_rate = load_file(str(ckpt / "train_state.safetensors"))["curriculum/sampling_fail_rate"]
    order = [saved.clip_ids.index(i) for i in table.clip_ids]
    offsets = np.concatenate([[0], np.cumsum(saved.clip_bins)])
    expected = np.concatenate([saved_rate[offsets[c] : offsets[c + 1]] for c in order])
    np.testing.assert_array_equal(np.asarray(carried["sampling_fail_rate"]), expected)
    assert "2 clips carried their sampling state, 0 new" in lines[0] and "0 dropped" in lines[0]

    changed = json.loads(json.dumps(header))
    changed["metadata"]["tracker"]["future_steps"] = [1, 2, 5, 20]
    with pytest.raises(TrackerConfigError, match=r"observation differs \(future_steps: checkpoint \[1, 2, 5, 20\]"):
        carry(ckpt, changed)


def test_an_old_checkpoint_whose_clips_are_gone_is_refused_naming_them(trained, motions_dir, tmp_path):
    """A checkpoint without clip ids is matched by the names in run.json; a library lacking one of them cannot carry."""
    run = tmp_path / "run"
    shutil.copytree(trained[0], run)
    ckpt = _as_old_checkpoint(run, np.zeros(8, np.float32))
    saved_run = json.loads((run / "run.json").read_text())
    cfg = tracker_env_config()
    fewer = tmp_path / "fewer"
    fewer.mkdir()
    kept, gone = saved_run["train_clips"]
    shutil.copy(motions_dir / f"{kept}.npz", fewer / f"{kept}.npz")
    shutil.copy(MOTIONS / "0005_wave.npz", fewer / f"{_train_name('other')}.npz")
    lib = load_motion_library(fewer, fps=cfg.fps, held_out_fraction=HELD_OUT_FRACTION).train()
    table = table_from_library(lib, cfg.fps, cfg.tracked_bodies)
    with pytest.raises(TrackerConfigError, match=rf"predates per-clip ids.*1 of its 2 train clips are not in --motions \({gone}\)"):
        _record_layout_of_old_checkpoint(run, saved_run, table, build_bins(table, cfg.sampling))
    assert LAYOUT_KEY not in json.loads((ckpt / "config.json").read_text())["metadata"]  # nothing written
