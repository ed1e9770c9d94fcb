"""Training the tracker: `train_tracker` (chunked, resumable), the training curves, the shipped export.

A run folder holds:

    <out>/checkpoints/iter_XXXXXXXX/   wbm.rl checkpoints (policy + train state without
                                       the env batch: a resume starts fresh resets)
    <out>/progress.csv                 one row per PPO iteration
    <out>/curves.png                   the main curves (if matplotlib is installed)
    <out>/run.json                     the tracker config, the library fingerprint, the train clips'
                                       names and ids (`wbm.motion.format.motion_id`)

Rerunning the same command resumes from the newest checkpoint; `max_minutes`
stops cleanly (a checkpoint is written) so one call fits a 10-minute job.

A resume may see another library than the checkpoint's (clips added or removed; the task config must be
the same). The policy, optimizer, normalizer, counters and PRNG key continue unchanged (the observation does
not depend on the library: a checkpoint whose observation contract differs is refused, naming the fields);
the per-clip sampling state is carried by clip id (`wbm.tracker.sampling.carry_fail_rates`: known clips keep
their failure rates, new ones start at the carried mean, removed ones are dropped) and the env batch starts
from fresh resets. Each checkpoint's metadata records the clip ids its sampling state was kept for
(`sampling_layout`); a checkpoint written before that is matched by clip name and length, checked against its
library fingerprint, and gets the layout added to its config.json on that first resume.

`export_tracker` copies the newest checkpoint's policy into a small folder
(`data/checkpoints/tracker/`: config.json + policy.safetensors + curves.png)
that `TrackerPolicy.load` reads.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import time
from collections.abc import Callable, Sequence

from wbm.fileio import atomic_path, atomic_write_json
from wbm.motion.loaders import load_motion_set
from wbm.rl.checkpoint import (
    CONFIG_FILE,
    POLICY_FILE,
    RUN_CHECKPOINTS,
    STATE_FILE,
    latest_checkpoint,
    read_header,
    resolve_checkpoint,
)
from wbm.rl.loop import train_loop
from wbm.rl.progress import TrainingLogger, plot_rows, read_csv_rows
from wbm.tracker.config import (
    TrackerConfig,
    TrackerConfigError,
    config_differences,
    env_config_from_dict,
    env_config_to_dict,
    validate_env_config,
)
from wbm.tracker.policy import METADATA_KEY, tracker_spec
from wbm.tracker.reference import library_fingerprint, table_from_library
from wbm.tracker.sampling import LAYOUT_KEY, SamplingLayout, SamplingUpdate, carried_sampling_state, carry_fail_rates
from wbm.tracker.terms import KERNELS, PENALTIES

RUN_FILE = "run.json"
CSV_FILE = "progress.csv"
PNG_FILE = "curves.png"
CHECKPOINTS = RUN_CHECKPOINTS

# What curves.png shows (the CSV has every metric).
CURVE_KEYS: tuple[str, ...] = (
    "episode/length",
    "episode/return",
    "episode/terminated_frac",
    "reward/step",
    # every reward term, the kernels then the penalties (a term added later gets its curve)
    *(f"env/reward/{name}" for name in (*KERNELS, *PENALTIES)),
    "env/mpjpe_local_mm",
    "env/mpjpe_global_mm",
    "env/anchor_ori_err_rad",
    "env/sampling/failed",
    "curriculum/sampling_entropy",
    "curriculum/sampling_mean_fail_rate",
    "policy/std",
    "policy/kl",
    "loss/value",
    "value/explained_variance",
    "optim/lr",
    "time/env_steps_per_s",
    # FlashSAC (empty for PPO runs)
    "loss/critic",
    "value/q_mean",
    "policy/entropy",
    "sac/alpha",
    "replay/size",
    "time/updates_per_s",
)


def enable_compile_cache(path: str | os.PathLike | None) -> None:
    """Use a persistent XLA compilation cache at `path` (None: leave JAX's setting alone).

    A second `wbm train tracker` on the same machine (the resume of a chunked run) then
    loads its programs instead of compiling them again (about a minute for the MJX step).
    """
    if path is None:
        return
    import jax

    # Absolute: JAX passes the folder on to XLA as a compile option (its autotuning cache beside the entries), which
    # is part of every program's cache key, so ".cache/jax" and "/repo/.cache/jax" would key the same program apart
    # (the suite's G1 batch-2 programs missed the cache after an in-process command had set the relative form).
    path = pathlib.Path(path).resolve()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Cache programs that took >= 1 s (JAX's default) or the lower bound already set (the test suite's 0, every program:
    # an in-process command must not raise it for the rest of the session).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min(1.0, jax.config.jax_persistent_cache_min_compile_time_secs))


def hoist_closed_over_constants() -> None:
    """Give XLA the arrays a traced function closes over as program arguments, not as literals in the program.

    The env's reference table (`TrackingEnv.ref`: ~190 MB at 50 Hz for the 768-clip library) is closed over by
    every training program. As literals (JAX's default), XLA compiled it into each program and the persistent cache
    stored it with each one: the installment dry run's two programs were 386 and 197 MB on disk, its compile from an
    empty cache 88.8 CPU s; as arguments (`jax_use_simplified_jaxpr_constants`, JAX's coming default) 1.7 and 0.7
    MB, 79.7 CPU s, the same returns (2-core AMD EPYC, LLVM -O0, 2026-12-25). The evaluations' MuJoCo C loops,
    which call small programs every control step, run as fast (the five demos' plans 11.3 -> 11.0 s, the same
    metrics), and so does the FlashSAC toy's update (0.73 s per 200 updates either way). On an H100 (tracker
    installment 6, 4,096 envs) an iteration took 0.674 s as before (145.9k env steps/s), and a warm machine's second
    call loaded its programs from the persistent cache in 50 s where it used to compile again for 106-118 s. The JAX
    commands (train and eval tracker, train residual) turn it on unless `JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS` is set
    (`=False` turns it off); a JAX without the option (where it has become the default) is left as it is.
    """
    import jax

    if "JAX_USE_SIMPLIFIED_JAXPR_CONSTANTS" in os.environ:  # JAX read it at import
        return
    try:
        jax.config.update("jax_use_simplified_jaxpr_constants", True)
    except AttributeError:  # "Unrecognized config option": this JAX has no other way
        pass


def plot_curves(csv_path: str | os.PathLike, png_path: str | os.PathLike, keys: Sequence[str] = CURVE_KEYS) -> bool:
    """Draw `keys` of a progress CSV against env steps into a PNG (atomically).

    Returns False (and writes nothing) when matplotlib is not installed or the CSV
    has no rows (the GPU machine has no matplotlib; rerun this on the CPU
    afterwards: `wbm train tracker --plot-only`).
    """
    rows = read_csv_rows(csv_path)
    return bool(rows) and plot_rows(rows, keys, png_path)


def _make_logger(run_dir: pathlib.Path, total_env_steps: int, progress_bar: bool, plot_interval_s: float | None):
    """The run's `wbm.rl.progress.TrainingLogger`: CSV, `CURVE_KEYS` curves, the tracker's summary."""
    return TrainingLogger(
        run_dir, total_env_steps, csv_name=CSV_FILE, plot_name=PNG_FILE, plot_interval_s=plot_interval_s,
        plot_keys=CURVE_KEYS, progress_bar=progress_bar,
        summary_keys=("episode/length", "env/mpjpe_local_mm", "episode/terminated_frac", "policy/std", "time/env_steps_per_s"),
    )


def _motion_paths(motions) -> list[pathlib.Path]:
    """`motions` (a folder or file, or a sequence of them) as a list of paths."""
    return [pathlib.Path(motions)] if isinstance(motions, (str, os.PathLike)) else [pathlib.Path(m) for m in motions]


def _run_record(
    cfg: TrackerConfig, motions, fingerprint: str, clip_names: Sequence[str], clip_ids: Sequence[str] = ()
) -> dict:
    paths = [str(p) for p in _motion_paths(motions)]
    record = {
        "format": "wbm.tracker.run",
        "version": 1,
        "motions": paths[0] if len(paths) == 1 else paths,  # one folder: a string, as runs before several were allowed
        "env": env_config_to_dict(cfg.env),
        "library_fingerprint": fingerprint,
        "num_train_clips": len(clip_names),
        "train_clips": list(clip_names),
    }
    if clip_ids:
        record["train_clip_ids"] = list(clip_ids)
    return record


def _check_resume(run_dir: pathlib.Path, cfg: TrackerConfig) -> dict | None:
    """The run's saved record (None for a new run), after checking that its task config is `cfg`'s."""
    path = run_dir / RUN_FILE
    if not path.is_file():
        return None
    saved = json.loads(path.read_text())
    env = env_config_from_dict(saved["env"], where=str(path))
    diffs = config_differences(env, cfg.env)
    if diffs:
        raise TrackerConfigError(
            f"{path}: cannot resume, the task config differs ({'; '.join(diffs)}); use another --out or --no-resume"
        )
    return saved


def _record_layout_of_old_checkpoint(run_dir: pathlib.Path, saved_run: dict | None, table, bins) -> None:
    """Give the newest checkpoint a `sampling_layout` when it predates them and the library changed.

    Its clips are the saved run's `train_clips`, matched here by name; their frame counts are taken from
    `table` and the match is accepted only when those reproduce the checkpoint's library fingerprint (so the
    names and lengths are the ones it was trained on). Done before run.json is rewritten: the old names are
    read from it.
    """
    ckpt = latest_checkpoint(run_dir / CHECKPOINTS)
    if ckpt is None:
        return
    header = read_header(ckpt)
    meta = header.get("metadata", {})
    if LAYOUT_KEY in meta or meta.get("library_fingerprint") == table.fingerprint():
        return
    where = f"{ckpt / CONFIG_FILE}"
    names = list((saved_run or {}).get("train_clips", []))
    index = {n: i for i, n in enumerate(table.clip_names)}
    missing = [n for n in names if n not in index]
    if not names or missing:
        raise TrackerConfigError(
            f"{where}: cannot carry the sampling state onto this library: the checkpoint predates per-clip ids, so its "
            f"clips are matched by the names in {run_dir / RUN_FILE}, and {len(missing) if names else 'all'} of its "
            f"{len(names)} train clips are not in --motions ({', '.join(missing[:5])}); resume once on a library that "
            f"holds them (its checkpoints then record clip ids), or use another --out"
        )
    rows = [index[n] for n in names]
    fingerprint = library_fingerprint(names, table.clip_length[rows], table.fps, table.body_names)
    if fingerprint != meta.get("library_fingerprint"):
        raise TrackerConfigError(
            f"{where}: cannot carry the sampling state: its clips, matched by name, have other frame counts in "
            f"--motions than when it was trained (library fingerprint {fingerprint}, checkpoint "
            f"{meta.get('library_fingerprint')}); use the library it was trained on or another --out"
        )
    layout = SamplingLayout.of(bins, table.clip_ids)
    old = SamplingLayout(tuple(layout.clip_ids[i] for i in rows), tuple(layout.clip_bins[i] for i in rows))
    saved_bins = len(header.get("curriculum", {}).get("sampling_fail_rate", []))
    if saved_bins != old.num_bins:
        raise TrackerConfigError(f"{where}: {saved_bins} sampling bins; its clips matched by name have {old.num_bins}")
    header["metadata"] = {**meta, LAYOUT_KEY: old.to_json()}
    atomic_write_json(ckpt / CONFIG_FILE, header)


def _observation_differences(saved: dict, now: dict) -> list[str]:
    """Fields of two `TrackerSpec.to_json()` (the observation/action contract) that differ, compared as JSON."""
    saved, now = json.loads(json.dumps(saved)), json.loads(json.dumps(now))  # tuples as the lists a header holds

    def short(v) -> str:
        text = json.dumps(v)
        return text if len(text) <= 80 else text[:77] + "..."

    keys = sorted(set(saved) | set(now))
    return [f"{k}: checkpoint {short(saved.get(k))}, now {short(now.get(k))}" for k in keys if saved.get(k) != now.get(k)]


def _resume_curriculum(env, table, cfg: TrackerConfig, log: Callable[[str], None]):
    """The `train_loop` hook that carries a checkpoint's sampling state onto `table` (module docstring)."""
    layout = SamplingLayout.of(env.bins, table.clip_ids)
    spec = tracker_spec(env).to_json()

    def carry(ckpt: pathlib.Path, header: dict):
        where = str(ckpt / CONFIG_FILE)
        meta = header.get("metadata", {})
        diffs = _observation_differences(meta.get(METADATA_KEY, {}), spec)
        if diffs:
            raise TrackerConfigError(f"{where}: cannot resume, the observation differs ({'; '.join(diffs)}); use another --out")
        if LAYOUT_KEY not in meta:
            if meta.get("library_fingerprint") == table.fingerprint():
                return None
            raise TrackerConfigError(f"{where}: the library changed and the checkpoint has no {LAYOUT_KEY!r}")
        saved = SamplingLayout.from_json(meta[LAYOUT_KEY], where)
        if saved == layout:
            return None
        from safetensors import safe_open

        with safe_open(str(ckpt / STATE_FILE), "numpy") as f:
            curriculum = {k.split("/", 1)[1]: f.get_tensor(k) for k in f.keys() if k.startswith("curriculum/")}
        rate, report = carry_fail_rates(saved, curriculum["sampling_fail_rate"], layout)
        log(f"tracker: the library differs from {ckpt.name}'s: {report.describe(table.clip_names)}; the envs start afresh")
        curriculum.update(carried_sampling_state(env.bins, cfg.env.sampling, rate))
        return curriculum

    return carry


def training_table(motions, env_cfg):
    """(the whole library, the reference table of its train split) from `motions` (a folder or file, or a
    sequence of them, mixed by `load_motion_set`), at the task's fps and tracked bodies."""
    library = load_motion_set(motions, fps=env_cfg.fps, held_out_fraction=env_cfg.held_out_fraction)
    return library, table_from_library(library.train(), env_cfg.fps, env_cfg.tracked_bodies)


def train_tracker(
    motions: str | os.PathLike | Sequence[str | os.PathLike],
    out: str | os.PathLike,
    cfg: TrackerConfig,
    *,
    max_minutes: float | None = None,
    resume: bool = True,
    progress_bar: bool = True,
    plot_interval_s: float | None = 300.0,
    log: Callable[[str], None] = print,
):
    """Train (or resume) the tracker on the train split of the motions in `motions`: a library folder, or
    several folders and files mixed into one library (`wbm.motion.loaders.load_motion_set`: e.g. the
    shipped library and a user's imported LAFAN1 / BONES-SEED clips; clip names must differ across them).

    Trains with `cfg.learner` (`cfg.algo`: PPO by default, or FlashSAC; both log the same
    episode, reward-term and curriculum columns). Returns the final train state.
    The CSV/PNG/checkpoints go under `out`.
    """
    t_start = time.monotonic()
    import jax

    from wbm.tracker.task import TrackingEnv

    validate_env_config(cfg.env)
    learner = cfg.learner
    run_dir = pathlib.Path(out)
    library, table = training_table(motions, cfg.env)
    run_dir.mkdir(parents=True, exist_ok=True)  # only once the inputs are read: a bad input leaves nothing behind
    fingerprint = table.fingerprint()
    saved_run = _check_resume(run_dir, cfg) if resume else None
    if not resume and (run_dir / CHECKPOINTS).exists():
        shutil.rmtree(run_dir / CHECKPOINTS)
        for name in (CSV_FILE, PNG_FILE):
            (run_dir / name).unlink(missing_ok=True)
    env = TrackingEnv(table, cfg.env)
    if resume:
        _record_layout_of_old_checkpoint(run_dir, saved_run, table, env.bins)
    atomic_write_json(run_dir / RUN_FILE, _run_record(cfg, motions, fingerprint, table.clip_names, table.clip_ids))
    log(
        f"tracker: {table.num_clips} train clips ({len(library) - table.num_clips} held out), {table.num_frames} frames "
        f"at {cfg.env.fps:g} Hz, {env.bins.num_bins} sampling bins; obs {env.policy_obs_size} (critic "
        f"{env.critic_obs_size}), {cfg.algo}, {learner.num_envs} envs x {learner.num_steps} steps per iteration; "
        f"JAX {jax.__version__} on {jax.default_backend()} ({len(jax.devices())} device(s))"
    )
    steps_per_iter = learner.num_envs * learner.num_steps
    metadata = {
        METADATA_KEY: tracker_spec(env).to_json(),
        "task": "g1_whole_body_tracking",
        "env_config": env_config_to_dict(cfg.env),
        "library_fingerprint": fingerprint,
        "train_clips": table.num_clips,
        LAYOUT_KEY: SamplingLayout.of(env.bins, table.clip_ids).to_json(),
    }
    logger = _make_logger(run_dir, cfg.train.iterations * steps_per_iter, progress_bar, plot_interval_s)
    budget_s = None if max_minutes is None else 60.0 * max_minutes
    last = {"iter_s": 0.0, "reported": 0, "first_read_s": None}

    def progress(env_steps: int, row: dict[str, float]) -> None:
        now = time.monotonic()
        logger(env_steps, row)
        it = int(row["iteration"])
        # The rows of the loop's first read (one `time/elapsed_s`) carry a rate that is mostly the compile (185 s
        # on an H100 at 4,096 envs): it says nothing of the next iteration.
        if last["first_read_s"] is None:
            last["first_read_s"] = row["time/elapsed_s"]
        elif row["time/elapsed_s"] != last["first_read_s"]:
            last["iter_s"] = steps_per_iter / max(row["time/env_steps_per_s"], 1e-9)
        last["reported"] += 1
        if last["reported"] <= 5 or it % 25 == 0:
            log(
                f"iter {it:5d}  {row.get('time/env_steps_per_s', float('nan')):10.0f} env steps/s  "
                f"ep len {row.get('episode/length', float('nan')):6.1f}  "
                f"return {row.get('episode/return', float('nan')):7.3f}  "
                f"mpjpe local {row.get('env/mpjpe_local_mm', float('nan')):6.1f} mm  "
                f"terminated {row.get('episode/terminated_frac', float('nan')):.2f}  "
                f"elapsed {now - t_start:6.0f} s"
            )

    def should_stop() -> bool:
        if budget_s is None:
            return False
        # Leave room for one more iteration (at the loop's rate over its last reads) and the final checkpoint.
        return time.monotonic() - t_start + 2.0 * last["iter_s"] + 15.0 > budget_s

    try:
        ts = train_loop(
            learner,
            env,
            jax.random.PRNGKey(cfg.train.seed),
            num_iterations=cfg.train.iterations,
            progress_fn=progress,
            checkpoint_dir=run_dir / CHECKPOINTS,
            checkpoint_every=cfg.train.checkpoint_every,
            resume=resume,
            curriculum_fn=SamplingUpdate(env.bins, cfg.env.sampling),
            iterations_per_call=cfg.train.iterations_per_call,
            keep_checkpoints=cfg.train.keep_checkpoints,
            metadata=metadata,
            checkpoint_env_state=cfg.train.save_env_state,
            should_stop=should_stop,
            checkpoint_seconds=None if cfg.train.checkpoint_minutes is None else 60.0 * cfg.train.checkpoint_minutes,
            resume_curriculum=_resume_curriculum(env, table, cfg, log),
        )
    finally:
        logger.close()
    log(f"tracker: stopped at iteration {int(ts.iteration)} of {cfg.train.iterations} after {time.monotonic() - t_start:.0f} s")
    return ts


def export_tracker(run_or_checkpoint: str | os.PathLike, ship: str | os.PathLike) -> pathlib.Path:
    """Write the policy of the newest checkpoint (or of a checkpoint dir) to `ship` (replacing it).

    The folder holds `config.json` (the checkpoint header without training-only state),
    `policy.safetensors` and, when the run has one, `curves.png`.
    """
    src = pathlib.Path(run_or_checkpoint)
    run_dir = src if (src / CHECKPOINTS).is_dir() else None
    ckpt = resolve_checkpoint(src)
    header = read_header(ckpt)
    header = {k: v for k, v in header.items() if k not in ("curriculum",)}
    header["metadata"] = {k: v for k, v in header.get("metadata", {}).items() if k != LAYOUT_KEY}  # training-only
    header["files"] = {"policy": POLICY_FILE}
    header["env_state"] = False
    header["exported_from"] = str(ckpt)
    ship = pathlib.Path(ship)
    ship.mkdir(parents=True, exist_ok=True)
    with atomic_path(ship / POLICY_FILE) as tmp:
        shutil.copyfile(ckpt / POLICY_FILE, tmp)
    atomic_write_json(ship / CONFIG_FILE, header)
    png = (run_dir or ckpt.parent.parent) / PNG_FILE
    if png.is_file():
        with atomic_path(ship / PNG_FILE) as tmp:
            shutil.copyfile(png, tmp)
    for stale in ("train_state.safetensors",):
        (ship / stale).unlink(missing_ok=True)
    return ship


def replot(run_dir: str | os.PathLike) -> bool:
    """Redraw `<run>/curves.png` from `<run>/progress.csv` (e.g. on the CPU after a GPU run)."""
    run_dir = pathlib.Path(run_dir)
    csv_path = run_dir / CSV_FILE
    if not csv_path.is_file():
        raise FileNotFoundError(f"{csv_path}: no progress CSV to plot")
    return plot_curves(csv_path, run_dir / PNG_FILE)


__all__ = ["CURVE_KEYS", "enable_compile_cache", "export_tracker", "plot_curves", "replot", "train_tracker"]
