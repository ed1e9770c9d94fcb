"""The residual task's curriculum: the VOC schedule on a run's planned length, held for convergence.

`ResidualCurriculum` is a `wbm.rl` curriculum function (pure, jit-traceable):

* **VOC scale.** A schedule of scales and the fractions of the run where each
  takes effect, run in units of the *planned* env steps: progress is
  `env_steps / plan_env_steps`, so the plan is data (`curriculum["plan_env_steps"]`)
  that the trainer sets once it has measured the throughput, and nothing
  recompiles; a run resumed on a new plan (an installment) continues from
  where it stopped (below). Sharpa (`sharpa_voc_schedule`): the published
  250M-step change points (`wbm.sim.voc`), each decay held until the gate
  metric has converged
  (`VocCurriculum`'s gate settings). The gate metric is the variant's own
  weighted contact reward (`env/contact_reward`): CWS for `cws`, the position
  term for `position`, nothing for `none` (a constant converges at once, so
  `none` follows the published schedule). G1 (`g1_voc_schedule`): the release's
  fixed schedule 1 -> 0.75 -> 0.5 -> 0.25 -> 0.1 -> 0.05 -> 0, one stage per
  10 % of the run, VOC 0 from 60 % (no gate unless `voc_gate`).
* **Hold limit (ours).** A gated stage held for convergence longer than
  `max_hold` times its scheduled length advances anyway, so a short run still
  reaches VOC 0 (`max_hold = inf` is the paper's rule).
* **Frame-0 starts.** From `frame0_fractions[i]` of the plan on, `frame0_prob`
  is `frame0_probs[i]` (Sharpa: 0.5 in the last 20 %, the release's "half of
  the episodes start at frame 0 in the last ~50M of 250M steps"; G1: 25 % from
  82.5 %, 50 % from 87.5 %, the release's deployment-exact starts).

Every other curriculum entry (the reward weights `w/*`, `eval_mode`, ...)
passes through unchanged.

**Resuming on a new plan.** Progress is a piecewise-linear clock of the env
steps, anchored at the last resume (p0 = `progress_anchor` at s0 =
`progress_anchor_env_steps`):

    progress = p0 + (1 - p0) * (env_steps - s0) / (plan_env_steps - s0)

so a resumed run's progress is continuous at the resume and the rest of the
schedule (p0 -> 1) is spread over the new plan; a fresh run's anchor is (0, 0),
which is `env_steps / plan_env_steps` (`schedule_progress`; the trainer moves
the anchor with `replanned_curriculum`). Without it a budgeted run, which re-plans
at each resume (plan = env steps done + what fits the call), fell back at every
installment: progress 1.0 -> 0.55 -> 0.72 over three GPU calls and the frame-0
start probability 0.5 -> 0 -> 0.5 (docs/results.md, "Third G1 GPU run"). A run
that had finished its schedule (p0 >= 1) goes on by one unit per plan (its last
stage; the clock only matters to a gated stage still held, whose hold limit
counts progress).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

from wbm.residual.config import weights_to_dict
from wbm.residual.g1_config import G1ResidualConfig
from wbm.rl.curriculum import CurriculumInfo
from wbm.sim.voc import VOC_RUN_STEPS_M, VOC_SCALE_STEPS_M, VOC_SCALES, VocCurriculum, converged_update, is_converged, voc_stage_advance

GATE_METRIC = "env/contact_reward"
PROGRESS_ANCHOR_DEFAULTS = {"progress_anchor": 0.0, "progress_anchor_env_steps": 0.0}
"""The progress anchor of a fresh run, and what a checkpoint written before the anchor existed is filled with
(its progress was `env_steps / plan_env_steps`: the anchor (0, 0))."""


def schedule_progress(curriculum: Mapping[str, Any], env_steps) -> jax.Array:
    """The schedule's progress at `env_steps` (the module docstring's clock; elementwise, any batch shape).

    A fresh run's anchor (0, 0) gives exactly `env_steps / max(plan, 1)`, the progress of runs before the anchor.
    """
    p0 = jnp.asarray(curriculum["progress_anchor"], jnp.float32)
    s0 = jnp.asarray(curriculum["progress_anchor_env_steps"], jnp.float32)
    span = jnp.where(p0 < 1.0, 1.0 - p0, 1.0)  # a finished schedule goes on by one unit per plan
    length = jnp.maximum(jnp.asarray(curriculum["plan_env_steps"], jnp.float32) - s0, 1.0)
    return p0 + span * (jnp.asarray(env_steps, jnp.float32) - s0) / length


def replanned_curriculum(curriculum: Mapping[str, Any], plan: float, anchor_env_steps=None) -> dict[str, Any]:
    """`curriculum` on a plan of `plan` env steps (entries elementwise: `()` or `(V,)` per variant).

    `anchor_env_steps` (the env steps done: a resume, or a plan shrunk within a call): the anchor moves to the
    progress reached there, so progress is continuous and the rest of the schedule runs over the new plan; where
    the plan is unchanged nothing moves (the resume is exact). None (a fresh run's first plan): the anchor stays,
    so the progress after it is rescaled to the new plan, the first plan of a fresh run being `env_steps / plan`.

    `voc_stage_start` (progress units) follows the same clock: a start before the anchor keeps its progress, one
    after it keeps its env step (its progress rescaled by old / new length past the anchor).
    """
    cur = dict(curriculum)
    old_plan = jnp.asarray(cur["plan_env_steps"], jnp.float32)
    new_plan = jnp.full_like(old_plan, float(plan))
    p0 = jnp.asarray(cur["progress_anchor"], jnp.float32)
    s0 = jnp.asarray(cur["progress_anchor_env_steps"], jnp.float32)
    if anchor_env_steps is not None:
        moved = new_plan != old_plan
        steps = jnp.full_like(s0, float(anchor_env_steps))
        p0 = jnp.where(moved, schedule_progress(cur, steps), p0)
        s0 = jnp.where(moved, steps, s0)
        # Every stage started at or before the progress reached at the resume: their starts keep their progress.
        old_length = new_length = 1.0
    else:
        old_length = jnp.maximum(old_plan - s0, 1.0)
        new_length = jnp.maximum(new_plan - s0, 1.0)
    cur["plan_env_steps"] = new_plan.astype(jnp.asarray(curriculum["plan_env_steps"]).dtype)
    cur["progress_anchor"] = p0
    cur["progress_anchor_env_steps"] = s0
    if "voc_stage_start" in cur:
        start = jnp.asarray(cur["voc_stage_start"], jnp.float32)
        start = jnp.where(start > p0, p0 + (start - p0) * old_length / new_length, start)
        cur["voc_stage_start"] = start.astype(jnp.asarray(curriculum["voc_stage_start"]).dtype)
    return cur


@dataclasses.dataclass(frozen=True)
class VocSchedule:
    """The shape of a VOC schedule as a function of the plan (fractions of the planned env steps).

    Attributes:
      scales: `(S,)` the VOC scale of each stage, starting at stage 0.
      change_fractions: `(S - 1,)` increasing: stage i + 1 starts at `change_fractions[i]` of the plan.
      frame0_fractions, frame0_probs: `(F,)` from `frame0_fractions[i]` on, resets start at frame 0 with
        probability `frame0_probs[i]`.
    """

    scales: tuple[float, ...]
    change_fractions: tuple[float, ...]
    frame0_fractions: tuple[float, ...]
    frame0_probs: tuple[float, ...]

    def __post_init__(self) -> None:  # validation only, nothing is overwritten
        if len(self.change_fractions) != len(self.scales) - 1 or len(self.scales) < 1:
            raise ValueError(f"VocSchedule: {len(self.scales)} scales need {len(self.scales) - 1} change fractions, got {len(self.change_fractions)}")
        if any(b <= a for a, b in zip(self.change_fractions, self.change_fractions[1:])) or any(f <= 0 for f in self.change_fractions):
            raise ValueError(f"VocSchedule.change_fractions {self.change_fractions}: expected positive and increasing")
        if len(self.frame0_fractions) != len(self.frame0_probs) or list(self.frame0_fractions) != sorted(self.frame0_fractions):
            raise ValueError(f"VocSchedule: frame0_fractions {self.frame0_fractions} must be sorted and pair with frame0_probs {self.frame0_probs}")

    def durations(self) -> tuple[float, ...]:
        """`(S - 1,)` minimum length of stages 0..S-2 as fractions of the plan (the last stage lasts forever)."""
        c = self.change_fractions
        return tuple(b - a for a, b in zip((0.0,) + c[:-1], c))


def sharpa_voc_schedule(late_fraction: float = 0.2, late_frame0_prob: float = 0.5) -> VocSchedule:
    """The published VOC schedule (`wbm.sim.voc`: 1.0 until 34M of 250M, ..., 0 from 138M) as fractions."""
    return VocSchedule(
        scales=VOC_SCALES,
        change_fractions=tuple(s / VOC_RUN_STEPS_M for s in VOC_SCALE_STEPS_M[1:]),  # the first point sets 1.0 again
        frame0_fractions=(1.0 - late_fraction,),
        frame0_probs=(late_frame0_prob,),
    )


def g1_voc_schedule(cfg) -> VocSchedule:
    """The G1 schedule of a `G1ResidualConfig` (defaults: the release's, `g1_config.G1_VOC_*`)."""
    return VocSchedule(cfg.voc_scales, cfg.voc_change_fractions, cfg.frame0_fractions, cfg.frame0_probs)


@dataclasses.dataclass(frozen=True)
class ResidualCurriculum:
    """See the module docstring."""

    voc: VocCurriculum
    """The gate's settings (metric, rates, tolerances, `gate`); its `total_env_steps` is unused."""
    schedule: VocSchedule = dataclasses.field(default_factory=sharpa_voc_schedule)
    max_hold: float = 2.0
    """Longest hold of a gated stage, in multiples of its scheduled length."""

    def __call__(self, curriculum: Mapping[str, Any], info: CurriculumInfo) -> dict[str, Any]:
        progress = schedule_progress(curriculum, info.env_steps)
        out = dict(curriculum)
        g = self.voc
        if g.gate:
            if g.metric not in info.metrics:
                raise KeyError(f"ResidualCurriculum: the gate metric {g.metric!r} is not a metric; have {sorted(info.metrics)}")
            fast, slow, count = converged_update(
                curriculum["voc_metric_fast"], curriculum["voc_metric_slow"], curriculum["voc_metric_count"],
                jnp.asarray(info.metrics[g.metric], jnp.float32), g.fast_rate, g.slow_rate,
            )
            converged = is_converged(fast, slow, count, g.min_updates, g.rel_tol, g.abs_tol)
            out.update(voc_metric_fast=fast, voc_metric_slow=slow, voc_metric_count=count.astype(jnp.int32))
        else:
            converged = jnp.asarray(True)
        scales = jnp.asarray(self.schedule.scales, jnp.float32)  # (S,)
        last = len(self.schedule.scales) - 1
        durations = self.schedule.durations()
        prev_stage, prev_start = curriculum["voc_stage"], curriculum["voc_stage_start"]
        if g.gate:
            # Durations count from each stage's actual start, so a held stage shifts every later one.
            stage, start = voc_stage_advance(prev_stage, prev_start, progress, durations, converged)
            dur = jnp.asarray((*durations, jnp.inf), jnp.float32)[jnp.minimum(stage, last)]
            held = (stage == prev_stage) & (stage < last) & (progress - prev_start >= self.max_hold * dur)
            stage = jnp.where(held, stage + 1, stage).astype(jnp.int32)
            start = jnp.where(held, progress, start)
        else:
            # A fixed schedule: the stage is the number of change points passed, never counted from a late
            # iteration (which would add up to one iteration's lag per stage); it never goes back.
            passed = jnp.sum(progress >= jnp.asarray(self.schedule.change_fractions, jnp.float32)).astype(jnp.int32)
            stage = jnp.maximum(jnp.asarray(prev_stage, jnp.int32), passed)
            start = jnp.where(stage != prev_stage, progress, prev_start)
        out["voc_stage"] = stage
        out["voc_stage_start"] = start
        out["voc_scale"] = scales[jnp.minimum(stage, last)]
        out["progress"] = progress
        prob = jnp.asarray(0.0, jnp.float32)
        for fraction, p in zip(self.schedule.frame0_fractions, self.schedule.frame0_probs):  # sorted: the last reached wins
            prob = jnp.where(progress >= fraction, jnp.float32(p), prob)
        out["frame0_prob"] = prob.astype(jnp.float32)
        return out


def residual_curriculum(cfg) -> ResidualCurriculum:
    """The curriculum of a task config (gate settings from its `voc_*` fields; the G1's schedule from its own)."""
    g1 = isinstance(cfg, G1ResidualConfig)
    return ResidualCurriculum(
        voc=VocCurriculum(
            total_env_steps=1.0,
            metric=GATE_METRIC,
            fast_rate=cfg.voc_fast_rate,
            slow_rate=cfg.voc_slow_rate,
            rel_tol=cfg.voc_rel_tol,
            abs_tol=cfg.voc_abs_tol,
            min_updates=cfg.voc_min_updates,
            gate=cfg.voc_gate if g1 else True,
        ),
        schedule=g1_voc_schedule(cfg) if g1 else sharpa_voc_schedule(cfg.late_fraction, cfg.late_frame0_prob),
        max_hold=cfg.voc_max_hold,
    )


def task_curriculum(weights) -> dict[str, Any]:
    """The curriculum a residual env starts from: VOC schedule state, the reward weights (`w/*`) and the
    run/eval switches, all scalars (`weights`: a `RewardWeights` or `G1RewardWeights`)."""
    cur = dict(VocCurriculum.initial())
    cur.update({k: jnp.asarray(v, jnp.float32) for k, v in weights_to_dict(weights).items()})
    cur.update(
        plan_env_steps=jnp.asarray(1.0, jnp.float32),  # planned env steps of the run (set by the trainer)
        progress=jnp.asarray(0.0, jnp.float32),  # env steps / plan (anchored at the last resume: `schedule_progress`)
        **{k: jnp.asarray(v, jnp.float32) for k, v in PROGRESS_ANCHOR_DEFAULTS.items()},  # (p0, s0): fresh run
        frame0_prob=jnp.asarray(0.0, jnp.float32),  # chance that a reset starts at frame 0
        eval_mode=jnp.asarray(0.0, jnp.float32),  # 1: evaluation episodes (frame 0, no VOC, no deviation terminations)
        init_object_noise=jnp.asarray(0.0, jnp.float32),  # m: uniform xy offset of the objects at a reset
    )
    return cur


def evaluation_curriculum(curriculum: Mapping[str, Any], init_object_noise: float = 0.0) -> dict[str, Any]:
    """`curriculum` switched to evaluation episodes (frame 0, VOC 0, no perturbations or deviation terminations)."""
    cur = dict(curriculum)
    cur["eval_mode"] = jnp.asarray(1.0, jnp.float32)
    cur["voc_scale"] = jnp.asarray(0.0, jnp.float32)
    cur["init_object_noise"] = jnp.asarray(init_object_noise, jnp.float32)
    return cur
