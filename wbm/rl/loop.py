"""The host-side training loop for long runs: jitted chunks, progress callbacks, checkpoints, exact resume."""

from __future__ import annotations

import collections
import dataclasses
import os
import pathlib
import time
from collections.abc import Callable, Mapping
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh

from wbm.rl.checkpoint import (
    CheckpointError,
    checkpoint_name,
    latest_checkpoint,
    load_train_state,
    prune_checkpoints,
    read_header,
    save_checkpoint,
    tree_path_name,
)
from wbm.rl.checkpoint import header_algo, header_config, learner_config_to_dict
from wbm.rl.curriculum import CurriculumFn
from wbm.rl.env import Env, check_env
from wbm.rl.learner import LearnerConfig, algo_name, env_steps_per_iteration, init_train_state, train_iteration, validate
from wbm.rl.batch import init_env_batch
from wbm.rl.sharding import batch_sharding, env_mesh, replicated

TrainState = Any  # wbm.rl.ppo.TrainState or wbm.rl.flashsac.FlashSACState

ProgressFn = Callable[[int, dict[str, float]], None]
ResumeCurriculumFn = Callable[[pathlib.Path, dict[str, Any]], Any]


RATE_WINDOW_READS = 20
"""Reads of metrics that `time/env_steps_per_s` and `time/updates_per_s` are averaged over."""


def train_state_shardings(template: TrainState, mesh: Mesh) -> TrainState:
    """Envs split on their batch axis, everything else replicated (a pytree of shardings)."""
    everything = jax.tree_util.tree_map(lambda _: replicated(mesh), template)
    envs = jax.tree_util.tree_map(lambda _: batch_sharding(mesh), template.envs)
    return dataclasses.replace(everything, envs=envs)


def _config_differences(saved: LearnerConfig, current: LearnerConfig) -> list[str]:
    if algo_name(saved) != algo_name(current):
        return [f"algo: checkpoint {algo_name(saved)!r}, now {algo_name(current)!r}"]
    a, b = learner_config_to_dict(saved), learner_config_to_dict(current)
    out = []
    for key in sorted(set(a) | set(b)):
        if key == "network":
            for k in sorted(set(a[key]) | set(b[key])):
                if a[key].get(k) != b[key].get(k):
                    out.append(f"network.{k}: checkpoint {a[key].get(k)!r}, now {b[key].get(k)!r}")
        elif a.get(key) != b.get(key):
            out.append(f"{key}: checkpoint {a.get(key)!r}, now {b.get(key)!r}")
    return out


def _check_same_structure(carried: Any, template: Any, source: str) -> None:
    """`carried` (a resume's new curriculum) has the leaves, shapes and dtypes of the env's default curriculum."""
    a = [(tree_path_name(p), np.shape(x), np.asarray(x).dtype) for p, x in jax.tree_util.tree_flatten_with_path(carried)[0]]
    b = [(tree_path_name(p), tuple(x.shape), np.dtype(x.dtype)) for p, x in jax.tree_util.tree_flatten_with_path(template)[0]]
    if a != b:
        raise CheckpointError(f"{source}: the curriculum carried onto this env is {a}; the env's is {b}")


