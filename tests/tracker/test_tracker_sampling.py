"""Adaptive start sampling: bins, failure rates from rollout metrics, smoothing inside a clip, draws."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbm.rl.curriculum import CurriculumInfo
from wbm.tracker.config import SamplingOptions
from wbm.tracker.sampling import (
    BIN_METRIC,
    FAILED_METRIC,
    SamplingLayout,
    SamplingUpdate,
    build_bins,
    carried_sampling_state,
    carry_fail_rates,
    initial_sampling_state,
    sample_start,
    sampling_probabilities,
)


def test_bins_cover_every_start_frame_once(table):
    bins = build_bins(table, SamplingOptions())
    # torso turn: 101 frames -> 100 start frames -> bins of 50, 50; squat reach: 252 -> 251 -> 50 x 5 + 1
    assert bins.bin_size.tolist() == [50, 50, 50, 50, 50, 50, 50, 1]
    assert bins.bin_clip.tolist() == [0, 0, 1, 1, 1, 1, 1, 1]
    starts = np.concatenate([np.arange(s, s + n) for s, n in zip(bins.bin_start, bins.bin_size)])
    expected = np.concatenate([np.arange(s, s + n - 1) for s, n in zip(table.clip_start, table.clip_length)])
    np.testing.assert_array_equal(starts, expected)  # every frame but each clip's last, once
    assert bins.frame_bin[table.clip_start[1] + 251] == 7  # a clip's last frame belongs to its last bin
    assert bins.frame_bin[100] == 1


def _rollout(bins, fail_bin: int, rate: float, visits_per_bin: int = 200):
    """Per-step metrics (T, N) where every bin is visited equally and `fail_bin` fails at `rate`."""
    b = np.repeat(np.arange(bins.num_bins), visits_per_bin)
    failed = np.zeros_like(b, np.float32)
    idx = np.nonzero(b == fail_bin)[0]
    failed[idx[: int(rate * len(idx))]] = 1.0
    shape = (visits_per_bin, bins.num_bins)
    return {BIN_METRIC: jnp.asarray((b + 1).reshape(shape), jnp.float32), FAILED_METRIC: jnp.asarray(failed.reshape(shape))}


def test_failures_move_probability_to_the_failing_bin_and_the_bins_before_it(table):
    cfg = SamplingOptions(alpha=0.5, kernel_size=3, kernel_lambda=0.5, uniform_ratio=0.1)
    bins = build_bins(table, cfg)
    update = jax.jit(SamplingUpdate(bins, cfg))
    cur = initial_sampling_state(bins, cfg)
    p0 = np.diff(np.concatenate([[0.0], np.asarray(cur["sampling_cdf"])]))
    np.testing.assert_allclose(p0, bins.bin_size / bins.bin_size.sum(), rtol=1e-5)  # uniform over frames at first
    info = CurriculumInfo(jnp.int32(1), jnp.float32(0.0), {}, rollout_metrics=_rollout(bins, fail_bin=4, rate=0.5))
    cur = update(cur, info)
    rate = np.asarray(cur["sampling_fail_rate"])
    np.testing.assert_allclose(rate, np.where(np.arange(8) == 4, 0.25, 0.0), atol=1e-6)  # alpha x 0.5
    p = np.diff(np.concatenate([[0.0], np.asarray(cur["sampling_cdf"])]))
    uniform = bins.bin_size / bins.bin_size.sum()
    # The smoothed rate looks ahead in the same clip: bins 2, 3, 4 carry weights 1/4, 1/2, 1 of 1/(1+.5+.25).
    s = np.array([0, 0, 0.25 * 0.25, 0.25 * 0.5, 0.25, 0, 0, 0]) / 1.75
    s[4] = 0.25 / 1.75  # bin 4 sees itself first
    focused = s * bins.bin_size / np.sum(s * bins.bin_size)
    np.testing.assert_allclose(p, 0.9 * focused + 0.1 * uniform, atol=1e-6)
    assert p[4] > p[3] > p[2] > p[5] and p[2] > uniform[2]
    assert p[1] == pytest.approx(0.1 * uniform[1], rel=1e-5)  # the other clip keeps only its uniform share
    assert float(cur["sampling_entropy"]) < 1.0 and float(cur["sampling_top1_prob"]) == pytest.approx(p.max(), rel=1e-5)

    # Unvisited bins keep their rate; visited ones decay toward what they show.
    quiet = _rollout(bins, fail_bin=0, rate=0.0)
    quiet[BIN_METRIC] = jnp.where(quiet[BIN_METRIC] == 5, 0.0, quiet[BIN_METRIC])  # bin 4 unvisited (NaN-guarded)
    cur = update(cur, dataclasses.replace(info, rollout_metrics=quiet))
    assert float(cur["sampling_fail_rate"][4]) == pytest.approx(0.25)
    cur = update(cur, dataclasses.replace(info, rollout_metrics=_rollout(bins, fail_bin=0, rate=0.0)))
    assert float(cur["sampling_fail_rate"][4]) == pytest.approx(0.125)


def test_draws_follow_the_cdf_and_start_inside_their_bin(table):
    cfg = SamplingOptions()
    bins = build_bins(table, cfg)
    rate = jnp.zeros(8).at[6].set(1.0)
    p = np.asarray(sampling_probabilities(bins, dataclasses.replace(cfg, kernel_size=1), rate))
    cdf = jnp.cumsum(jnp.asarray(p))
    clip, frame = jax.vmap(lambda k: sample_start(bins, cdf, k))(jax.random.split(jax.random.PRNGKey(0), 20000))
    frame, clip = np.asarray(frame), np.asarray(clip)
    drawn_bin = np.asarray(bins.frame_bin)[frame]
    freq = np.bincount(drawn_bin, minlength=8) / len(frame)
    np.testing.assert_allclose(freq, p, atol=0.01)
    np.testing.assert_array_equal(clip, bins.bin_clip[drawn_bin])
    last = table.clip_start + table.clip_length - 1
    assert np.all(frame < last[clip]) and np.all(frame >= table.clip_start[clip])  # never a clip's last frame


def test_the_update_names_missing_metrics(table):
    cfg = SamplingOptions()
    bins = build_bins(table, cfg)
    with pytest.raises(KeyError, match="sampling/bin_plus_one"):
        SamplingUpdate(bins, cfg)(initial_sampling_state(bins, cfg), CurriculumInfo(jnp.int32(1), jnp.float32(0.0), {}))


def test_a_grown_library_carries_each_known_clips_rates_by_id_and_starts_new_clips_at_the_carried_mean():
    saved = SamplingLayout(clip_ids=("walk", "wave", "squat"), clip_bins=(2, 1, 3))
    rate = np.array([0.1, 0.2, 0.5, 0.3, 0.4, 0.6], np.float32)  # walk: 0.1 0.2 | wave: 0.5 | squat: 0.3 0.4 0.6
    # "wave" removed, "jump" added in front (every index shifts), "squat" now before "walk"
    now = SamplingLayout(clip_ids=("jump", "squat", "walk"), clip_bins=(2, 3, 2))
    carried, report = carry_fail_rates(saved, rate, now)
    mean = np.mean([0.1, 0.2, 0.3, 0.4, 0.6])
    np.testing.assert_allclose(carried, [mean, mean, 0.3, 0.4, 0.6, 0.1, 0.2], rtol=1e-6)
    assert (report.carried, report.new, report.dropped) == (2, (0,), 1)
    assert "2 clips carried" in report.describe(("jump", "squat", "walk")) and "jump" in report.describe(("jump", "squat", "walk"))


def test_a_clip_whose_bins_changed_or_that_repeats_is_matched_only_where_it_fits():
    saved = SamplingLayout(clip_ids=("a", "a", "b"), clip_bins=(1, 1, 2))
    rate = np.array([0.1, 0.3, 0.5, 0.7], np.float32)
    now = SamplingLayout(clip_ids=("a", "b", "a", "a"), clip_bins=(1, 3, 1, 1))  # b now has 3 bins: not the same clip
    carried, report = carry_fail_rates(saved, rate, now)
    np.testing.assert_allclose(carried, [0.1, 0.2, 0.2, 0.2, 0.3, 0.2], rtol=1e-6)  # a's copies in order; b and a's 3rd new
    assert report.new == (1, 3) and report.dropped == 1
    with pytest.raises(ValueError, match="6 bins"):
        carry_fail_rates(SamplingLayout(("a",), (6,)), rate, now)


def test_carried_rates_give_new_clips_focused_probability(table):
    """After a carry, a new clip's bins hold the mean rate, so draws reach it beyond the uniform share."""
    cfg = SamplingOptions()
    bins = build_bins(table, cfg)
    layout = SamplingLayout.of(bins, table.clip_ids)
    assert layout.clip_bins == (2, 6) and layout.num_bins == bins.num_bins
    saved = SamplingLayout(clip_ids=(table.clip_ids[1],), clip_bins=(6,))  # only the squat-reach was known
    carried, _ = carry_fail_rates(saved, np.linspace(0.1, 0.6, 6, dtype=np.float32), layout)
    state = carried_sampling_state(bins, cfg, carried)
    np.testing.assert_array_equal(np.asarray(state["sampling_fail_rate"][2:]), np.linspace(0.1, 0.6, 6, dtype=np.float32))
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)
    clips, _ = jax.vmap(lambda k: sample_start(bins, state["sampling_cdf"], k))(keys)
    share = float(np.mean(np.asarray(clips) == 0))
    uniform_share = cfg.uniform_ratio * bins.bin_size[:2].sum() / bins.bin_size.sum()
    assert share > 3 * uniform_share, (share, uniform_share)
    assert int(state["forced_clip"]) == -1
