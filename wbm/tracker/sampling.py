"""Adaptive start sampling: episodes start where the policy fails (BeyondMimic/mjlab, per clip).

Every clip is cut into bins of `bin_seconds` over its start frames (all frames
but the last). The sampling state lives in the training loop's curriculum
pytree (so it is checkpointed and never recompiles):

| entry | shape | |
|---|---|---|
| `sampling_cdf` | (B,) | cumulative start probability of each bin (the reset reads it) |
| `sampling_fail_rate` | (B,) | EMA of terminations per env step spent in the bin |
| `sampling_entropy`, `sampling_top1_prob`, `sampling_mean_fail_rate` | () | logged summaries |
| `forced_clip` | () int32 | -1: sample; >= 0: start that clip at its first frame (evaluation) |

The env reports two per-step metrics: `sampling/bin_plus_one` (the bin of the
frame the step reached, + 1; 0 when the NaN guard zeroed the metrics) and
`sampling/failed` (1 when the step terminated the episode). After each PPO
iteration `SamplingUpdate` (the loop's `curriculum_fn`) histograms them over
the whole rollout (`CurriculumInfo.rollout_metrics`, `(T, N)` each), updates the
rates and recomputes the cdf:

    rate_b <- (1 - alpha) rate_b + alpha fails_b / visits_b   (bins visited this iteration)
    s_b = sum_k w_k rate_{b+k} [same clip],  w_k = lambda^k / sum lambda^k,  k < kernel_size
    p_b = (1 - u) s_b n_b / sum(s n) + u n_b / sum(n)          (n_b: start frames of bin b)

(uniform over frames while no failure was seen).

A resume onto another library (clips added or removed) carries the rates per clip, matched by clip id
(`SamplingLayout`, kept in each checkpoint's metadata; `carry_fail_rates`): a known clip keeps its bins'
rates, a new clip starts at the mean carried rate, a removed clip is dropped.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from wbm.tracker.config import SamplingOptions
from wbm.tracker.reference import ReferenceTable

Array = jax.Array
BIN_METRIC = "sampling/bin_plus_one"
FAILED_METRIC = "sampling/failed"


@dataclasses.dataclass(frozen=True, eq=False)
class BinTable:
    """The bins of a reference table (numpy, static).

    Attributes:
      bin_clip: (B,) int32 clip of each bin.
      bin_start: (B,) int32 first global frame of each bin.
      bin_size: (B,) int32 start frames in each bin (>= 1).
      frame_bin: (F,) int32 bin of each frame (a clip's last frame belongs to its last bin).
      smooth_index: (B, S) int32 bins b, b+1, ... b+S-1 (clamped inside the clip).
      smooth_weight: (B, S) float32 lambda^k normalized, 0 past the clip's end.
    """

    bin_clip: np.ndarray
    bin_start: np.ndarray
    bin_size: np.ndarray
    frame_bin: np.ndarray
    smooth_index: np.ndarray
    smooth_weight: np.ndarray

    @property
    def num_bins(self) -> int:
        return int(self.bin_clip.shape[0])


def build_bins(table: ReferenceTable, cfg: SamplingOptions) -> BinTable:
    """Bins of `round(bin_seconds x fps)` start frames per clip (the last one may be shorter)."""
    width = max(1, int(round(cfg.bin_seconds * table.fps)))
    clip_of, start_of, size_of = [], [], []
    frame_bin = np.zeros(table.num_frames, np.int32)
    for c in range(table.num_clips):
        start = int(table.clip_start[c])
        starts = int(table.clip_length[c]) - 1  # every frame but the last can start an episode
        first_bin = len(clip_of)
        for lo in range(0, starts, width):
            clip_of.append(c)
            start_of.append(start + lo)
            size_of.append(min(width, starts - lo))
        local = np.minimum(np.arange(table.clip_length[c]) // width, len(clip_of) - 1 - first_bin)
        frame_bin[start : start + table.clip_length[c]] = first_bin + local
    bin_clip = np.asarray(clip_of, np.int32)
    nb, k = len(clip_of), int(cfg.kernel_size)
    idx = np.arange(nb)[:, None] + np.arange(k)[None, :]  # (B, S)
    safe = np.minimum(idx, nb - 1)
    same = (idx < nb) & (bin_clip[safe] == bin_clip[:, None])
    weight = np.where(same, cfg.kernel_lambda ** np.arange(k)[None, :], 0.0)
    weight = weight / weight.sum(axis=1, keepdims=True)
    index = np.where(same, safe, np.arange(nb)[:, None])
    return BinTable(
        bin_clip=bin_clip,
        bin_start=np.asarray(start_of, np.int32),
        bin_size=np.asarray(size_of, np.int32),
        frame_bin=frame_bin,
        smooth_index=index.astype(np.int32),
        smooth_weight=weight.astype(np.float32),
    )


def sampling_probabilities(bins: BinTable, cfg: SamplingOptions, fail_rate) -> Array:
    """Start probability `(B,)` of each bin from the failure rates `(B,)` (module docstring)."""
    n = jnp.asarray(bins.bin_size, jnp.float32)
    uniform = n / jnp.sum(n)
    if not cfg.enabled:
        return uniform
    smooth = jnp.sum(jnp.asarray(fail_rate)[jnp.asarray(bins.smooth_index)] * jnp.asarray(bins.smooth_weight), axis=1)
    mass = smooth * n
    total = jnp.sum(mass)
    focused = jnp.where(total > 0, mass / jnp.maximum(total, 1e-30), uniform)
    return (1.0 - cfg.uniform_ratio) * focused + cfg.uniform_ratio * uniform


def probabilities_to_cdf(p) -> Array:
    """Cumulative sum `(B,)` with the last entry exactly 1."""
    cdf = jnp.cumsum(p)
    return (cdf / cdf[-1]).at[-1].set(1.0)


def initial_sampling_state(bins: BinTable, cfg: SamplingOptions) -> dict[str, Array]:
    """The curriculum entries at the start of training: no failures seen, uniform over frames."""
    return carried_sampling_state(bins, cfg, np.zeros((bins.num_bins,), np.float32))


def _with_summaries(state: dict[str, Array], bins: BinTable, cfg: SamplingOptions) -> dict[str, Array]:
    p = sampling_probabilities(bins, cfg, state["sampling_fail_rate"])
    entropy = -jnp.sum(p * jnp.log(p + 1e-12)) / max(np.log(bins.num_bins), 1e-12) if bins.num_bins > 1 else jnp.float32(1.0)
    out = dict(state)
    out["sampling_cdf"] = probabilities_to_cdf(p).astype(jnp.float32)
    out["sampling_entropy"] = jnp.asarray(entropy, jnp.float32)
    out["sampling_top1_prob"] = jnp.max(p).astype(jnp.float32)
    out["sampling_mean_fail_rate"] = jnp.mean(state["sampling_fail_rate"]).astype(jnp.float32)
    return out


def sample_start(bins: BinTable, cdf, key) -> tuple[Array, Array]:
    """(clip, global frame) `()` int32 each: a bin by the cdf, then a uniform start frame in it."""
    k_bin, k_frame = jax.random.split(key)
    b = jnp.searchsorted(jnp.asarray(cdf), jax.random.uniform(k_bin), side="right")
    b = jnp.clip(b, 0, bins.num_bins - 1)
    size = jnp.asarray(bins.bin_size)[b]
    offset = jnp.minimum(jnp.floor(jax.random.uniform(k_frame) * size).astype(jnp.int32), size - 1)
    return jnp.asarray(bins.bin_clip)[b], jnp.asarray(bins.bin_start)[b] + offset


def bin_statistics(bins: BinTable, bin_plus_one, failed) -> tuple[Array, Array]:
    """Visits and failures `(B,)` per bin from per-step metrics of any shape (e.g. `(T, N)`)."""
    index = jnp.clip(jnp.asarray(bin_plus_one).astype(jnp.int32).reshape(-1), 0, bins.num_bins)
    fails = jnp.asarray(failed, jnp.float32).reshape(-1)
    visits = jnp.zeros((bins.num_bins + 1,), jnp.float32).at[index].add(1.0)[1:]
    failures = jnp.zeros((bins.num_bins + 1,), jnp.float32).at[index].add(fails)[1:]
    return visits, failures


@dataclasses.dataclass(frozen=True, eq=False)
class SamplingUpdate:
    """The training loop's `curriculum_fn`: folds an iteration's failures into the sampling state."""

    bins: BinTable
    cfg: SamplingOptions

    def __call__(self, curriculum, info):
        missing = [m for m in (BIN_METRIC, FAILED_METRIC) if m not in info.rollout_metrics]
        if missing:
            raise KeyError(
                f"SamplingUpdate: the rollout has no metrics {missing} (have {sorted(info.rollout_metrics)}); "
                "the loop must pass CurriculumInfo.rollout_metrics and the env must report them"
            )
        visits, failures = bin_statistics(self.bins, info.rollout_metrics[BIN_METRIC], info.rollout_metrics[FAILED_METRIC])
        rate = curriculum["sampling_fail_rate"]
        observed = failures / jnp.maximum(visits, 1.0)
        rate = jnp.where(visits > 0, (1.0 - self.cfg.alpha) * rate + self.cfg.alpha * observed, rate)
        state = dict(curriculum)
        state["sampling_fail_rate"] = rate.astype(jnp.float32)
        return _with_summaries(state, self.bins, self.cfg)


# ---- carrying the sampling state onto a grown (or shrunk) library ------------------------------------------

LAYOUT_KEY = "sampling_layout"
"""Checkpoint metadata entry: the `SamplingLayout` its `sampling_fail_rate` was kept for."""


@dataclasses.dataclass(frozen=True)
class SamplingLayout:
    """Which clip each run of bins of the sampling state belongs to: clip ids (`ReferenceTable.clip_ids`) in
    table order and the bins of each (`BinTable`). Stored in every tracker checkpoint's metadata, so a resume
    onto another library can carry each known clip's failure rates by its id rather than by its index."""

    clip_ids: tuple[str, ...]
    clip_bins: tuple[int, ...]

    @staticmethod
    def of(bins: BinTable, clip_ids) -> SamplingLayout:
        counts = np.bincount(bins.bin_clip, minlength=len(clip_ids))
        return SamplingLayout(tuple(clip_ids), tuple(int(n) for n in counts))

    @property
    def num_bins(self) -> int:
        return int(sum(self.clip_bins))

    def to_json(self) -> dict:
        return {"clip_ids": list(self.clip_ids), "clip_bins": list(self.clip_bins)}

    @staticmethod
    def from_json(data, where: str) -> SamplingLayout:
        ids, counts = (data.get("clip_ids"), data.get("clip_bins")) if isinstance(data, dict) else (None, None)
        if not isinstance(ids, list) or not isinstance(counts, list) or len(ids) != len(counts):
            raise ValueError(f"{where}: metadata['{LAYOUT_KEY}'] must hold equal-length lists clip_ids and clip_bins")
        return SamplingLayout(tuple(str(i) for i in ids), tuple(int(n) for n in counts))


@dataclasses.dataclass(frozen=True)
class CarryReport:
    """What `carry_fail_rates` did: clips whose rates were carried, clips that are new, clips dropped."""

    carried: int
    new: tuple[int, ...]
    """Indices (into the new table) of the clips that start from `new_rate`."""
    dropped: int
    new_rate: float

    def describe(self, clip_names) -> str:
        names = [clip_names[i] for i in self.new]
        shown = ", ".join(names[:5]) + (f", ... ({len(names)} in all)" if len(names) > 5 else "")
        return (f"{self.carried} clips carried their sampling state, {len(names)} new "
                f"(start at the carried mean fail rate {self.new_rate:.3g}{': ' + shown if names else ''}), "
                f"{self.dropped} dropped")


def carry_fail_rates(saved: SamplingLayout, saved_rate, layout: SamplingLayout) -> tuple[np.ndarray, CarryReport]:
    """The failure rates `(B,)` of `layout` from those `(B_saved,)` kept for `saved`.

    A clip of `layout` whose id is in `saved` with the same number of bins takes its rates bin for bin (a clip
    listed several times matches its copies in order); every other clip starts from the mean rate of the
    carried bins (0 when none is carried), so a new clip is sampled like an average known one until its own
    failures are counted, rather than only through the uniform share. Clips of `saved` not in `layout` are dropped.
    """
    saved_rate = np.asarray(saved_rate, np.float32)
    if saved_rate.shape != (saved.num_bins,):
        raise ValueError(f"carry_fail_rates: {saved_rate.shape} saved rates for a layout of {saved.num_bins} bins")
    offsets = np.concatenate([[0], np.cumsum(saved.clip_bins)]).astype(int)
    where: dict[tuple[str, int], int] = {}
    seen: dict[str, int] = {}
    for c, cid in enumerate(saved.clip_ids):
        where[(cid, seen.get(cid, 0))] = c
        seen[cid] = seen.get(cid, 0) + 1
    pieces: list[np.ndarray | None] = []
    used, new, seen = set(), [], {}
    for c, (cid, nb) in enumerate(zip(layout.clip_ids, layout.clip_bins)):
        k = seen.get(cid, 0)
        seen[cid] = k + 1
        old = where.get((cid, k))
        if old is not None and saved.clip_bins[old] == nb:
            pieces.append(saved_rate[offsets[old] : offsets[old + 1]])
            used.add(old)
        else:
            pieces.append(None)
            new.append(c)
    carried = [p for p in pieces if p is not None]
    fill = float(np.mean(np.concatenate(carried))) if carried else 0.0
    rate = np.concatenate(
        [p if p is not None else np.full((nb,), fill, np.float32) for p, nb in zip(pieces, layout.clip_bins)]
    ).astype(np.float32)
    report = CarryReport(carried=len(used), new=tuple(new), dropped=len(saved.clip_ids) - len(used), new_rate=fill)
    return rate, report


def carried_sampling_state(bins: BinTable, cfg: SamplingOptions, fail_rate) -> dict[str, Array]:
    """The curriculum entries of a resume onto `bins` with the carried `fail_rate` `(B,)` (sampling, not forced)."""
    state = {"sampling_fail_rate": jnp.asarray(fail_rate, jnp.float32), "forced_clip": jnp.asarray(-1, jnp.int32)}
    return _with_summaries(state, bins, cfg)