def train_loop(
    config: LearnerConfig,
    env: Env,
    key: jax.Array,
    num_iterations: int | None = None,
    progress_fn: ProgressFn | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    checkpoint_every: int = 100,
    resume: bool = True,
    *,
    mesh: Mesh | None = None,
    curriculum_fn: CurriculumFn | None = None,
    iterations_per_call: int = 1,
    keep_checkpoints: int = 3,
    metadata: Mapping[str, Any] | None = None,
    checkpoint_env_state: bool = True,
    should_stop: Callable[[], bool] | None = None,
    checkpoint_seconds: float | None = None,
    resume_curriculum: ResumeCurriculumFn | None = None,
) -> TrainState:
    """Trains until `num_iterations` iterations are done (default `config.num_iterations`).

    `config` is a `PPOConfig` or a `FlashSACConfig` (`wbm.rl.learner`): the loop is the same. A
    FlashSAC checkpoint leaves the replay buffer out, so its resume refills the buffer through the
    warm-up (everything else continues exactly).

    Each jitted call runs `iterations_per_call` iterations (a `lax.scan`); the
    next call is dispatched before the previous one's metrics are read, so the
    host's logging overlaps device work. `progress_fn(env_steps, metrics)` is
    called once per iteration, in order, with float metrics plus `iteration`,
    `time/elapsed_s` and `time/env_steps_per_s` (the first call's rate
    includes compilation; later ones are over the last `RATE_WINDOW_READS`
    reads: one read's time alone alternates with the dispatch overlap, 145k and
    4M env steps/s on an H100 for a true 139k).

    With `checkpoint_dir`, a checkpoint is written every `checkpoint_every`
    iterations and at the end (the newest `keep_checkpoints` are kept; 0 keeps
    all); with `checkpoint_seconds` also whenever that much wall-clock time has
    passed since the last one (a GPU lease that can end any minute loses at most
    that much). With `resume`, training continues from the newest checkpoint there;
    the result is bit-for-bit the uninterrupted run's, because the checkpoint
    holds the whole TrainState (params, optimizer, normalizer, envs, PRNG key,
    iteration, lr, curriculum) and chunks restart on the same boundaries
    (exact whenever the checkpoint's iteration is a multiple of
    `iterations_per_call`, always with the default 1). The config must match
    the checkpoint's. Bit-for-bit holds where XLA is deterministic (the CPU;
    on GPUs set `XLA_FLAGS=--xla_gpu_deterministic_ops=true`, since atomic
    reductions and scatters may otherwise reorder float sums). The env state
    is part of the checkpoint, so its size grows with num_envs (an MJX state
    of thousands of envs is tens to hundreds of MB); `checkpoint_env_state=False`
    leaves it out, and resuming from such a checkpoint restarts the envs from
    fresh resets (keyed by the checkpoint's PRNG key and iteration, so it is
    repeatable, but not the uninterrupted run).

    `resume_curriculum(checkpoint, header)` (the checkpoint folder resumed from) lets a resume continue
    on an env whose curriculum layout changed (the tracker's library grew: its per-clip sampling state
    has other shapes). It returns None when the checkpoint's curriculum fits as saved, or this env's
    curriculum (a pytree of host or device arrays) built from the checkpoint's; then everything else of
    the train state is loaded as saved but the env batch, which starts from fresh resets (its states and
    per-env curriculum copies belong to the old layout). It may raise to refuse the resume.

    `should_stop()` (e.g. a wall-clock budget) is asked after every dispatched
    chunk; when it returns True the loop stops early, writes a checkpoint (with
    `checkpoint_dir`) and returns, and a later call with `resume` continues.

    Returns the final TrainState.
    """
    mesh = env_mesh() if mesh is None else mesh
    validate(config, mesh.size)
    # One device: traced without the mesh, the state placed on the device. With the mesh every per-env value
    # carries its "batch" axis in its type, so the rollout traced the env's jitted step and reset again instead of
    # reusing `check_env`'s traces (the 2-env G1 tracker's iteration: traced in 29.5 CPU s, 7.8 without the mesh;
    # docs/benchmarks.md, "Issue 31, eighth pass"). Several devices: sharded as the module docstring says.
    device = mesh.devices.flat[0] if mesh.size == 1 else None
    trace_mesh = None if device is not None else mesh
    num_iterations = config.num_iterations if num_iterations is None else int(num_iterations)
    if iterations_per_call <= 0:
        raise ValueError(f"train_loop: iterations_per_call is {iterations_per_call}; expected a positive int")
    if checkpoint_dir is not None and (checkpoint_every <= 0 or checkpoint_every % iterations_per_call):
        raise ValueError(
            f"train_loop: checkpoint_every ({checkpoint_every}) must be a positive multiple of "
            f"iterations_per_call ({iterations_per_call}) so that resumed chunks line up"
        )
    obs_sizes, action_size = check_env(env)
    steps_per_iteration = env_steps_per_iteration(config)
    flash = algo_name(config) == "flashsac"

    init_fn = jax.jit(lambda k: init_train_state(config, env, k, trace_mesh))
    ts = None
    if resume and checkpoint_dir is not None:
        latest = latest_checkpoint(checkpoint_dir)
        if latest is not None:
            header = read_header(latest)
            header_algo(header, str(latest / "config.json"))
            saved = header_config(header, str(latest / "config.json"))
            differences = _config_differences(saved, config)
            if differences:
                raise CheckpointError(
                    f"{latest}: cannot resume, the config differs ({'; '.join(differences)}); "
                    f"pass resume=False or another checkpoint_dir"
                )
            carried = None if resume_curriculum is None else resume_curriculum(latest, header)
            if header["obs_sizes"] != obs_sizes or header["action_size"] != action_size:
                raise CheckpointError(
                    f"{latest}: cannot resume, the env has obs sizes {obs_sizes} and action size {action_size}; "
                    f"the checkpoint has {header['obs_sizes']} and {header['action_size']}"
                )
            template = jax.eval_shape(init_fn, key)
            if carried is None:
                host_state = load_train_state(latest, template)
            else:  # the envs and the curriculum of the checkpoint are left unread (see resume_curriculum)
                host_state = load_train_state(latest, dataclasses.replace(template, envs=None, curriculum=None))
                host_state = dataclasses.replace(host_state, envs=None, curriculum=jax.device_get(carried))
                _check_same_structure(carried, template.curriculum, str(latest))
            if device is not None:
                ts = jax.device_put(host_state, device)
            else:
                shardings = train_state_shardings(template, mesh)
                missing = {f: None for f in ("envs", "buffer") if hasattr(host_state, f) and getattr(host_state, f) is None}
                ts = jax.device_put(host_state, dataclasses.replace(shardings, **missing))
            if host_state.envs is None:  # saved without env state: fresh resets
                env_key = jax.random.fold_in(ts.key, ts.iteration)
                envs = jax.jit(lambda k: init_env_batch(config, env, k, trace_mesh))(env_key)
                ts = dataclasses.replace(ts, envs=envs)
            if flash and ts.buffer is None:  # the replay buffer is never saved by default: refill it
                from wbm.rl.flashsac import empty_buffer_like

                ts = dataclasses.replace(ts, buffer=jax.jit(lambda: empty_buffer_like(config, env))())
    resumed_at = None if ts is None else int(ts.iteration)
    if ts is None:
        ts = init_fn(key)
    # A fresh and a resumed state placed alike (envs on the batch axis, the rest replicated): a resumed one came
    # through `device_put` with these shardings, a fresh one as `init_fn` left it, and the iteration lowered for
    # the two differed in its argument shardings alone, so a resume in a new process missed the persistent
    # compilation cache and compiled the iteration again (the 2-env G1 FlashSAC tracker: 178 CPU s fresh, 182
    # resumed; docs/benchmarks.md, "Issue 31, sixth pass"). On one device this aliases the buffers (no copy).
    ts = jax.device_put(ts, device if device is not None else train_state_shardings(ts, mesh))

    def run_chunk(ts: TrainState, length: int):
        return jax.lax.scan(lambda s, _: train_iteration(config, env, s, trace_mesh, curriculum_fn), ts, None, length=length)

    # Donating the state halves device memory on GPUs; the CPU backend ignores donation with a warning.
    donate = (0,) if jax.default_backend() != "cpu" else ()
    step = jax.jit(run_chunk, static_argnums=1, donate_argnums=donate)

    t_start = time.perf_counter()
    iteration = int(ts.iteration)
    # (time, iteration, gradient updates) at each read of metrics; the first read's rate is from the start
    # (compile included), later ones from the oldest read kept.
    start_mark = (t_start, iteration, float(ts.updates) if flash else 0.0)
    marks = collections.deque(maxlen=RATE_WINDOW_READS + 1)

    def report(pending) -> None:
        metrics, first, length = pending
        host = jax.device_get(metrics)
        now = time.perf_counter()
        updates = host.get("sac/updates")
        marks.append((now, first + length, float(updates[-1]) if updates is not None else 0.0))
        t0, i0, u0 = marks[0] if len(marks) > 1 else start_mark
        rate = (first + length - i0) * steps_per_iteration / max(now - t0, 1e-9)
        update_rate = None if updates is None else (marks[-1][2] - u0) / max(now - t0, 1e-9)
        for i in range(length):
            row = {name: float(value[i]) for name, value in host.items()}
            row["iteration"] = float(first + i + 1)
            row["time/elapsed_s"] = now - t_start
            row["time/env_steps_per_s"] = rate
            if update_rate is not None:
                row["time/updates_per_s"] = update_rate
            if progress_fn is not None:
                progress_fn((first + i + 1) * steps_per_iteration, row)

    def save(ts: TrainState) -> None:
        path = os.path.join(checkpoint_dir, checkpoint_name(int(ts.iteration)))
        save_checkpoint(
            path, config, ts, obs_sizes=obs_sizes, action_size=action_size, metadata=metadata,
            include_env_state=checkpoint_env_state,
        )
        prune_checkpoints(checkpoint_dir, keep_checkpoints)

    pending = None
    saved_at = resumed_at
    t_saved = time.monotonic()
    while iteration < num_iterations:
        length = min(iterations_per_call - iteration % iterations_per_call, num_iterations - iteration)
        ts, metrics = step(ts, length)
        if pending is not None:
            report(pending)
        pending = (metrics, iteration, length)
        iteration += length
        due = iteration % checkpoint_every == 0 or iteration == num_iterations
        if checkpoint_seconds is not None and iteration % iterations_per_call == 0:
            due = due or time.monotonic() - t_saved >= checkpoint_seconds
        if checkpoint_dir is not None and due:
            report(pending)
            pending = None
            save(ts)
            saved_at = iteration
            t_saved = time.monotonic()
        if should_stop is not None and iteration < num_iterations and should_stop():
            break
    if pending is not None:
        report(pending)
    if checkpoint_dir is not None and saved_at != iteration:
        save(ts)
    return ts
