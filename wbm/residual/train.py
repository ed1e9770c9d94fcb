"""Training of residual policies: contact-reward variants x seeds side by side in one compiled program.

A *variant* is a contact-reward choice and a seed (`Variant("cws", 0)` is run
`cws_s0`). The task is either residual task (`wbm.residual.tasks`: the
bimanual Sharpa or the G1 + Dex3 on the frozen tracker; the config's type
picks it). All variants of a run share one env (one demo, one compiled
physics step); they differ only in data: the reward weights in their
curriculum (`wbm.residual.config.weights_to_dict`) and their PRNG key. With
several variants the learner's iteration is `jax.vmap`ped over
(train state); with one, it runs unbatched (the plain single-variant path).
The learner is the config's (`wbm.rl.learner`): FlashSAC (`wbm.residual.learners.flashsac_recipe`,
the default of `wbm train residual`) or PPO (`residual_ppo_config`, the baseline);
everything below is the same for both.
Either way `train_variants` drives it from the host:

* **Wall-clock budget.** With `max_minutes`, the run measures one iteration
  after the compile, plans the number of iterations that fit (keeping
  `reserve_s` for the final evaluation and checkpoint) and writes the planned
  env steps into every variant's curriculum (`plan_env_steps`), which scales
  the VOC schedule (`wbm.residual.curriculum`). Until then the plan is
  provisional (host state, not a value of the float32 curriculum). A plan that
  the rate measured since would not finish by the deadline shrinks to what fits
  (one timed iteration can be optimistic), and the schedule continues from
  where it stands over what is left (anchored as at a resume, below), so it
  runs its course inside the budget. A fixed plan (`total_env_steps` or `max_iterations`) skips
  the measurement.
* **Resuming under a budget.** A budgeted call that resumes plans again:
  plan = the iterations done + what fits this call's budget (so rerunning a
  budgeted command trains for its budget again). The schedule continues from
  where it stopped: the curriculum anchors its progress at the resume (the
  progress p0 reached at the env steps s0 done, `progress_anchor` and
  `progress_anchor_env_steps`), so progress is continuous and never goes back,
  and the rest of it (p0 -> 1: the VOC stages still to come, the frame-0
  starts) runs over the new plan (`wbm.residual.curriculum.schedule_progress`);
  the VOC stage and its start (progress units) stay. Until this call's first
  timed iteration the saved plan and anchor run on. A fixed plan that differs
  from the saved one is applied the same way; a checkpoint from before the
  anchor loads with the anchor (0, 0), its progress env steps / plan.
* **Small checkpoints.** One `wbm.rl` checkpoint per variant
  (`<out>/<run>/checkpoints/iter_*`: policy, optimizer, normalizer, key,
  counters, curriculum) **without the env states** (thousands of MJX states
  are hundreds of MB) and without FlashSAC's replay buffer. A resumed run
  restarts its envs from fresh resets (a new episode for every env), refills
  the buffer through the warm-up and continues the same plan; the policy,
  optimizer and curriculum continue exactly.
* **Logs.** `<out>/<run>/progress.csv` (one row per iteration; `eval/*`
  rows after each evaluation) and `curves.png` (drawn at checkpoints; a
  missing matplotlib only skips the PNG, `plot_csv` redraws it later).
* **Evaluation.** Every `eval_minutes` and at the end: `eval_episodes`
  episodes per variant in MJX from frame 0 with VOC 0
  (`wbm.residual.evaluate`), summarized by `wbm.residual.metrics`; the final
  one goes to `<out>/results.json` and `<out>/results.md` with the env count,
  env steps and device-minutes (GPU or CPU) per run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import pathlib
import shutil
import signal
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wbm.fileio import atomic_path, atomic_write_text
from wbm.residual.config import CONTACT_VARIANTS, EVAL_OBJECT_NOISE, weights_to_dict
from wbm.residual.curriculum import PROGRESS_ANCHOR_DEFAULTS, replanned_curriculum, residual_curriculum
from wbm.residual.evaluate import (
    make_mjx_eval,
    summarize_trajectory,
    surface_points,
    trajectory_from_arrays,
    write_summary,
)
from wbm.residual.tasks import (
    ResidualTask,
    TaskConfig,
    build_task,
    check_trained_tracker,
    task_config_to_dict,
    tracker_fingerprint,
    variant_config,
)
from wbm.rl.checkpoint import (
    RUN_CHECKPOINTS,
    CheckpointError,
    checkpoint_name,
    header_config,
    latest_checkpoint,
    learner_config_to_dict,
    load_train_state,
    mean_action,
    prune_checkpoints,
    read_header,
    save_checkpoint,
)
from wbm.rl.env import check_env
from wbm.rl.flashsac import FlashSACState, buffer_bytes, device_memory_bytes, replanned_lr
from wbm.rl.flashsac_config import FlashSACConfig
from wbm.rl.learner import LearnerConfig, algo_name, fill_fresh, init_train_state, train_iteration, unsaved_fields, validate
from wbm.rl.progress import TrainingLogger, plot_rows, plot_runs, read_csv_rows
from wbm.terminal import IterationBar, console as make_console

TrainState = Any  # wbm.rl.ppo.TrainState or wbm.rl.flashsac.FlashSACState

PROVISIONAL_PLAN = 1e12  # env steps a fresh budgeted run starts with: progress ~0 until the trainer has measured the
# throughput. Never compared with: the curriculum stores it as float32 (999,999,995,904), which once hid
# that a budgeted run had never planned (VOC 1 for a whole GPU run, 2026-12-23).
OLD_CHECKPOINT_DEFAULTS = {f"curriculum/{k}": v for k, v in PROGRESS_ANCHOR_DEFAULTS.items()}
"""Tensors a checkpoint written before the progress anchor lacks (filled on load: its progress was env steps /
plan, the anchor (0, 0))."""
PLOT_KEYS = (  # keys no row has are skipped (each task logs its own reward terms)
    "episode/return",
    "episode/length",
    "episode/terminated_frac",
    "reward/step",
    "env/reward/object_pos",
    "env/reward/object_rot",
    "env/reward/relative",
    "env/reward/wrist_pos",
    "env/reward/fingers",
    "env/reward/body",  # G1
    "env/reward/palm_pos",  # G1
    "env/reward/pelvis_pos",  # G1
    "env/reward/progress",  # G1
    "env/reward/cws",
    "env/reward/force_closure",
    "env/reward/position",
    "env/reward/termination",
    "env/contact/cws",
    "env/contact/missed",
    "env/contact/unintended",
    "env/contact/force_closure",
    "env/contact/position",
    "env/contacts/left",  # G1: Dex3 links touching an object, per hand
    "env/contacts/right",
    "env/residual/body",  # G1: RMS residual, rad
    "env/residual/fingers",
    "env/err/object_pos",
    "env/err/object_rot",
    "env/err/wrist_pos",
    "env/object/lift",  # G1: object height above its start, m
    "env/termination/palm",  # G1
    "env/termination/object",  # G1
    "curriculum/voc_scale",
    "curriculum/progress",
    "curriculum/frame0_prob",
    "policy/std",
    "loss/value",
    "loss/critic",
    "value/q_mean",
    "policy/entropy",
    "sac/alpha",
    "replay/size",
    "time/updates_per_s",
    "eval/task_success",
    "eval/completion_ratio",
    "eval/add_auc",
    "eval/mp_sr",
)


@dataclasses.dataclass(frozen=True)
class Variant:
    """A contact-reward choice and a seed."""

    contact_reward: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.contact_reward}_s{self.seed}"


def variant_grid(contact_rewards: Sequence[str], seeds: Sequence[int]) -> tuple[Variant, ...]:
    """Every (contact reward, seed) pair, contact reward major."""
    for c in contact_rewards:
        if c not in CONTACT_VARIANTS:
            raise ValueError(f"contact reward {c!r} is not one of {CONTACT_VARIANTS}")
    if len(set(contact_rewards)) != len(contact_rewards) or len(set(seeds)) != len(seeds):
        raise ValueError(f"variants {list(contact_rewards)} x seeds {list(seeds)} repeat an entry")
    return tuple(Variant(c, int(s)) for c in contact_rewards for s in seeds)


def variant_task(task: TaskConfig, variant: Variant) -> TaskConfig:
    """The task config of one variant (its contact reward and weights)."""
    return variant_config(task, variant.contact_reward)


def variant_curriculum(env: ResidualTask, task: TaskConfig, variant: Variant, plan: float) -> dict[str, jax.Array]:
    """The env's default curriculum with the variant's weights and the planned env steps."""
    cur = dict(env.default_curriculum())
    for k, v in weights_to_dict(variant_task(task, variant).weights).items():
        cur[k] = jnp.asarray(v, jnp.float32)
    cur["plan_env_steps"] = jnp.asarray(plan, jnp.float32)
    return cur


# ---------------------------------------------------------------------------
# Device functions
# ---------------------------------------------------------------------------


def _stack(trees: Sequence[Any]) -> Any:
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def _index(tree: Any, i: int) -> Any:
    return jax.tree_util.tree_map(lambda x: x[i], tree)


CompilerOptions = tuple[tuple[str, Any], ...]
"""XLA compile options as sorted (name, value) pairs (hashable: a key of `variant_trainer`'s cache)."""


class VariantTrainer:
    """Jitted init and iteration of V variants; batched leaves have a leading `(V,)` on the host side.

    With V = 1 the compiled programs are the plain, unbatched ones (the host adds
    and removes the axis); with V > 1 they are `jax.vmap`ped over variants.
    """

    def __init__(
        self,
        config: LearnerConfig,
        env: ResidualTask,
        curriculum_fn: Callable,
        num_variants: int,
        compiler_options: CompilerOptions = (),
    ):
        """`compiler_options`: XLA options of the init and iteration compiles (`jax.jit`'s), as (name, value) pairs;
        () for XLA's defaults."""
        validate(config)
        self.config = config
        self.env = env
        self.num_variants = int(num_variants)

        def init(key, curriculum):
            ts = init_train_state(config, env, key)
            merged = {k: jnp.asarray(curriculum[k], v.dtype) for k, v in ts.curriculum.items()}
            return dataclasses.replace(ts, curriculum=merged)

        def iterate(ts):
            return train_iteration(config, env, ts, None, curriculum_fn)

        donate = (0,) if jax.default_backend() != "cpu" else ()
        jit = functools.partial(jax.jit, compiler_options=dict(compiler_options) or None)
        if self.num_variants > 1:
            self._init = jit(jax.vmap(init))
            self._iterate = jit(jax.vmap(iterate), donate_argnums=donate)
        else:
            add = lambda t: jax.tree_util.tree_map(lambda x: x[None], t)  # noqa: E731
            self._init = jit(lambda k, c: add(init(k[0], _index(c, 0))))
            self._iterate = jit(lambda ts: add(iterate(_index(ts, 0))), donate_argnums=donate)

        # Both kept for the trainer's life: a second `train_variants` call on it (a resume in the same process)
        # traces nothing again. A new trace of the same program need not give the same module: jax's tracing
        # cache (an LRU of 2,048 (function, argument types) entries shared by the process) hands back the jaxprs
        # of an earlier trace with their inner jaxprs, and lowering merges private functions by jaxpr identity,
        # so a retrace after other programs can hold an extra private function (a second `_where`) and miss
        # the persistent compilation cache (docs/benchmarks.md, "Issue 31, fourth pass").
        self._shapes: dict[Any, TrainState] = {}
        self._iterate_aot = None
        self._iterate_signature = None

    def init(self, keys: jax.Array, curricula: dict[str, jax.Array]) -> TrainState:
        """Train states `(V, ...)` from keys `(V, 2)` and curricula with `(V,)` leaves."""
        return self._init(keys, curricula)

    def state_shapes(self, keys: jax.Array, curricula: dict[str, jax.Array]) -> TrainState:
        """The abstract train state (`jax.eval_shape` of `init`; traced once per argument types)."""
        signature = _abstract_signature((keys, curricula))
        if signature not in self._shapes:
            self._shapes[signature] = jax.eval_shape(self._init, keys, curricula)
        return self._shapes[signature]

    def lower_iterate(self, shapes: TrainState) -> Callable[[], None]:
        """Trace and lower the iteration for states of `shapes` in this thread; returns its XLA compile, to run in
        another (it releases the GIL) while `init` compiles. Nothing is lowered, and the compile does nothing,
        when the iteration is compiled for these shapes already."""
        signature = _abstract_signature(shapes)
        if self._iterate_aot is not None and self._iterate_signature == signature:
            return lambda: None
        lowered = self._iterate.lower(shapes)

        def compile_lowered() -> None:
            self._iterate_aot = lowered.compile()
            self._iterate_signature = signature

        return compile_lowered

    def iterate(self, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        """One learner iteration of every variant; metrics `(V,)` each."""
        fn = self._iterate if self._iterate_aot is None else self._iterate_aot
        return fn(ts)


def _abstract_signature(tree: Any) -> tuple:
    """(tree structure, (shape, dtype) of every leaf): what a jitted program's compile depends on here."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((tuple(np.shape(x)), str(x.dtype)) for x in leaves)


def _unbatched(shapes: Any) -> Any:
    """The abstract state of one variant: `shapes` without the leading `(V,)` axis of every leaf."""
    return jax.tree_util.tree_map(lambda s: jax.ShapeDtypeStruct(s.shape[1:], s.dtype), shapes)


# The config fields that name the files a task reads; a demo's retargeted hands lie beside it (`<demo stem>.*`).
TASK_INPUT_FIELDS = ("demo", "plan", "tracker", "tracker_command")


def task_input_stamps(task: TaskConfig) -> tuple[tuple[str, int, int], ...]:
    """(path, size, mtime ns) of every file the env of `task` reads (a folder: every file under it)."""
    stamps = []
    for name in TASK_INPUT_FIELDS:
        value = getattr(task, name, None)
        if value is None:
            continue
        path = pathlib.Path(value)
        if path.is_dir():
            files = [f for f in path.rglob("*") if f.is_file()]
        else:
            stem = path.name.split(".", 1)[0]
            files = [f for f in path.parent.glob("*") if f.name.split(".", 1)[0] == stem and f.is_file()]
        for f in sorted(files):
            st = f.stat()
            stamps.append((str(f.resolve()), st.st_size, st.st_mtime_ns))
    return tuple(stamps)


@functools.lru_cache(maxsize=2)
def _stamped_task_env(task: TaskConfig, stamps: tuple) -> ResidualTask:
    return build_task(task)


def task_env(task: TaskConfig) -> ResidualTask:
    """The env of `task`: the same object again for an equal config whose input files are unchanged, so that a
    resume or a second run in the same process finds its compiled programs (`variant_trainer`, `make_eval_fn`)."""
    return _stamped_task_env(task, task_input_stamps(task))


@functools.lru_cache(maxsize=4)
def _checked_env(env: ResidualTask) -> tuple[dict[str, int], int]:
    """`check_env` once per env object: its three traces (reset, step, reset) took 27-47 s wall for the G1 on the
    shared 2-core CPU (docs/benchmarks.md, "Issue 31, fourth pass")."""
    return check_env(env)


@functools.lru_cache(maxsize=4)
def variant_trainer(
    config: LearnerConfig,
    env: ResidualTask,
    curriculum_fn: Callable,
    num_variants: int,
    compiler_options: CompilerOptions = (),
) -> VariantTrainer:
    """A `VariantTrainer`, reused for the same (config, env, curriculum, V, compiler options): a resume in the
    same process (or a second run on the same env) does not compile again."""
    return VariantTrainer(config, env, curriculum_fn, num_variants, compiler_options)


@functools.lru_cache(maxsize=4)
def make_eval_fn(env: ResidualTask, config: LearnerConfig, num_episodes: int, num_steps: int | None, num_variants: int):
    """Jitted MJX evaluation of V variants: `(params, normalizer, keys, curricula) -> arrays (V, E, T, ...)`."""
    run = make_mjx_eval(env, lambda p, n, o: mean_action(config, p, n, o), num_episodes, num_steps)
    return jax.jit(jax.vmap(run))


# ---------------------------------------------------------------------------
# Logging
# ---------------------------------------------------------------------------


def plot_csv(csv_path: str | os.PathLike, png_path: str | os.PathLike | None = None, keys: Sequence[str] = PLOT_KEYS) -> pathlib.Path:
    """Redraw the curves of a run from its CSV (e.g. on a CPU machine after a GPU run without matplotlib)."""
    csv_path = pathlib.Path(csv_path)
    png = csv_path.with_name("curves.png") if png_path is None else pathlib.Path(png_path)
    if not plot_rows(read_csv_rows(csv_path), keys, png):
        raise RuntimeError("plot_csv: matplotlib is not installed")
    return png


def plot_variants(csv_paths: Sequence[str | os.PathLike], png_path: str | os.PathLike, keys: Sequence[str] = PLOT_KEYS) -> pathlib.Path:
    """The runs' curves on one plot (a line per run, labelled with its folder's name), from their CSVs."""
    runs = {pathlib.Path(c).parent.name: read_csv_rows(c) for c in csv_paths}
    if not plot_runs(runs, keys, png_path):
        raise RuntimeError("plot_variants: matplotlib is not installed")
    return pathlib.Path(png_path)


def run_logger(run_dir, total_env_steps: int) -> TrainingLogger:
    """A run's `TrainingLogger`: CSV and `PLOT_KEYS` curves, no bar of its own, redrawn at checkpoints only."""
    return TrainingLogger(run_dir, total_env_steps, plot_interval_s=None, progress_bar=False, plot_keys=PLOT_KEYS)


# ---------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """What `train_variants` runs."""

    task: TaskConfig
    learner: LearnerConfig
    """The learner's config: `PPOConfig` or `FlashSACConfig`."""
    variants: tuple[Variant, ...]
    out: str
    max_minutes: float | None = None
    """Wall-clock budget of this invocation (s counted from the call, compile included)."""
    total_env_steps: int | None = None
    """Fixed plan: env steps per variant (overrides the budget's plan)."""
    max_iterations: int | None = None
    """Fixed plan in iterations (when `total_env_steps` is None)."""
    reserve_s: float = 60.0
    """Seconds of the budget kept for the final evaluation (its compile, if not done yet) and checkpoint."""
    checkpoint_minutes: float = 2.0
    eval_minutes: float | None = None
    """Periodic evaluation interval; None: only the final one."""
    eval_episodes: int = 16
    eval_steps: int | None = None
    """Cap on the evaluation episode length (control steps); None: the whole reference."""
    eval_object_noise: float = EVAL_OBJECT_NOISE
    """m: uniform x/y offset of the objects at the start of each evaluation episode (0, the release's protocol:
    the objects start at the reference and the deterministic episodes repeat one rollout)."""
    final_eval: bool = True
    resume: bool = True
    keep_checkpoints: int = 2
    replay_to_device: bool = False
    """FlashSAC: `learner.buffer_capacity` is a cap and each run's buffer takes what fits the device
    (`size_replay_to_device`); False: exactly `learner.buffer_capacity`, failing at start when it does not fit."""
    print_every_s: float = 20.0


def eval_line(variants, summaries, episodes: int, object_noise_m: float) -> str:
    """One line of an evaluation's results: per run, completion ratio, ADD-AUC and invalid frames, and the
    episode count and object noise they were measured with."""
    runs = "  ".join(
        f"{v.name} completion ratio {s['completion_ratio']:.2f} add-auc {s['add_auc']:.3f} invalid frames {s['invalid_frames']}"
        for v, s in zip(variants, summaries)
    )
    return f"{runs} ({episodes} episodes, objects shifted by up to {100 * object_noise_m:g} cm)"


def _status(iteration: int, planned: int | None, elapsed: float, variants, loggers) -> str:
    """One line per print: iteration, VOC scale and each run's return, CWS and object error."""
    nan = float("nan")
    r0 = loggers[0].rows[-1]
    parts = [f"it {iteration}/{planned or '?'} {elapsed / 60:.1f} min voc {r0.get('curriculum/voc_scale', nan):.3g}"]
    for v, lg in zip(variants, loggers):
        r = lg.rows[-1]
        parts.append(
            f"{v.name}: ret {r.get('episode/return', nan):.1f} len {r.get('episode/length', nan):.0f} "
            f"cws {r.get('env/contact/cws', nan):.2f} obj {100 * r.get('env/err/object_pos', nan):.1f} cm"
        )
    return " | ".join(parts)


def _eval_inputs(env: ResidualTask, run: RunConfig, curriculum: dict[str, Any]):
    """Keys `(V, 2)` and evaluation curricula `(V,)` (each run's own reward weights, for its reward metrics)."""
    ecur = dict(env.eval_curriculum(run.eval_object_noise))
    ecur = {k: jnp.broadcast_to(ecur[k], np.shape(curriculum[k])) for k in ecur}
    for k in curriculum:
        if k.startswith("w/"):
            ecur[k] = jnp.asarray(curriculum[k])
    keys = jnp.stack([jax.random.PRNGKey(10_000 + v.seed) for v in run.variants])
    return keys, ecur


def _lower_eval(env: ResidualTask, config: LearnerConfig, run: RunConfig, shapes: TrainState, num_variants: int):
    """The evaluation for train states of `shapes`, traced and lowered in this thread; returns its XLA compile
    (to run in another), which returns (AOT-compiled evaluation, seconds since the lowering began)."""
    t = time.monotonic()
    fn = make_eval_fn(env, config, run.eval_episodes, run.eval_steps, num_variants)
    keys, ecur = _eval_inputs(env, run, jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shapes.curriculum))
    lowered = fn.lower(shapes.params, shapes.normalizer, keys, ecur)
    return lambda: (lowered.compile(), time.monotonic() - t)


