"""Curricula: env parameters that the training loop changes between iterations.

Mechanism. Every env `State` carries a `curriculum` pytree of scalars whose
structure and defaults come from the env's `reset` (e.g.
`{"voc_scale": 1.0, "voc_stage": 0, "voc_stage_start": 0.0}`). The train
state holds one unbatched copy. Before each rollout the loop writes it into
all envs; `autoreset_step` keeps it through resets; the env reads it in
`step`/`reset`. After each iteration the loop calls

    curriculum = curriculum_fn(curriculum, CurriculumInfo(...))

a pure, jit-traceable function of the current curriculum, the number of
completed iterations, the env steps so far and this iteration's metrics (the
same dict `progress_fn` receives, as scalar arrays). Everything is traced
data, so nothing recompiles; the curriculum is saved in checkpoints and
resumes exactly. The env may keep bookkeeping entries (stage counters) in the
pytree and ignore them.

`StagedSchedule` is the curriculum of CHORD's virtual object controller: a
value stepped through a table, each stage held for a minimum number of env
steps and, optionally, until a metric (e.g. a reward term) has reached a
threshold ("the CWS reward must converge before the VOC decays").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp

from wbm.rl.checkpoint import tree_path_name


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CurriculumInfo:
    """What a curriculum function sees after an iteration.

    Attributes:
      iteration: `()` int32, iterations completed (1 after the first).
      env_steps: `()` float32, env steps completed (iteration x num_envs x num_steps).
      metrics: `dict[str, ()]` this iteration's metrics (`env/<name>`, `episode/return`, ...).
      rollout_metrics: `dict[str, (T, N)]` the env's per-step, per-env metrics of this
        iteration's rollout, before averaging (env metric names, no `env/` prefix), for
        curricula that need statistics an average destroys, e.g. failure counts per
        motion segment (`wbm.tracker.sampling`). Empty when the caller has none.
    """

    iteration: jax.Array
    env_steps: jax.Array
    metrics: dict[str, jax.Array]
    rollout_metrics: dict[str, jax.Array] = dataclasses.field(default_factory=dict)


CurriculumFn = Callable[[Any, CurriculumInfo], Any]


def end_of_iteration(
    curriculum: Any,
    curriculum_fn: CurriculumFn | None,
    iteration: jax.Array,
    steps_per_iteration: int,
    metrics: dict[str, jax.Array],
    rollout_metrics: dict[str, jax.Array],
) -> Any:
    """What every learner does with the curriculum after an iteration (`iteration` counts it).

    Logs each scalar entry as `metrics["curriculum/<name>"]` (in place; array entries such as per-segment
    sampling tables are not logged) and returns the next curriculum: `curriculum_fn`'s, cast to the
    current dtypes, or the same one without a function.
    """
    for path, value in jax.tree_util.tree_flatten_with_path(curriculum)[0]:
        if jnp.ndim(value) == 0:
            metrics[f"curriculum/{tree_path_name(path)}"] = jnp.asarray(value, jnp.float32)
    if curriculum_fn is None:
        return curriculum
    env_steps = iteration.astype(jnp.float32) * float(steps_per_iteration)
    nxt = curriculum_fn(curriculum, CurriculumInfo(iteration, env_steps, metrics, rollout_metrics=rollout_metrics))
    return jax.tree_util.tree_map(lambda n, o: jnp.asarray(n, o.dtype), nxt, curriculum)


@dataclasses.dataclass(frozen=True)
class StagedSchedule:
    """A value stepped through `values`, gated by env steps and optionally a metric.

    Stage `i` (value `values[i]`) lasts at least `stage_env_steps[i]` env steps
    counted from its start; it then advances when `gate_metric` (if set) is
    >= `gate_threshold` in the iteration just finished; otherwise it holds, and
    the later stages shift with it. The last stage lasts forever. At most one
    stage advances per iteration.

    The env's curriculum must contain the three entries `value_key` (float),
    `stage_key` (int32) and `stage_key + "_start"` (float, env steps); use
    `initial()` for their starting values.
    """

    values: tuple[float, ...]
    """Value of each stage, e.g. VOC scales (1.0, 0.75, ..., 0)."""
    stage_env_steps: tuple[float, ...]
    """Minimum env steps spent in each stage but the last (len(values) - 1 entries)."""
    value_key: str = "voc_scale"
    """Curriculum entry that holds the value."""
    stage_key: str = "voc_stage"
    """Curriculum entry that holds the stage index; `<stage_key>_start` holds its start."""
    gate_metric: str | None = None
    """Metric that must reach `gate_threshold` before a stage advances (None: time only)."""
    gate_threshold: float = 0.0
    """Threshold on `gate_metric`."""

    @classmethod
    def from_boundaries(cls, values: tuple[float, ...], boundaries: tuple[float, ...], **kw: Any) -> StagedSchedule:
        """Stages that start at absolute env steps `boundaries` (len(values) - 1) when never held back."""
        starts = (0.0, *boundaries)
        durations = tuple(b - a for a, b in zip(starts[:-1], starts[1:]))
        return cls(values=tuple(values), stage_env_steps=durations, **kw)

    @property
    def start_key(self) -> str:
        return self.stage_key + "_start"

    def initial(self) -> dict[str, jax.Array]:
        """Curriculum entries at the start of training (stage 0)."""
        return {
            self.value_key: jnp.asarray(self.values[0], jnp.float32),
            self.stage_key: jnp.asarray(0, jnp.int32),
            self.start_key: jnp.asarray(0.0, jnp.float32),
        }

    def __call__(self, curriculum: Mapping[str, Any], info: CurriculumInfo) -> dict[str, Any]:
        if len(self.stage_env_steps) != len(self.values) - 1:
            raise ValueError(
                f"StagedSchedule.stage_env_steps has {len(self.stage_env_steps)} entries; expected "
                f"len(values) - 1 = {len(self.values) - 1}"
            )
        missing = [k for k in (self.value_key, self.stage_key, self.start_key) if k not in curriculum]
        if missing:
            raise KeyError(
                f"StagedSchedule: the env's curriculum {sorted(curriculum)} lacks {missing}; "
                f"merge StagedSchedule.initial() into the curriculum its reset returns"
            )
        if self.gate_metric is not None and self.gate_metric not in info.metrics:
            raise KeyError(f"StagedSchedule.gate_metric {self.gate_metric!r} is not a metric; have {sorted(info.metrics)}")
        stage = curriculum[self.stage_key]
        start = curriculum[self.start_key]
        last = len(self.values) - 1
        durations = jnp.asarray((*self.stage_env_steps, 0.0), jnp.float32)
        ready = (stage < last) & (info.env_steps - start >= durations[jnp.minimum(stage, last)])
        if self.gate_metric is not None:
            ready = ready & (info.metrics[self.gate_metric] >= self.gate_threshold)
        new_stage = jnp.where(ready, stage + 1, stage).astype(stage.dtype)
        out = dict(curriculum)
        out[self.stage_key] = new_stage
        out[self.start_key] = jnp.where(ready, info.env_steps, start).astype(start.dtype)
        out[self.value_key] = jnp.asarray(self.values, jnp.float32)[new_stage].astype(curriculum[self.value_key].dtype)
        return out
