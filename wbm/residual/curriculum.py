"""The residual task's curriculum: the VOC schedule on a run's planned length, held for convergence.

`ResidualCurriculum` is a `wbm.rl` curriculum function (pure, jit-traceable):

* **VOC scale.** `wbm.sim.voc.VocCurriculum` (the published scales and change
  points, each decay held until the gate metric has converged) run in units of
  the *planned* env steps: it is called with `env_steps / plan_env_steps` and
  a schedule of length 1, so the plan is data (`curriculum["plan_env_steps"]`)
  that the trainer sets once it has measured the throughput, and nothing
  recompiles. The gate metric is the variant's own weighted contact reward
  (`env/contact_reward`): CWS for `cws`, the position term for `position`,
  nothing for `none` (a constant converges at once, so `none` follows the
  published schedule).
* **Hold limit (ours).** A stage held for convergence longer than
  `max_hold` times its scheduled length advances anyway, so a short run still
  reaches VOC 0 (`max_hold = inf` is the paper's rule).
* **Late training.** In the last `late_fraction` of the plan, `frame0_prob`
  is `late_frame0_prob` (the release: half the episodes start at frame 0 in
  the last ~50M of 250M steps).

Every other curriculum entry (the reward weights `w/*`, `eval_mode`, ...)
passes through unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp

from wbm.rl.curriculum import CurriculumInfo
from wbm.sim.voc import VOC_SCALES, VocCurriculum, voc_stage_durations

GATE_METRIC = "env/contact_reward"


@dataclasses.dataclass(frozen=True)
class ResidualCurriculum:
    """See the module docstring."""

    voc: VocCurriculum
    """The gated schedule, with `total_env_steps=1.0` (it sees normalized progress)."""
    max_hold: float = 2.0
    """Longest hold of a stage, in multiples of its scheduled length."""
    late_fraction: float = 0.2
    late_frame0_prob: float = 0.5

    def __call__(self, curriculum: Mapping[str, Any], info: CurriculumInfo) -> dict[str, Any]:
        plan = jnp.maximum(jnp.asarray(curriculum["plan_env_steps"], jnp.float32), 1.0)
        progress = jnp.asarray(info.env_steps, jnp.float32) / plan
        out = self.voc(curriculum, CurriculumInfo(info.iteration, progress, info.metrics))
        durations = jnp.asarray((*voc_stage_durations(1.0), jnp.inf), jnp.float32)  # (9,): the last stage never ends
        last = len(VOC_SCALES) - 1
        stage = out["voc_stage"]
        held = (
            (stage == curriculum["voc_stage"])
            & (stage < last)
            & (progress - curriculum["voc_stage_start"] >= self.max_hold * durations[jnp.minimum(stage, last)])
        )
        stage = jnp.where(held, stage + 1, stage).astype(jnp.int32)
        out["voc_stage"] = stage
        out["voc_stage_start"] = jnp.where(held, progress, out["voc_stage_start"])
        out["voc_scale"] = jnp.asarray(VOC_SCALES, jnp.float32)[stage]
        out["progress"] = progress
        out["frame0_prob"] = jnp.where(progress >= 1.0 - self.late_fraction, self.late_frame0_prob, 0.0).astype(jnp.float32)
        return out


def residual_curriculum(cfg) -> ResidualCurriculum:
    """The curriculum of a `SharpaResidualConfig` (gate settings from its `voc_*` fields)."""
    return ResidualCurriculum(
        voc=VocCurriculum(
            total_env_steps=1.0,
            metric=GATE_METRIC,
            fast_rate=cfg.voc_fast_rate,
            slow_rate=cfg.voc_slow_rate,
            rel_tol=cfg.voc_rel_tol,
            abs_tol=cfg.voc_abs_tol,
            min_updates=cfg.voc_min_updates,
        ),
        max_hold=cfg.voc_max_hold,
        late_fraction=cfg.late_fraction,
        late_frame0_prob=cfg.late_frame0_prob,
    )


def task_curriculum(weights) -> dict[str, Any]:
    """The curriculum a residual env starts from: VOC schedule state, the reward weights (`w/*`) and the
    run/eval switches, all scalars (`weights`: a `RewardWeights` or `G1RewardWeights`)."""
    from wbm.residual.config import weights_to_dict

    cur = dict(VocCurriculum.initial())
    cur.update({k: jnp.asarray(v, jnp.float32) for k, v in weights_to_dict(weights).items()})
    cur.update(
        plan_env_steps=jnp.asarray(1.0, jnp.float32),  # planned env steps of the run (set by the trainer)
        progress=jnp.asarray(0.0, jnp.float32),  # env steps / plan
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