# Share of the device's memory (what JAX's allocator may hold: 75 % of the card by default, 59.4 GiB on an
# H100 80GB) that a run's V replay buffers may take; the rest holds the envs, networks and XLA's temporaries.
# Measured on an H100, 2 x / 3 x 2,048 envs (2026-12-23): Sharpa 3 x 1.3M fp32 transitions (34.5 GiB, 58 %)
# ran; G1 + Dex3 2 x 2.4M fp16 (20.5 GiB, 34.5 %) ran and 2 x 3M (25.6 GiB, 43 %) did not.
REPLAY_MEMORY_FRACTION = {"sharpa_bimanual": 0.6, "g1_dex3": 0.34}


def replay_memory_fraction(robot: str) -> float:
    """`REPLAY_MEMORY_FRACTION` of `robot` (0.6 for a robot without a measurement)."""
    return REPLAY_MEMORY_FRACTION.get(robot, 0.6)


def replay_capacity_that_fits(
    cfg: FlashSACConfig, obs_sizes, action_size: int, num_terms: int, num_variants: int, device_bytes: int, fraction: float
) -> int:
    """Transitions per run (a multiple of `cfg.num_envs`, as `init_buffer` keeps) whose `num_variants`
    buffers (`wbm.rl.flashsac.buffer_bytes`) take at most `fraction` of `device_bytes`; 0 when none fit."""
    n = cfg.num_envs
    one = buffer_bytes(dataclasses.replace(cfg, buffer_capacity=n), obs_sizes, action_size, num_terms)
    per_step = buffer_bytes(dataclasses.replace(cfg, buffer_capacity=2 * n), obs_sizes, action_size, num_terms) - one
    fixed = one - per_step  # the pointer and the size
    steps = int((fraction * device_bytes / num_variants - fixed) // per_step)
    return max(steps, 0) * n


def _replay_numbers(env: ResidualTask):
    """(device bytes or None, the robot's replay memory fraction, reward terms)."""
    return device_memory_bytes(), replay_memory_fraction(env.robot_name), len(getattr(env, "reward_terms", ()))


def size_replay_to_device(cfg: FlashSACConfig, obs_sizes, env: ResidualTask, num_variants: int) -> tuple[FlashSACConfig, str]:
    """`cfg` with each run's buffer sized to the device: what fits the robot's `REPLAY_MEMORY_FRACTION`
    shared by the `num_variants` runs, at most `cfg.buffer_capacity` (the recipe's); and a line saying so."""
    have, fraction, num_terms = _replay_numbers(env)
    cap = cfg.buffer_capacity // cfg.num_envs * cfg.num_envs
    if have is None:
        capacity, why = cap, "the device's memory is unknown: the recipe's"
    else:
        fits = replay_capacity_that_fits(cfg, obs_sizes, env.action_size, num_terms, num_variants, have, fraction)
        capacity = min(cap, fits)
        why = f"{'the recipe' if capacity == cap else 'what fits'}: {fraction:.0%} of the device's {have / 2**30:.1f} GiB for {num_variants} run(s), recipe {cap:,}"
    if capacity < (cfg.n_step + 1) * cfg.num_envs:
        raise ValueError(
            f"--replay-to-device: the device's {have / 2**30:.1f} GiB hold {capacity:,} transitions per run, under "
            f"n_step + 1 = {cfg.n_step + 1} steps of {cfg.num_envs:,} envs; use fewer --flashsac.num-envs or variants, or "
            f"--flashsac.replay-obs-dtype float16"
        )
    sized = dataclasses.replace(cfg, buffer_capacity=capacity)
    gib = buffer_bytes(sized, obs_sizes, env.action_size, num_terms) / 2**30
    return sized, f"replay buffer: {capacity:,} transitions per run ({gib:.1f} GiB each; {why})"


def replay_sized_run(run: "RunConfig", obs_sizes, env: ResidualTask) -> tuple["RunConfig", str | None]:
    """`run` with its FlashSAC buffers sized to the device when `run.replay_to_device` (and the line that
    says so), else `run` and None."""
    if not run.replay_to_device or algo_name(run.learner) != "flashsac":
        return run, None
    cfg, line = size_replay_to_device(run.learner, obs_sizes, env, len(run.variants))
    return dataclasses.replace(run, learner=cfg), line


def _check_replay_fits(cfg: LearnerConfig, obs_sizes, env: ResidualTask, num_variants: int) -> None:
    """A FlashSAC run whose buffers cannot fit fails here, naming the option, not minutes later in an allocation."""
    if algo_name(cfg) != "flashsac":
        return

    have, fraction, num_terms = _replay_numbers(env)
    need = num_variants * buffer_bytes(cfg, obs_sizes, env.action_size, num_terms)
    if have is not None and need > fraction * have:
        fits = replay_capacity_that_fits(cfg, obs_sizes, env.action_size, num_terms, num_variants, have, fraction)
        raise ValueError(
            f"--flashsac.buffer-capacity {cfg.buffer_capacity:,}: {num_variants} replay buffer(s) need {need / 2**30:.1f} GiB, "
            f"over {fraction:.0%} of this device's {have / 2**30:.1f} GiB; at most {fits:,} transitions per run fit "
            f"(--replay-to-device sizes it to the device, at most this)"
        )


@contextlib.contextmanager
def _interrupts_as_keyboard_interrupt():
    """SIGTERM (a scheduler's or `timeout`'s stop) behaves as Ctrl-C inside the block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _wait_interruptibly(future, poll_s: float = 0.2):
    """`future.result()`, waking up every `poll_s` so that a signal raises here instead of after the wait."""
    import concurrent.futures

    while True:
        try:
            return future.result(timeout=poll_s)
        except concurrent.futures.TimeoutError:
            continue


def _ts_without_envs(ts: TrainState) -> TrainState:
    """The state without what checkpoints leave out (the envs, FlashSAC's replay buffer)."""
    return dataclasses.replace(ts, **{f: None for f in unsaved_fields(ts)})


def _save_variants(run: RunConfig, trainer: VariantTrainer, ts: TrainState, obs_sizes, metas, action_size: int) -> list[pathlib.Path]:
    host = jax.device_get(_ts_without_envs(ts))
    paths = []
    for v, variant in enumerate(run.variants):
        root = pathlib.Path(run.out) / variant.name / RUN_CHECKPOINTS
        single = _index(host, v)
        path = root / checkpoint_name(int(single.iteration))
        save_checkpoint(
            path, run.learner, single, obs_sizes=obs_sizes, action_size=action_size, metadata=metas[v], include_env_state=False
        )
        prune_checkpoints(root, run.keep_checkpoints)
        paths.append(path)
    return paths


def _load_variants(run: RunConfig, trainer: VariantTrainer, keys, curricula, obs_sizes, env: ResidualTask) -> TrainState | None:
    """The stacked train states of every variant's latest checkpoint (envs fresh), or None when there are none."""
    latest = {v.name: latest_checkpoint(pathlib.Path(run.out) / v.name / RUN_CHECKPOINTS) for v in run.variants}
    found = {k: p for k, p in latest.items() if p is not None}
    if not found:
        return None
    if len(found) != len(latest):
        missing = sorted(set(latest) - set(found))
        raise CheckpointError(f"{run.out}: runs {sorted(found)} have checkpoints but {missing} do not; resume needs all or none")
    template = _unbatched(_ts_without_envs(trainer.state_shapes(keys, curricula)))  # no second trace of the init
    states, iterations = [], set()
    for name, path in found.items():
        header = read_header(path)
        saved = header_config(header, str(path / "config.json"))
        # The replay buffer is not checkpointed (a resume refills it), so its capacity may differ (another card).
        same = lambda c: {k: v for k, v in learner_config_to_dict(c).items() if k != "buffer_capacity"}  # noqa: E731
        if algo_name(saved) != algo_name(run.learner) or same(saved) != same(run.learner):
            raise CheckpointError(
                f"{path}: the {algo_name(saved)} config differs from this run's {algo_name(run.learner)} config; "
                f"pass --no-resume or another --out"
            )
        if header["obs_sizes"] != obs_sizes or header["action_size"] != env.action_size:
            raise CheckpointError(f"{path}: obs sizes {header['obs_sizes']} differ from the env's {obs_sizes}")
        check_trained_tracker(header.get("metadata", {}), env, str(path))
        states.append(load_train_state(path, template, OLD_CHECKPOINT_DEFAULTS))
        iterations.add(int(header["iteration"]))
    if len(iterations) != 1:
        raise CheckpointError(f"{run.out}: the runs' latest checkpoints are at different iterations {sorted(iterations)}")
    loaded = _stack(states)
    fresh = trainer.init(jax.vmap(lambda k: jax.random.fold_in(k, 1))(loaded.key), curricula)
    return fill_fresh(jax.device_put(loaded), fresh)


def _set_plan(ts: TrainState, plan: float, anchor_env_steps: float | None = None, cfg: LearnerConfig | None = None) -> TrainState:
    """`ts` with `plan` env steps per run: the curriculum's (the VOC schedule) and, for FlashSAC (`cfg`), the
    cosine lr's horizon. `anchor_env_steps` (the env steps done: a resume, or a plan shrunk within a call): both
    schedules continue from where they stood, the rest of them spread over the new plan; None (a fresh run's
    first plan): what follows the anchor is rescaled to the new plan (`wbm.residual.curriculum.replanned_curriculum`,
    `wbm.rl.flashsac.replanned_lr`). The VOC stage stays.
    """
    cur = replanned_curriculum(ts.curriculum, plan, anchor_env_steps)
    if isinstance(ts, FlashSACState):
        if not isinstance(cfg, FlashSACConfig):
            raise TypeError(f"_set_plan: a FlashSAC state needs its FlashSACConfig, got {type(cfg).__name__}")
        ts = replanned_lr(cfg, ts, plan, resume=anchor_env_steps is not None)
    return dataclasses.replace(ts, curriculum=cur)


@dataclasses.dataclass
class _Job:
    """What one `train_variants` call fixes before it compiles (its phases below share it)."""

    run: RunConfig
    env: ResidualTask
    cfg: LearnerConfig
    trainer: VariantTrainer
    console: Any
    out: pathlib.Path
    created_out: bool
    t0: float
    fixed_plan: int | None
    """Env steps per run of a fixed plan; None: the budget's, made after the first timed iteration."""
    keys: jax.Array
    curricula: dict[str, jax.Array]
    obs_sizes: dict[str, int]
    metas: list[dict[str, Any]]
    points: Any
    """The objects' surface points for ADD (None without an evaluation)."""

    @property
    def num_variants(self) -> int:
        return len(self.run.variants)

    @property
    def steps_per_iter(self) -> int:
        return self.cfg.num_envs * self.cfg.num_steps

    @property
    def evaluates(self) -> bool:
        return self.run.final_eval or self.run.eval_minutes is not None


@dataclasses.dataclass
class _Progress:
    """The host state of the training loop: the train state, the plan and the clocks."""

    ts: TrainState
    resumed: bool
    iteration: int
    plan: float
    plan_provisional: bool
    planned_iters: int | None
    loggers: list[TrainingLogger]
    deadline: float | None
    t_compile: float
    eval_future: Any
    eval_fn: Any = None
    timing: dict[str, float] = dataclasses.field(
        default_factory=lambda: {"compile_s": 0.0, "train_s": 0.0, "eval_s": 0.0, "eval_compile_s": 0.0}
    )
    iter_time: float | None = None
    budget_plan: tuple[float, int] | None = None
    """(time, iteration) when the budget's plan was made: the rate of what follows checks the plan."""
    pending: tuple[Any, int] | None = None
    """(metrics, iteration) of the call whose metrics are not logged yet."""
    last_updates: dict[str, Any] = dataclasses.field(default_factory=lambda: {"t": time.monotonic(), "n": None})
    last_ckpt: float = dataclasses.field(default_factory=time.monotonic)
    last_eval: float = dataclasses.field(default_factory=time.monotonic)
    last_print: float = dataclasses.field(default_factory=time.monotonic)
    ckpts: list[pathlib.Path] = dataclasses.field(default_factory=list)
    """The checkpoints written when the loop ended."""

    def set_plan(self, job: _Job, planned_iters: int, continue_here: bool) -> None:
        """Plan `planned_iters` iterations: the state's curriculum and lr horizon, and the loggers' totals.
        `continue_here` (a resumed call's first plan, a plan shrunk late): the schedules continue from the env
        steps done over what is left; False (a fresh run's first plan): progress is env steps / plan (`_set_plan`)."""
        steps_per_iter = job.steps_per_iter
        self.planned_iters = planned_iters
        self.plan = float(planned_iters * steps_per_iter)
        self.ts = _set_plan(self.ts, self.plan, float(self.iteration * steps_per_iter) if continue_here else None, job.cfg)
        for lg in self.loggers:
            lg.total_env_steps = int(self.plan)


def train_variants(
    run: RunConfig, env: ResidualTask | None = None, console=None, compiler_options: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Train every variant of `run` (module docstring); returns the results written to `<out>/results.json`.

    `console`: where the log lines go (a `wbm.terminal.console`, the default, or anything with its `print`).
    `compiler_options`: XLA options for the compiles of the training init and iteration (`jax.jit`'s, e.g. a
    CPU test's quicker compile); None: XLA's defaults. A resume in the same process reuses the compiled
    programs only with the same options.
    """
    job = _prepare(run, env, console or make_console(highlight=False), tuple(sorted((compiler_options or {}).items())))
    progress = _resume_or_start(job, *_compile(job))
    interrupted = _iterate(job, progress)
    if interrupted:
        for lg in progress.loggers:
            lg.close()
        job.console.print(
            f"[yellow]interrupted at iteration {int(np.asarray(progress.ts.iteration)[0])}: checkpoints saved under "
            f"{job.out}/*/{RUN_CHECKPOINTS}; "
            f"run the same command again to resume[/yellow]"
        )
        raise KeyboardInterrupt
    return _finish(job, progress)


def _prepare(run: RunConfig, env: ResidualTask | None, console, compiler_options: CompilerOptions = ()) -> _Job:
    """Build the env (unless given), size the replay to the device, check the plan; print what will run."""
    t0 = time.monotonic()
    out = pathlib.Path(run.out)
    if not run.variants:
        raise ValueError("train_variants: no variants")
    env = task_env(run.task) if env is None else env
    created_out = not out.exists()
    out.mkdir(parents=True, exist_ok=True)  # once the demo and its reference load: a bad input leaves nothing behind
    V = len(run.variants)
    cfg = run.learner
    steps_per_iter = cfg.num_envs * cfg.num_steps
    obs_sizes = dict(_checked_env(env)[0])
    run, line = replay_sized_run(run, obs_sizes, env)
    if line:
        console.print(line)
        cfg = run.learner
    _check_replay_fits(cfg, obs_sizes, env, V)
    trainer = variant_trainer(cfg, env, residual_curriculum(run.task), V, compiler_options)
    fixed_plan = run.total_env_steps or (None if run.max_iterations is None else run.max_iterations * steps_per_iter)
    if fixed_plan is None and run.max_minutes is None:
        raise ValueError("train_variants: give max_minutes, total_env_steps or max_iterations")
    plan0 = float(fixed_plan) if fixed_plan is not None else PROVISIONAL_PLAN
    keys = jnp.stack([jax.random.PRNGKey(v.seed) for v in run.variants])
    curricula = _stack([variant_curriculum(env, run.task, v, plan0) for v in run.variants])
    metas = [
        {
            "robot": env.robot_name,
            "task": task_config_to_dict(variant_task(run.task, v)),
            "variant": v.name,
            "contact_reward": v.contact_reward,
            "seed": v.seed,
            "demo": run.task.demo,
            "action_layout": {k: list(s) for k, s in env.action_layout().items()},
            "obs_sizes": obs_sizes,
            "algo": algo_name(cfg),
            **tracker_fingerprint(env),
            "note": "env states (and FlashSAC's replay buffer) are not checkpointed: a resumed run restarts its "
            "envs from fresh resets and refills the buffer",
        }
        for v in run.variants
    ]
    console.print(
        f"[bold]residual {env.robot_name}[/bold] {run.task.demo}: {algo_name(cfg)}, {V} run(s) {[v.name for v in run.variants]} x "
        f"{cfg.num_envs} envs, obs {obs_sizes}, actions {env.action_size}, {env.num_frames} reference frames, "
        f"device {jax.devices()[0].device_kind}"
    )
    evaluates = run.final_eval or run.eval_minutes is not None
    return _Job(
        run=run, env=env, cfg=cfg, trainer=trainer, console=console, out=out, created_out=created_out, t0=t0,
        fixed_plan=fixed_plan, keys=keys, curricula=curricula, obs_sizes=obs_sizes, metas=metas,
        points=surface_points(env) if evaluates else None,
    )


def _setup(job: _Job, pool: ThreadPoolExecutor):
    """(train state, resumed, the evaluation's compile future): compiles the iteration and the evaluation in
    `pool` while this thread loads the checkpoints or runs the init.

    Every program is traced and lowered in this thread, one after the other; only XLA's compiles run side by
    side. Two traces at once share jax's tracing cache (one for the process, its threads included) in an order
    that the thread switches decide, so the lowered module, the persistent compilation cache's key, could
    differ from one run of the same command to the next (`VariantTrainer.__init__`)."""
    run, trainer = job.run, job.trainer
    shapes = trainer.state_shapes(job.keys, job.curricula)
    iter_future = pool.submit(trainer.lower_iterate(shapes))
    eval_future = pool.submit(_lower_eval(job.env, job.cfg, run, shapes, job.num_variants)) if job.evaluates else None
    ts = _load_variants(run, trainer, job.keys, job.curricula, job.obs_sizes, job.env) if run.resume else None
    resumed = ts is not None
    if ts is None:
        ts = jax.block_until_ready(trainer.init(job.keys, job.curricula))
    iter_future.result()
    return ts, resumed, eval_future


def _compile(job: _Job):
    """`_setup` in threads: XLA compiles release the GIL, so on a multi-core host the iteration's compile, the
    evaluation's and the init overlap. The main thread only waits, so that Ctrl-C (or SIGTERM) during the
    minutes of compilation ends the run at once with nothing written. Returns `_setup`'s and the start time."""
    t_compile = time.monotonic()
    job.console.print(
        f"compiling the training step{' and the evaluation' if job.evaluates else ''} "
        f"(minutes for MJX on a CPU; Ctrl-C stops with nothing written)..."
    )
    pool = ThreadPoolExecutor(max_workers=3, thread_name_prefix="compile")
    with _interrupts_as_keyboard_interrupt():
        try:
            ts, resumed, eval_future = _wait_interruptibly(pool.submit(_setup, job, pool))
        except KeyboardInterrupt:
            if job.created_out:
                shutil.rmtree(job.out, ignore_errors=True)
            job.console.print("[yellow]interrupted while compiling: nothing was written[/yellow]")
            # The compiling threads cannot be cancelled (XLA holds them in C++) and would keep the process alive.
            os._exit(130)
    pool.shutdown(wait=False)
    return ts, resumed, eval_future, t_compile


def _resume_or_start(job: _Job, ts: TrainState, resumed: bool, eval_future, t_compile: float) -> _Progress:
    """The loop's state at the first iteration of this call: the plan (fixed, or provisional until the first
    timed iteration, also on a resume: module docstring), the loggers, the deadline."""
    run, steps_per_iter = job.run, job.steps_per_iter
    iteration = int(np.asarray(ts.iteration)[0])
    # Budgeted (no fixed plan): until the first timed iteration the curriculum runs on the saved plan (a resume)
    # or PROVISIONAL_PLAN.
    plan_provisional = job.fixed_plan is None
    if plan_provisional:
        plan = float(np.asarray(ts.curriculum["plan_env_steps"])[0]) if resumed else PROVISIONAL_PLAN
        planned_iters = None
    else:
        plan = float(job.fixed_plan)
        ts = _set_plan(ts, plan, float(iteration * steps_per_iter) if resumed else None, job.cfg)
        planned_iters = int(math.ceil(plan / steps_per_iter))
    if resumed:
        refill = "; the replay buffer refills through the warm-up" if algo_name(job.cfg) == "flashsac" else ""
        planned = "re-planned after the first timed iteration" if plan_provisional else f"plan {plan:.3g} env steps per run"
        job.console.print(f"resumed at iteration {iteration} ({planned}; envs restart from fresh resets{refill})")
    return _Progress(
        ts=ts, resumed=resumed, iteration=iteration, plan=plan, plan_provisional=plan_provisional,
        planned_iters=planned_iters,
        loggers=[run_logger(job.out / v.name, int(max(plan, steps_per_iter))) for v in run.variants],
        deadline=None if run.max_minutes is None else job.t0 + 60.0 * run.max_minutes - run.reserve_s,
        t_compile=t_compile, eval_future=eval_future,
    )


def _evaluate(job: _Job, p: _Progress, label: str) -> list[dict[str, Any]]:
    """Evaluate every variant's policy in `p.ts` (the compile done in the background) and print the line."""
    t = time.monotonic()
    if p.eval_fn is None:
        p.eval_fn, p.timing["eval_compile_s"] = p.eval_future.result()
    ekeys, ecur = _eval_inputs(job.env, job.run, p.ts.curriculum)
    arrays = jax.device_get(p.eval_fn(p.ts.params, p.ts.normalizer, ekeys, ecur))
    dt = time.monotonic() - t
    p.timing["eval_s"] += dt
    summaries = [summarize_trajectory(job.env, trajectory_from_arrays(_index(arrays, v)), job.points) for v in range(job.num_variants)]
    run = job.run
    job.console.print(f"eval ({label}, {dt:.0f} s): " + eval_line(run.variants, summaries, run.eval_episodes, run.eval_object_noise))
    return summaries


def _log_eval(job: _Job, p: _Progress, summaries: list[dict[str, Any]]) -> None:
    for v, s in enumerate(summaries):
        p.loggers[v](p.iteration * job.steps_per_iter, {f"eval/{k}": float(x) for k, x in s.items() if isinstance(x, (int, float))})


def _log_pending(job: _Job, p: _Progress) -> None:
    """Write the metrics of the last dispatched iteration (if not written yet) to every run's CSV."""
    if p.pending is None:
        return
    metrics, it = p.pending
    p.pending = None
    host = jax.device_get(metrics)
    now = time.monotonic()
    updates = host.get("sac/updates")
    update_rate = None
    if updates is not None:  # FlashSAC: gradient updates per second of one run
        n = float(np.asarray(updates)[0])
        if p.last_updates["n"] is not None:
            update_rate = (n - p.last_updates["n"]) / max(now - p.last_updates["t"], 1e-9)
        p.last_updates.update(t=now, n=n)
    for v in range(job.num_variants):
        row = {k: float(np.asarray(x)[v]) for k, x in host.items()}
        row["iteration"] = float(it)
        row["time/elapsed_s"] = now - job.t0
        if update_rate is not None:
            row["time/updates_per_s"] = update_rate
        p.loggers[v](it * job.steps_per_iter, row)


def _time_first_iterations(job: _Job, p: _Progress, metrics, t_call: float) -> None:
    """After the first iteration: the compile time; after the second: the time of one iteration, from which a
    budgeted run makes its plan (room kept for the periodic evaluations)."""
    if p.timing["compile_s"] == 0.0:
        jax.block_until_ready(metrics)
        p.timing["compile_s"] = time.monotonic() - p.t_compile
        job.console.print(f"compiled and ran the first iteration in {p.timing['compile_s']:.0f} s")
    elif p.iter_time is None:
        jax.block_until_ready(metrics)
        p.iter_time = time.monotonic() - t_call
        if p.plan_provisional:
            left = p.deadline - time.monotonic()
            n_evals = 0 if job.run.eval_minutes is None else int(left / 60.0 / job.run.eval_minutes)
            left -= n_evals * 5.0 + (30.0 if n_evals else 0.0)  # periodic evaluations (first one compiles)
            p.set_plan(job, p.iteration + max(1, int(0.97 * left / p.iter_time)), continue_here=p.resumed)
            p.plan_provisional = False
            p.budget_plan = (time.monotonic(), p.iteration)
        V, steps = job.num_variants, job.steps_per_iter
        job.console.print(
            f"{p.iter_time:.2f} s per iteration = {V * steps / p.iter_time:,.0f} env steps/s "
            f"({V} x {job.cfg.num_envs} envs); plan {p.planned_iters} iterations = {p.plan:.3g} env steps per run"
        )


def _replan_if_late(job: _Job, p: _Progress, now: float) -> None:
    """One timed iteration can be optimistic (host logging, checkpoints, evaluations, a shared CPU): a plan that
    the measured rate would not finish by the deadline shrinks to what fits, and the schedules continue from
    where they stand over the iterations left (the stage reached stays), so the VOC schedule still runs its course.

    Rescaling the progress instead (as a fresh run's first plan does) jumps it forward by old / new plan: a stall
    at iteration 213 of 628 that shrank the plan to 232 moved progress 0.34 -> 0.92 and the gated run ended at
    VOC stage 6 of 8 (the budget test, 2026-12-25); the G1's fixed schedule would skip the stages in one step."""
    if p.budget_plan is None or p.iteration < p.budget_plan[1] + 3:
        return
    rate = (now - p.budget_plan[0]) / (p.iteration - p.budget_plan[1])
    if now + (p.planned_iters - p.iteration) * rate > p.deadline:
        p.set_plan(job, p.iteration + max(1, int(0.97 * (p.deadline - now) / rate)), continue_here=True)
        job.console.print(
            f"[yellow]{rate:.2f} s per iteration so far: re-planned to {p.planned_iters} iterations = "
            f"{p.plan:.3g} env steps per run[/yellow]"
        )


def _periodic(job: _Job, p: _Progress, now: float) -> None:
    """The status line, checkpoints and evaluations that fall due at `now`."""
    run = job.run
    if now - p.last_print >= run.print_every_s and p.pending is not None:
        _log_pending(job, p)
        job.console.print(_status(p.iteration, p.planned_iters, now - job.t0, run.variants, p.loggers))
        p.last_print = now
    if now - p.last_ckpt >= 60.0 * run.checkpoint_minutes:
        _log_pending(job, p)
        _save_variants(run, job.trainer, p.ts, job.obs_sizes, job.metas, job.env.action_size)
        for lg in p.loggers:
            lg.plot()
        p.last_ckpt = time.monotonic()
    if run.eval_minutes is not None and now - p.last_eval >= 60.0 * run.eval_minutes and p.iter_time is not None:
        _log_pending(job, p)
        _log_eval(job, p, _evaluate(job, p, f"iteration {p.iteration}"))
        p.last_eval = time.monotonic()


def _iterate(job: _Job, p: _Progress) -> bool:
    """Iterate until the plan or the deadline (or Ctrl-C / SIGTERM), then checkpoint every run (`p.ckpts`);
    returns whether it was interrupted."""
    bar = IterationBar(p.planned_iters or 1, "train", job.console)
    interrupted = False
    with _interrupts_as_keyboard_interrupt():
        try:
            while True:
                if p.planned_iters is not None and p.iteration >= p.planned_iters:
                    break
                if p.deadline is not None and time.monotonic() >= p.deadline:
                    job.console.print("[yellow]wall-clock budget reached[/yellow]")
                    break
                t_call = time.monotonic()
                p.ts, metrics = job.trainer.iterate(p.ts)
                _log_pending(job, p)
                p.pending = (metrics, p.iteration + 1)
                p.iteration += 1
                _time_first_iterations(job, p, metrics, t_call)
                now = time.monotonic()
                _replan_if_late(job, p, now)
                bar.update(p.iteration, p.planned_iters)
                _periodic(job, p, now)
            _log_pending(job, p)
        except KeyboardInterrupt:
            # `p.ts` is the state after the last dispatched iteration (each `iterate` returns a whole new state).
            interrupted = True
            _log_pending(job, p)
        finally:
            bar.close()
        p.ckpts = _save_variants(job.run, job.trainer, p.ts, job.obs_sizes, job.metas, job.env.action_size)
    return interrupted


def _finish(job: _Job, p: _Progress) -> dict[str, Any]:
    """The final evaluation, `<out>/results.json` and `results.md`; returns the results."""
    run, env, cfg, V, steps_per_iter = job.run, job.env, job.cfg, job.num_variants, job.steps_per_iter
    p.timing["train_s"] = time.monotonic() - job.t0 - p.timing["eval_s"]
    final = [None] * V
    if run.final_eval:
        final = _evaluate(job, p, "final")
        _log_eval(job, p, final)
    for lg in p.loggers:
        lg.close()
    wall = time.monotonic() - job.t0
    cur_host = jax.device_get(p.ts.curriculum)
    results = {
        "demo": run.task.demo,
        "robot": env.robot_name,
        "device": jax.devices()[0].device_kind,
        "algo": algo_name(cfg),
        "runs_side_by_side": V,
        "num_envs_per_run": cfg.num_envs,
        "num_steps": cfg.num_steps,
        "iterations": p.iteration,
        "env_steps_per_run": p.iteration * steps_per_iter,
        "planned_env_steps_per_run": None if p.plan_provisional else p.plan,  # None: the budget ended before the plan
        "wall_minutes": wall / 60.0,
        "gpu_minutes_per_run": wall / 60.0 / V,
        "env_steps_per_s_total": (V * steps_per_iter / p.iter_time) if p.iter_time else None,
        "replay_capacity_per_run": cfg.buffer_capacity if algo_name(cfg) == "flashsac" else None,
        "eval_episodes": run.eval_episodes if run.final_eval else 0,
        "eval_object_noise_m": run.eval_object_noise,
        "resumed": p.resumed,
        **p.timing,
        "physics": {
            "substeps": env.substeps,
            "solver": run.task.solver,
            "iterations": run.task.iterations,
            "ls_iterations": run.task.ls_iterations,
            "hand_table_collision": run.task.hand_table_collision,
            "table_collision": getattr(run.task, "table_collision", "box"),
        },
        "runs": {
            v.name: {
                "contact_reward": v.contact_reward,
                "seed": v.seed,
                "checkpoint": str(p.ckpts[i]),
                "final_voc_scale": float(np.asarray(cur_host["voc_scale"])[i]),
                "final_voc_stage": int(np.asarray(cur_host["voc_stage"])[i]),
                "eval": final[i],
            }
            for i, v in enumerate(run.variants)
        },
    }
    write_results(job.out, results)
    job.console.print(f"[green]done in {wall / 60:.1f} min: {job.out / 'results.json'}[/green]")
    return results


def device_minutes(device_kind: str) -> str:
    """`CPU-minutes` for JAX's `cpu` device kind, `TPU-minutes` for a TPU, else `GPU-minutes`."""
    kind = device_kind.lower()
    return "CPU-minutes" if kind == "cpu" else "TPU-minutes" if "tpu" in kind else "GPU-minutes"


def write_results(out: pathlib.Path, results: dict[str, Any]) -> None:
    """`results.json` and `results.md` (a table for docs/results.md) of a training run."""
    write_summary(out / "results.json", results)
    lines = [
        f"## {pathlib.Path(results['demo']).stem}: residual {results['robot']}, {results['runs_side_by_side']} runs side by side",
        "",
        f"- device: {results['device']}; {results['num_envs_per_run']} envs per run x {results['num_steps']} steps per iteration, "
        f"{results['iterations']} iterations = {results['env_steps_per_run']:,} env steps per run",
        f"- wall {results['wall_minutes']:.1f} min for all runs (compile {results['compile_s']:.0f} s, evaluation "
        f"{results['eval_s']:.0f} s) = {results['gpu_minutes_per_run']:.1f} {device_minutes(results['device'])} per run",
        f"- evaluation: {results['eval_episodes']} episodes per run in MJX from frame 0, VOC 0, deterministic policy, "
        f"objects shifted by up to {100 * results.get('eval_object_noise_m', 0.0):g} cm in x and y; completion ratio = fraction of rollouts "
        "that reach the end with no object error > 15 cm / 40 deg, task success = ratio > 0.7 (paper sec. 5)",
        "",
        "| run | contact reward | seed | episodes | object noise cm | task success | completion ratio | frames before failure | "
        "ADD-AUC | SP-SR | MP-SR | JPE deg | RPE cm | MPPE cm | rise cm (ref.) | max rot. err. deg | invalid frames | final VOC |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda x: "–" if x is None else f"{x:.3f}"  # noqa: E731
    noise_cm = 100 * results.get("eval_object_noise_m", 0.0)
    for name, r in results["runs"].items():
        e = r["eval"] or {}
        lines.append(
            f"| {name} | {r['contact_reward']} | {r['seed']} | {e.get('episodes', '–')} | {noise_cm:g} | "
            f"{fmt(e.get('task_success'))} | {fmt(e.get('completion_ratio'))} | {fmt(e.get('frames_before_failure'))} | "
            f"{fmt(e.get('add_auc'))} | {fmt(e.get('sp_sr'))} | {fmt(e.get('mp_sr'))} | {fmt(e.get('jpe_deg'))} | "
            f"{fmt(e.get('rpe_cm'))} | {fmt(e.get('mppe_cm'))} | {fmt(e.get('object_rise_cm'))} "
            f"({fmt(e.get('ref_object_rise_cm'))}) | {fmt(e.get('max_rot_err_deg'))} | {e.get('invalid_frames', '–')} | "
            f"{r['final_voc_scale']:.3g} |"
        )
    atomic_write_text(out / "results.md", "\n".join(lines) + "\n")


def export_bundle(out: str | os.PathLike, dest: str | os.PathLike, max_part_bytes: int = 15 * 2**20) -> list[pathlib.Path]:
    """Pack a training job's results into a few flat files (what a GPU machine can hand back).

    Writes `<dest>/<name>_results.json`, `<dest>/<name>_results.md` and
    `<dest>/<name>_partN.tar` (each under `max_part_bytes`), `name` = the job
    folder's name. The tars hold, relative to the job folder: results.*, every
    run's progress.csv, curves.png and eval_* summaries, and its latest checkpoint
    without the optimizer state (config.json + policy.safetensors: enough for
    `wbm eval residual` and `wbm view`, not for a resume). Unpack with
    `tar xf <name>_part1.tar -C <job folder>` (each part).
    """
    import shutil
    import tarfile

    out, dest = pathlib.Path(out), pathlib.Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    name = out.name
    files: list[pathlib.Path] = [p for p in (out / "results.json", out / "results.md") if p.is_file()]
    for run_dir in sorted(p for p in out.iterdir() if p.is_dir()):
        files += [p for p in (run_dir / "progress.csv", run_dir / "curves.png") if p.is_file()]
        files += sorted(run_dir.glob("eval_*/summary.*"))
        latest = latest_checkpoint(run_dir / RUN_CHECKPOINTS)
        if latest is not None:
            files += [latest / "config.json", latest / "policy.safetensors"]
    parts: list[list[pathlib.Path]] = [[]]
    size = 0
    # A tar member costs a 512-byte header plus its data padded to 512 bytes (long names add a header each);
    # the archive ends in zero blocks and is padded to a 10 KiB record.
    member_bytes = lambda f: 1024 + -(-f.stat().st_size // 512) * 512  # noqa: E731
    budget = max_part_bytes - tarfile.RECORDSIZE
    for f in files:
        n = member_bytes(f)
        if n > budget:
            raise ValueError(f"export_bundle: {f} is {f.stat().st_size} bytes, over the part limit {max_part_bytes}")
        if parts[-1] and size + n > budget:
            parts.append([])
            size = 0
        parts[-1].append(f)
        size += n
    written = []
    for i, group in enumerate(parts, start=1):
        target = dest / f"{name}_part{i}.tar"
        with atomic_path(target, suffix=".tar") as tmp:
            with tarfile.open(tmp, "w") as tar:
                for f in group:
                    tar.add(f, arcname=str(f.relative_to(out)))
        written.append(target)
    for src in ("results.json", "results.md"):
        if (out / src).is_file():
            shutil.copyfile(out / src, dest / f"{name}_{src}")
            written.append(dest / f"{name}_{src}")
    return written
