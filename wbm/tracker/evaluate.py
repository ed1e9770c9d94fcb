"""Held-out evaluation of a tracker: MJX and MuJoCo C, per-clip metrics, rollouts, a markdown table.

Every held-out clip (never trained on) is tracked once from its first frame,
without noise, randomization or pushes (`eval_env_config`), until the clip ends
or the robot fails; with `start_s`, also entered mid-clip (`entered_at`: the robot
placed on a later reference frame, velocities included, as training's resets do).
Per clip:

* `success`: no failure termination over the whole clip (the clip's end is reached);
* `mpjpe_local_mm`: mean over steps and tracked bodies of |(p - p_pelvis) - (p_ref - p_ref,pelvis)|
  (root-relative positions, world axes), mm;
* `mpjpe_global_mm`: mean |p - p_ref|, mm;
* `wrist_err_global_mm`: mean |p - p_ref| of the two wrists (`*_wrist_yaw_link`), world frame, mm: where
  the hands are against where the plan put them (what a manipulation residual on the tracker inherits);
* `anchor_pos_err_m`, `anchor_ori_err_rad`: torso position and geodesic angle errors;
* `foot_slide_cm_per_frame`: `wbm.motion.metrics` foot sliding of the achieved motion (cm per 20 ms frame);

averaged over the steps that were tracked (a failed clip counts until its failure).
The summary averages clips equally. The same policy and task code run in both
simulators (`wbm.sim.mujoco_c.MujocoBackend`), so MJX vs MuJoCo C differences
are the simulators' (the sim-to-sim check).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from collections.abc import Callable, Sequence

import numpy as np

from robots.g1_dex3 import constants as c
from robots.g1_dex3.model import qpos_indices
from wbm.errors import UsageError
from wbm.fileio import atomic_write_json, atomic_write_text
from wbm.motion.format import Motion, slice_motion
from wbm.motion.loaders import MotionLibrary, load_motion_set
from wbm.motion.metrics import motion_metrics
from wbm.sim.rollout import Rollout, save_rollout
from wbm.tracker.config import env_config_from_dict, eval_env_config
from wbm.tracker.policy import TrackerPolicy
from wbm.tracker.reference import table_from_library
from wbm.tracker.terms import TERMINATIONS

SIMULATORS = ("mjx", "mujoco_c")
STEP_METRICS = (
    "mpjpe_local_mm", "mpjpe_global_mm", "wrist_err_global_mm", "anchor_pos_err_m", "anchor_ori_err_rad", "joint_pos_err_rad",
)


MIN_WINDOW_S = 1.0
"""A mid-clip entry is evaluated only if it leaves at least this much of the clip (s)."""


def entered_at(library: MotionLibrary, start_s: Sequence[float]) -> MotionLibrary:
    """Every clip entered at each of `start_s` (s from its first frame): the window from frame round(s x fps) to
    the clip's end, named `<clip>@<s>s` (at 0: the clip itself, whatever its length); a later start leaving less
    than `MIN_WINDOW_S` is dropped. The reference velocities at a window's first frame come from its own frames
    (`table_from_library`), so an entry mid-walk starts the robot moving, as a mid-clip training reset does."""
    if not start_s or any(s < 0 for s in start_s):
        raise UsageError(f"entered_at: start times must be >= 0 s, got {tuple(start_s)}")
    names, clips, held = [], [], []
    for name, clip, h in zip(library.names, library.clips, library.held_out):
        for s in start_s:
            first = int(round(s * clip.fps))
            if first > 0 and clip.num_frames - first < MIN_WINDOW_S * clip.fps:
                continue
            names.append(name if first == 0 else f"{name}@{s:g}s")
            clips.append(clip if first == 0 else slice_motion(clip, first, clip.num_frames))
            held.append(h)
    if not clips:
        raise UsageError(
            f"no clip is longer than {min(start_s):g} + {MIN_WINDOW_S:g} s: nothing to enter at {tuple(start_s)} s"
        )
    return MotionLibrary(names=tuple(names), clips=tuple(clips), held_out=tuple(held))


@dataclasses.dataclass(frozen=True)
class ClipResult:
    """One clip in one simulator."""

    clip: str
    simulator: str
    steps: int  # control steps of the clip (frames - 1)
    steps_tracked: int  # steps until the episode ended
    success: bool
    failure: str  # "" or the termination that fired (`wbm.tracker.terms.TERMINATIONS`, or "nan")
    mpjpe_local_mm: float
    mpjpe_global_mm: float
    wrist_err_global_mm: float
    anchor_pos_err_m: float
    anchor_ori_err_rad: float
    joint_pos_err_rad: float
    foot_slide_cm_per_frame: float
    ref_foot_slide_cm_per_frame: float


def _episode(terminated: np.ndarray, truncated: np.ndarray) -> tuple[int, bool]:
    """(steps until the first done, whether it ended by truncation only) from `(T,)` flags."""
    done = np.nonzero(terminated | truncated)[0]
    if done.size == 0:
        return len(terminated), False
    t = int(done[0])
    return t + 1, bool(truncated[t] and not terminated[t])


def _failure(metrics: dict[str, np.ndarray], t: int, success: bool) -> str:
    if success:
        return ""
    for name in TERMINATIONS:
        key = f"termination/{name}"
        if key in metrics and metrics[key][t] > 0.5:
            return name
    if "nan_resets" in metrics and metrics["nan_resets"][t] > 0.5:
        return "nan"
    return "unfinished"


def _foot_slide(env, qpos: np.ndarray) -> float:
    if qpos.shape[0] < 2:
        return 0.0
    quat = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    motion = Motion(
        fps=float(env.cfg.fps),
        root_pos=qpos[:, 0:3],
        root_quat=quat,
        joint_pos=qpos[:, env.body_qadr],
        hand_joint_pos=qpos[:, env.hand_qadr],
    )
    return float(motion_metrics(motion)["foot_slide_mean_cm_per_frame"])


def clip_result(env, clip: int, simulator: str, qpos: np.ndarray, metrics: dict[str, np.ndarray], terminated, truncated) -> ClipResult:
    """Summarize one rollout: qpos `(T+1, nq)` (reset first), per-step metrics and flags `(T,)`."""
    steps, success = _episode(np.asarray(terminated, bool), np.asarray(truncated, bool))
    ref_q = env.reference_qpos(clip)
    mean = {k: float(np.mean(metrics[k][:steps])) if steps else 0.0 for k in STEP_METRICS}
    return ClipResult(
        clip=env.table.clip_names[clip],
        simulator=simulator,
        steps=int(env.table.clip_length[clip]) - 1,
        steps_tracked=steps,
        success=success,
        failure=_failure(metrics, steps - 1, success) if steps else "unfinished",
        foot_slide_cm_per_frame=_foot_slide(env, qpos[: steps + 1]),
        ref_foot_slide_cm_per_frame=_foot_slide(env, ref_q[: steps + 1]),
        **mean,
    )


def rollout_file(env, clip: int, simulator: str, qpos: np.ndarray, metrics: dict[str, np.ndarray], result: ClipResult, metadata: dict):
    """A `wbm.sim.rollout.Rollout` of the tracked frames with the reference beside it."""
    n = result.steps_tracked + 1
    q = qpos[:n]
    ref = env.reference_qpos(clip)[:n]
    cols = qpos_indices(env.mj_model, c.ALL_JOINTS)
    per_frame = {k: np.concatenate([[0.0], np.asarray(metrics[k][: n - 1], np.float64)])[None] for k in STEP_METRICS}
    return Rollout(
        robot="g1_dex3",
        simulator=simulator,
        fps=float(env.cfg.fps),
        base_names=(c.ROOT_BODY,),
        base_pos=q[None, :, None, 0:3],
        base_quat=q[None, :, None, 3:7],
        joint_names=c.ALL_JOINTS,
        joint_pos=q[None, :, cols],
        ref_base_pos=ref[None, :, None, 0:3],
        ref_base_quat=ref[None, :, None, 3:7],
        ref_joint_pos=ref[None, :, cols],
        metrics=per_frame,
        summary=dataclasses.asdict(result),
        metadata=metadata,
    )


def rollout_mujoco_c(backend, act: Callable, clip: int, seed: int = 0):
    """One clip in MuJoCo C (a `MujocoBackend` of the env): (qpos `(T+1, nq)`, metrics `{name: (T,)}`,
    terminated, truncated)."""
    import jax

    env = backend.env
    steps = int(env.table.clip_length[clip]) - 1
    out = backend.rollout(lambda obs: act(obs["policy"]), jax.random.PRNGKey(seed), steps, curriculum=env.forced_curriculum(clip))
    metrics = {k[len("metrics/") :]: v for k, v in out.items() if k.startswith("metrics/")}
    return out["qpos"], metrics, out["terminated"], out["truncated"]


def rollouts_mjx(env, act: Callable, clips: Sequence[int], batch: int, seed: int = 0):
    """All `clips` in MJX, `batch` envs at a time (one compile): a list of per-clip tuples as `rollout_mujoco_c`."""
    import jax
    import jax.numpy as jnp

    clips = list(clips)
    horizon = int(max(env.table.clip_length[i] for i in clips)) - 1
    reset = jax.jit(jax.vmap(env.reset))

    @jax.jit
    def run(state):
        def body(s, _):
            s = jax.vmap(env.step)(s, act(s.obs["policy"]))
            return s, (s.data.qpos, s.metrics, s.terminated, s.truncated)

        return jax.lax.scan(body, state, None, length=horizon)[1]

    results = []
    for lo in range(0, len(clips), batch):
        chunk = clips[lo : lo + batch]
        padded = chunk + [chunk[0]] * (batch - len(chunk))  # a constant batch shape: one compile
        curs = [env.forced_curriculum(i) for i in padded]
        cur = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *curs)
        keys = jax.random.split(jax.random.PRNGKey(seed + lo), batch)
        state = reset(keys, cur)
        q0 = np.asarray(state.data.qpos)
        qs, ms, term, trunc = jax.device_get(run(state))
        for j, i in enumerate(chunk):
            steps = int(env.table.clip_length[i]) - 1
            qpos = np.concatenate([q0[j : j + 1], np.asarray(qs)[:steps, j]], axis=0).astype(np.float64)
            metrics = {k: np.asarray(v)[:steps, j] for k, v in ms.items()}
            results.append((qpos, metrics, np.asarray(term)[:steps, j], np.asarray(trunc)[:steps, j]))
    return results


def summarize(results: Sequence[ClipResult]) -> dict[str, float]:
    """Clip-averaged summary."""
    if not results:
        return {}
    f = lambda k: float(np.mean([getattr(r, k) for r in results]))
    return {
        "clips": len(results),
        "success_rate": float(np.mean([r.success for r in results])),
        "mpjpe_local_mm": f("mpjpe_local_mm"),
        "mpjpe_global_mm": f("mpjpe_global_mm"),
        "wrist_err_global_mm": f("wrist_err_global_mm"),
        "anchor_pos_err_m": f("anchor_pos_err_m"),
        "anchor_ori_err_rad": f("anchor_ori_err_rad"),
        "joint_pos_err_rad": f("joint_pos_err_rad"),
        "foot_slide_cm_per_frame": f("foot_slide_cm_per_frame"),
        "ref_foot_slide_cm_per_frame": f("ref_foot_slide_cm_per_frame"),
        "tracked_frac": float(np.sum([r.steps_tracked for r in results]) / max(1, np.sum([r.steps for r in results]))),
    }


def markdown_table(by_sim: dict[str, list[ClipResult]], checkpoint: str, held_out: bool = True) -> str:
    """Summary per simulator, then one row per clip."""
    lines = [
        "# Tracker evaluation on held-out clips" if held_out else "# Tracker evaluation",
        "",
        f"Checkpoint: `{checkpoint}`. Each clip from its first frame, no noise, randomization or pushes.",
        "",
        "| simulator | clips | success | MPJPE local (mm) | MPJPE global (mm) | wrists global (mm) | anchor pos (m) | anchor ori (rad) | foot slide (cm/frame) | reference foot slide |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sim, results in by_sim.items():
        s = summarize(results)
        lines.append(
            f"| {sim} | {s['clips']} | {s['success_rate']:.3f} | {s['mpjpe_local_mm']:.1f} | {s['mpjpe_global_mm']:.1f} | "
            f"{s['wrist_err_global_mm']:.1f} | {s['anchor_pos_err_m']:.3f} | {s['anchor_ori_err_rad']:.3f} | {s['foot_slide_cm_per_frame']:.3f} | "
            f"{s['ref_foot_slide_cm_per_frame']:.3f} |"
        )
    lines += [
        "",
        "| clip | simulator | success | failure | steps tracked | MPJPE local | MPJPE global | wrists global | anchor pos | anchor ori | foot slide |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sim, results in by_sim.items():
        for r in results:
            lines.append(
                f"| {r.clip} | {sim} | {'yes' if r.success else 'no'} | {r.failure or '-'} | {r.steps_tracked}/{r.steps} | "
                f"{r.mpjpe_local_mm:.1f} | {r.mpjpe_global_mm:.1f} | {r.wrist_err_global_mm:.1f} | {r.anchor_pos_err_m:.3f} | {r.anchor_ori_err_rad:.3f} | "
                f"{r.foot_slide_cm_per_frame:.3f} |"
            )
    return "\n".join(lines) + "\n"


def evaluate_tracker(
    checkpoint: str | os.PathLike,
    motions: str | os.PathLike | Sequence[str | os.PathLike],
    out: str | os.PathLike,
    simulators: Sequence[str] = ("mujoco_c",),
    max_clips: int | None = None,
    batch: int = 4,
    seed: int = 0,
    write_rollouts: bool = True,
    log: Callable[[str], None] = print,
    held_out: bool = True,
    start_s: Sequence[float] = (0.0,),
) -> dict[str, list[ClipResult]]:
    """Evaluate `checkpoint` on the clips of `motions` (a library folder, or motion files and
    folders: `wbm.motion.loaders.load_motion_set`), only their held-out split when `held_out`, each
    entered at every time of `start_s` (`entered_at`; `max_clips` counts clips before that); writes
    `out/results.md`, `out/results.json` and `out/rollouts/<simulator>/<clip>.npz`."""
    import jax

    from wbm.tracker.task import TrackingEnv

    for sim in simulators:
        if sim not in SIMULATORS:
            raise ValueError(f"evaluate_tracker: simulator {sim!r} is not one of {SIMULATORS}")
    policy = TrackerPolicy.load(checkpoint)
    meta = policy.checkpoint.metadata
    if "env_config" not in meta:
        raise ValueError(f"{policy.checkpoint.path}: metadata has no 'env_config' (not written by train_tracker)")
    cfg = eval_env_config(env_config_from_dict(meta["env_config"], where=f"{policy.checkpoint.path}/config.json"))
    library = load_motion_set(motions, fps=cfg.fps, held_out_fraction=cfg.held_out_fraction)
    if held_out:
        num_all, library = len(library), library.test()
        if not len(library):
            raise UsageError(
                f"{motions}: none of its {num_all} clips is in the held-out split; evaluate them all without --held-out"
            )
    if max_clips is not None:
        library = dataclasses.replace(
            library, names=library.names[:max_clips], clips=library.clips[:max_clips], held_out=library.held_out[:max_clips]
        )
    library = entered_at(library, start_s)
    table = table_from_library(library, cfg.fps, cfg.tracked_bodies)
    env = TrackingEnv(table, cfg)
    act = jax.jit(policy.action)
    out = pathlib.Path(out)
    by_sim: dict[str, list[ClipResult]] = {}
    clip_ids = list(range(table.num_clips))
    metadata = {"checkpoint": str(policy.checkpoint.path), "iteration": policy.checkpoint.iteration, "seed": seed}
    for sim in simulators:
        log(f"eval {sim}: {len(clip_ids)} {'held-out ' if held_out else ''}clips")
        if sim == "mjx":
            runs = rollouts_mjx(env, act, clip_ids, batch, seed)
        else:
            from wbm.sim.mujoco_c import MujocoBackend

            backend = MujocoBackend(env)
            runs = [rollout_mujoco_c(backend, act, i, seed) for i in clip_ids]
        results = []
        for i, (qpos, metrics, term, trunc) in zip(clip_ids, runs):
            r = clip_result(env, i, sim, qpos, metrics, term, trunc)
            results.append(r)
            log(
                f"  {r.clip:28s} {'ok  ' if r.success else 'FAIL'} {r.steps_tracked:4d}/{r.steps:4d} steps  "
                f"mpjpe local {r.mpjpe_local_mm:6.1f} mm  global {r.mpjpe_global_mm:6.1f} mm"
            )
            if write_rollouts:
                save_rollout(rollout_file(env, i, sim, qpos, metrics, r, {**metadata, "clip": r.clip}), out / "rollouts" / sim / f"{pathlib.Path(r.clip).name}.npz")
        by_sim[sim] = results
    atomic_write_text(out / "results.md", markdown_table(by_sim, str(policy.checkpoint.path), held_out))
    atomic_write_json(
        out / "results.json",
        {"checkpoint": str(policy.checkpoint.path), "summary": {s: summarize(r) for s, r in by_sim.items()},
         "clips": {s: [dataclasses.asdict(x) for x in r] for s, r in by_sim.items()}},
    )
    return by_sim
