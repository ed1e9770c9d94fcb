"""Evaluation episodes of a residual policy in MJX or MuJoCo C, their metrics and rollout files.

An evaluation episode follows the release's protocol: it starts at frame 0 of
the reference with the reference fingers, runs the deterministic policy (the
Gaussian mean, no observation noise) with the VOC at 0 and the perturbations
off and no deviation termination, to the end of the reference. The objects
start shifted by up to `init_object_noise` in x and y (`wbm eval residual` and
the trainer: 1 cm by default, so that the episodes differ; at 0, the release's
protocol, a deterministic policy in a deterministic simulator repeats one
rollout). `wbm.residual.metrics` then decides rollout success (paper sec. 5),
the completion ratio, task success, ADD-AUC and the rest from the recorded
trajectories; summaries state the number of episodes, the object noise and
the invalid (non-finite or blown-up) frames. Both simulators run the same task code (the
MuJoCo C backend jits the env's hooks, `wbm.sim.mujoco_c`). Either residual
task runs here (`wbm.residual.tasks.ResidualTask`): an episode is the env's
`evaluation_steps` long (the G1's without the training hold), and each recorded
state is compared with the reference frame `env.eval_frames` gives it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from collections.abc import Callable
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from wbm.fileio import atomic_write_text, check_output_folder
from wbm.geometry.distance import sample_surface
from wbm.geometry.kinematics import flat_parts
from wbm.geometry.spec import objects_to_json
from wbm.residual import metrics as M
from wbm.residual.config import ResidualEvalConfig
from wbm.residual.tasks import ResidualTask, build_task, check_trained_tracker, task_config_from_dict
from wbm.rl.checkpoint import Policy, RUN_CHECKPOINTS, load_checkpoint, mean_action
from wbm.rl.env import observation_sizes
from wbm.sim.contacts import contacts_to_world, read_contacts_mjdata, read_contacts_mjx
from wbm.sim.rollout import Rollout, save_rollout

Array = jax.Array

STEP_METRICS = (
    "err/object_pos",
    "err/object_rot",
    "err/wrist_pos",
    "contact/cws",
    "contact/missed",
    "contact/force_closure",
    "contact/position",
)
SURFACE_POINTS = 500  # per part (facts: DexMachina ADD)


@dataclasses.dataclass(frozen=True)
class EvalTrajectory:
    """E episodes of T frames (frame 0 = the reset state); numpy.

    Attributes:
      base_pos, base_quat: `(E, T, B, 3)`, `(E, T, B, 4)` the robot's floating bases (the two Sharpa wrists,
        the G1 pelvis); joint_pos `(E, T, J)` (`env.rollout_names()` order).
      part_pos, part_quat: `(E, T, K, 3)`, `(E, T, K, 4)`; hinge `(E, T, A)`.
      contact_pos_w, contact_normal_w: `(E, T, 2, K, L, 3)` robot contacts (None when not recorded);
        contact_mask `(E, T, 2, K, L)`.
      valid: `(E, T)` the state and every state before it pass the NaN guard (finite, no velocity past
        `PhysicsConfig.max_qvel`); metrics count the other frames as invalid.
      step_metrics: name -> `(E, T)` per-frame env metrics and `reward` (0 at frame 0).
    """

    base_pos: np.ndarray
    base_quat: np.ndarray
    joint_pos: np.ndarray
    part_pos: np.ndarray
    part_quat: np.ndarray
    hinge: np.ndarray
    valid: np.ndarray
    step_metrics: dict[str, np.ndarray]
    contact_pos_w: np.ndarray | None = None
    contact_normal_w: np.ndarray | None = None
    contact_mask: np.ndarray | None = None

    @property
    def num_episodes(self) -> int:
        return int(self.part_pos.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.part_pos.shape[1])


def _record(env: ResidualTask, qpos, xpos, xquat, readout, record_contacts: bool) -> dict[str, Any]:
    """One frame of one env (jnp or numpy inputs)."""
    part_pos, part_quat = xpos[env.part_body], xquat[env.part_body]
    out = {
        **env.record_robot(qpos),
        "part_pos": part_pos,
        "part_quat": part_quat,
        "hinge": env.hinge_angles(qpos),
    }
    if record_contacts:
        p, n = contacts_to_world(readout, part_pos, part_quat)
        out.update(contact_pos_w=p, contact_normal_w=n, contact_mask=readout.mask)
    return out


def evaluation_steps(env: ResidualTask, num_steps: int | None = None) -> int:
    """Control steps of an evaluation episode: the env's `eval_episode_steps` (the G1's evaluation starts
    skip the training hold) or its `episode_steps`, capped at `num_steps`."""
    full = int(getattr(env, "eval_episode_steps", env.episode_steps))
    return full if num_steps is None else int(min(num_steps, full))


def make_mjx_eval(
    env: ResidualTask,
    act_fn: Callable[[Any, Any, Any], Array],
    num_episodes: int,
    num_steps: int | None = None,
    record_contacts: bool = False,
) -> Callable[..., dict[str, Array]]:
    """A pure `run(params, normalizer, key, curriculum) -> arrays (E, T, ...)` of evaluation episodes in MJX.

    `act_fn(params, normalizer, obs) -> actions (E, A)` (e.g. `wbm.rl.checkpoint.mean_action` with
    its config bound). `num_steps` defaults to the whole episode (`evaluation_steps`). jit it, or
    vmap it over variants (params, normalizer, key and curriculum batched).
    """
    steps = evaluation_steps(env, num_steps)

    def frame(state) -> dict[str, Array]:
        d = state.data
        readout = read_contacts_mjx(env.contact_layout, d) if record_contacts else None
        rec = _record(env, d.qpos, d.xpos, d.xquat, readout, record_contacts)
        rec["finite"] = env.state_ok(d.qpos, d.qvel)  # the NaN guard's test: finite and no blow-up under way
        rec["metrics"] = {k: state.metrics[k] for k in STEP_METRICS}
        rec["metrics"]["reward"] = state.reward
        return rec

    def run(params, normalizer, key, curriculum) -> dict[str, Array]:
        keys = jax.random.split(key, num_episodes)
        states = jax.vmap(env.reset, in_axes=(0, None))(keys, curriculum)
        first = jax.vmap(frame)(states)

        def body(states, _):
            states = jax.vmap(env.step)(states, act_fn(params, normalizer, states.obs))
            return states, jax.vmap(frame)(states)

        _, rest = jax.lax.scan(body, states, None, length=steps)  # leaves (S, E, ...)
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b], 0).swapaxes(0, 1), first, rest)

    return run


def trajectory_from_arrays(arrays: dict[str, Any]) -> EvalTrajectory:
    """`EvalTrajectory` from the output of a `make_mjx_eval` run (device or numpy arrays, `(E, T, ...)`)."""
    a = jax.tree_util.tree_map(np.asarray, arrays)
    valid = np.cumprod(a["finite"].astype(bool), axis=1).astype(bool)
    return EvalTrajectory(
        base_pos=a["base_pos"],
        base_quat=a["base_quat"],
        joint_pos=a["joint_pos"],
        part_pos=a["part_pos"],
        part_quat=a["part_quat"],
        hinge=a["hinge"],
        valid=valid,
        step_metrics={k: np.where(valid, v, 0.0) for k, v in a["metrics"].items()},
        contact_pos_w=a.get("contact_pos_w"),
        contact_normal_w=a.get("contact_normal_w"),
        contact_mask=a.get("contact_mask"),
    )


class SimController(Protocol):
    """A controller that reads the simulator itself (e.g. `wbm.residual.scripted.ScriptedGrasp`), not only the observation."""

    def begin(self, backend: Any, state: Any) -> None:
        """A new episode in `backend` (a `wbm.sim.mujoco_c.MujocoBackend`) from its reset `state`."""

    def act(self, state: Any) -> Any:
        """The action `(A,)` of this step."""


def run_mujoco_eval(
    env: ResidualTask,
    policy: Callable[[Any], Any] | SimController,
    num_episodes: int,
    key: Array,
    curriculum: Any,
    num_steps: int | None = None,
    record_contacts: bool = True,
    on_episode: Callable[[int], None] | None = None,
    extra_metrics: tuple[str, ...] = (),
) -> EvalTrajectory:
    """Evaluation episodes one after another in MuJoCo C.

    `policy` is `policy(obs) -> action (A,)` (unbatched), or a `SimController`: `begin(backend, state)`
    after each reset, then `act(state)` every step. `extra_metrics` names env metrics (e.g. `term/cws`)
    recorded per step beside `STEP_METRICS` (in `step_metrics`)."""
    from wbm.sim.mujoco_c import MujocoBackend

    steps = evaluation_steps(env, num_steps)
    be = MujocoBackend(env)
    is_controller = hasattr(policy, "begin") and hasattr(policy, "act")
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    episodes = []
    for e, k in enumerate(jax.random.split(key, num_episodes)):
        state = be.reset(k, curriculum)
        if is_controller:
            policy.begin(be, state)
        frames, mets, finite = [], [], []

        def grab(state, first: bool) -> None:
            d = be.data
            readout = read_contacts_mjdata(be.layout, be.model, d) if record_contacts else None
            rec = _record(env, f32(d.qpos), f32(d.xpos), f32(d.xquat), readout, record_contacts)
            frames.append(jax.tree_util.tree_map(np.asarray, rec))
            m = {k2: (0.0 if first else float(state.metrics[k2])) for k2 in (*STEP_METRICS, *extra_metrics)}
            m["reward"] = 0.0 if first else float(state.reward)
            mets.append(m)
            finite.append(bool(env.state_ok(d.qpos, d.qvel)) and not (not first and float(state.metrics["nan_resets"]) > 0))

        grab(state, True)
        for _ in range(steps):
            state = be.step(state, np.asarray(policy.act(state) if is_controller else policy(state.obs), np.float32))
            grab(state, False)
        ep = {k2: np.stack([f[k2] for f in frames]) for k2 in frames[0]}
        ep["metrics"] = {k2: np.array([m[k2] for m in mets], np.float32) for k2 in mets[0]}
        ep["finite"] = np.array(finite)
        episodes.append(ep)
        if on_episode is not None:
            on_episode(e)
    stacked = {k2: np.stack([ep[k2] for ep in episodes]) for k2 in episodes[0] if k2 != "metrics"}
    stacked["metrics"] = {k2: np.stack([ep["metrics"][k2] for ep in episodes]) for k2 in episodes[0]["metrics"]}
    return trajectory_from_arrays(stacked)


# ---------------------------------------------------------------------------
# Metrics and files
# ---------------------------------------------------------------------------


def surface_points(env: ResidualTask, num_points: int = SURFACE_POINTS, seed: int = 0) -> np.ndarray:
    """`(K, P, 3)` points on each part's surface, part frame (for ADD)."""
    return np.stack([sample_surface(p, num_points, seed + k)[0] for k, p in enumerate(flat_parts(env.reference.objects))])


def reference_arrays(env: ResidualTask, num_records: int) -> dict[str, np.ndarray]:
    """The reference of the first `num_records` recorded states of an episode (`env.eval_frames`):
    part, robot (base_pos, base_quat, joint_pos) and hinge arrays `(T, ...)`."""
    r = env.reference
    frames = np.asarray(env.eval_frames(num_records))
    return {
        "part_pos": r.part_pos_w[frames],
        "part_quat": r.part_quat_w[frames],
        **env.reference_robot(frames),
        "hinge": r.articulation[frames],
        "interaction": r.interaction[frames],
    }


def summarize_trajectory(env: ResidualTask, traj: EvalTrajectory, points: np.ndarray | None = None) -> dict[str, Any]:
    """`wbm.residual.metrics.summarize` of `traj` against the env's reference, plus mean step metrics."""
    E, T = traj.num_episodes, traj.num_frames
    ref = reference_arrays(env, T)
    tile = lambda x: np.broadcast_to(x[None], (E, *x.shape))  # noqa: E731
    out = M.summarize(
        traj.part_pos,
        traj.part_quat,
        tile(ref["part_pos"]),
        tile(ref["part_quat"]),
        surface_points(env) if points is None else points,
        env.reference.root_parts,
        joint_pos=traj.hinge if env.num_hinges else None,
        ref_joint_pos=tile(ref["hinge"]) if env.num_hinges else None,
        valid=traj.valid,
        interaction=ref["interaction"],
        reference_frames=env.num_frames,
    )
    steps = traj.valid[:, 1:]
    for k, v in traj.step_metrics.items():
        out[f"mean/{k}"] = float(np.sum(v[:, 1:] * steps) / max(np.sum(steps), 1))
    return out


def save_eval_rollout(
    env: ResidualTask,
    traj: EvalTrajectory,
    path: str | pathlib.Path,
    simulator: str,
    summary: dict[str, Any],
    metadata: dict[str, Any],
) -> None:
    """`traj` as a `wbm.sim.rollout` file beside its reference (what `wbm view` plays)."""
    E, T = traj.num_episodes, traj.num_frames
    ref = reference_arrays(env, T)
    tile = lambda x: np.broadcast_to(np.asarray(x, np.float32)[None], (E, *np.shape(x))).copy()  # noqa: E731
    clean = lambda x: np.nan_to_num(np.asarray(x, np.float32), nan=0.0, posinf=0.0, neginf=0.0)  # noqa: E731
    pos_err, rot_err = M.object_errors(traj.part_pos, traj.part_quat, tile(ref["part_pos"]), tile(ref["part_quat"]))
    add = M.add_per_frame(surface_points(env), traj.part_pos, traj.part_quat, tile(ref["part_pos"]), tile(ref["part_quat"]))
    frame_metrics = {
        "object_pos_err": pos_err.mean(-1),
        "object_rot_err": rot_err.mean(-1),
        "add": add.mean(-1),
        "failed": M.frame_failed(pos_err, rot_err, traj.valid).astype(np.float32),
        **{k.replace("/", "_"): v for k, v in traj.step_metrics.items()},
    }
    base_names, joint_names = env.rollout_names()
    r = Rollout(
        robot=env.robot_name,
        simulator=simulator,
        fps=float(env.reference.fps),
        base_names=base_names,
        base_pos=clean(traj.base_pos),
        base_quat=clean(traj.base_quat),
        joint_names=joint_names,
        joint_pos=clean(traj.joint_pos),
        objects_json=objects_to_json(env.reference.objects),
        object_pos=clean(traj.part_pos),
        object_quat=clean(traj.part_quat),
        ref_object_pos=tile(ref["part_pos"]),
        ref_object_quat=tile(ref["part_quat"]),
        ref_base_pos=tile(ref["base_pos"]),
        ref_base_quat=tile(ref["base_quat"]),
        ref_joint_pos=tile(ref["joint_pos"]),
        contact_pos_w=None if traj.contact_pos_w is None else clean(traj.contact_pos_w),
        contact_normal_w=None if traj.contact_normal_w is None else clean(traj.contact_normal_w),
        contact_mask=None if traj.contact_mask is None else np.asarray(traj.contact_mask, bool),
        metrics={k: clean(v) for k, v in frame_metrics.items()},
        summary=summary,
        metadata=metadata if env.reference.table_height is None else {"table_height": float(env.reference.table_height), **metadata},
    )
    # The base quaternion of a non-finite frame became 0: keep the file valid (unit quaternions).
    for q in (r.base_quat, r.object_quat):
        bad = np.linalg.norm(q, axis=-1) < 1e-6
        q[bad] = np.array([1.0, 0.0, 0.0, 0.0], np.float32)
    save_rollout(r, path)


def summary_markdown(title: str, summaries: dict[str, dict[str, Any]], extra: dict[str, Any] | None = None) -> str:
    """A markdown table of the main metrics, one row per run."""
    cols = (
        "task_success", "completion_ratio", "frames_before_failure", "add_auc", "sp_sr", "mp_sr", "jpe_deg", "rpe_cm",
        "mppe_cm", "object_rise_cm", "ref_object_rise_cm", "max_rot_err_deg", "invalid_frames", "episodes", "object_noise_m",
    )
    fmt = lambda v: "–" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))  # noqa: E731
    lines = [f"# {title}", ""]
    for k, v in (extra or {}).items():
        lines.append(f"- {k}: {v}")
    if extra:
        lines.append("")
    lines.append("| run | " + " | ".join(cols) + " |")
    lines.append("|---|" + "---|" * len(cols))
    for name, s in summaries.items():
        lines.append(f"| {name} | " + " | ".join(fmt(s.get(c)) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_summary(path_json: pathlib.Path, data: dict[str, Any]) -> None:
    atomic_write_text(path_json, json.dumps(data, indent=2, sort_keys=True, default=float) + "\n")


# ---------------------------------------------------------------------------
# `wbm eval residual`
# ---------------------------------------------------------------------------


def load_checkpoint_env(checkpoint: str | pathlib.Path, demo: str | pathlib.Path | None = None):
    """(env, Checkpoint) of a residual checkpoint (either task): the task rebuilt from its metadata.

    A G1 checkpoint also names its plan, its tracker checkpoint and its tracker command, if any; they must exist here.
    """
    ckpt = load_checkpoint(checkpoint)  # a checkpoint, a run's checkpoints/ folder or the run folder
    meta = ckpt.metadata
    if meta.get("robot") not in ("sharpa_bimanual", "g1_dex3") or "task" not in meta:
        raise ValueError(f"{ckpt.path}: not a residual checkpoint (metadata robot {meta.get('robot')!r}, task entry {'task' in meta})")
    cfg = task_config_from_dict(meta["robot"], meta["task"], source=f"{ckpt.path}/config.json: metadata.task")
    if demo is not None:
        cfg = dataclasses.replace(cfg, demo=str(demo))
    if not pathlib.Path(cfg.demo).is_file():
        raise ValueError(f"{ckpt.path}: its demo {cfg.demo} is not a file here; pass --demo")
    for field in ("plan", "tracker", "tracker_command"):
        if getattr(cfg, field, None) is not None and not pathlib.Path(getattr(cfg, field)).exists():
            raise ValueError(f"{ckpt.path}: metadata.task.{field} {getattr(cfg, field)} does not exist here")
    env = build_task(cfg)
    check_trained_tracker(meta, env, f"{ckpt.path}/config.json")

    sizes = observation_sizes(env)
    if sizes != ckpt.obs_sizes:
        raise ValueError(f"{ckpt.path}: the checkpoint's obs sizes {ckpt.obs_sizes} differ from the task's {sizes}")
    return env, ckpt


def evaluate_checkpoint(
    checkpoint: str | os.PathLike,
    opts: ResidualEvalConfig = ResidualEvalConfig(),
    demo: str | os.PathLike | None = None,
    out: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Evaluate `checkpoint` (a checkpoint, a run or its checkpoints/ folder) as `opts` says; writes
    `<out>/rollout.npz`, `summary.json`, `summary.md` (default `out`: `<run>/eval_<sim>`) and returns the summary.

    `demo`: this demo file instead of the one the checkpoint records. The output folder is checked
    before any episode runs.
    """
    import time

    if opts.episodes < 1:
        raise ValueError(f"episodes {opts.episodes}, expected >= 1")
    t0 = time.monotonic()
    env, ckpt = load_checkpoint_env(checkpoint, demo)
    run_dir = ckpt.path.parent.parent if ckpt.path.parent.name == RUN_CHECKPOINTS else ckpt.path.parent
    out = check_output_folder(pathlib.Path(out) if out is not None else run_dir / f"eval_{opts.sim}")
    out.mkdir(parents=True, exist_ok=True)
    cur = env.eval_curriculum(opts.object_noise)
    for k, v in ckpt.metadata.get("task", {}).get("weights", {}).items():
        cur["w/" + k] = jnp.asarray(v, jnp.float32)  # the run's own weights: its reward terms in the metrics
    key = jax.random.PRNGKey(opts.seed)
    if opts.sim == "mjx":
        run = make_mjx_eval(
            env, lambda p, n, o: mean_action(ckpt.config, p, n, o), opts.episodes, opts.steps, record_contacts=opts.contacts
        )
        arrays = jax.device_get(jax.jit(run)(ckpt.params, ckpt.normalizer, key, cur))
        traj = trajectory_from_arrays(arrays)
    else:
        policy = Policy(ckpt)
        traj = run_mujoco_eval(
            env, policy, opts.episodes, key, cur, opts.steps, record_contacts=opts.contacts,
            on_episode=lambda e: print(f"episode {e + 1}/{opts.episodes} done", flush=True),
        )
    summary = summarize_trajectory(env, traj)
    summary.update(
        checkpoint=str(ckpt.path),
        iteration=ckpt.iteration,
        env_steps=ckpt.env_steps,
        simulator=opts.sim,
        contact_reward=ckpt.metadata.get("contact_reward"),
        variant=ckpt.metadata.get("variant"),
        object_noise_m=opts.object_noise,
        seconds=time.monotonic() - t0,
    )
    n = min(opts.rollout_episodes, traj.num_episodes)
    part = EvalTrajectory(
        **{
            f.name: (getattr(traj, f.name)[:n] if isinstance(getattr(traj, f.name), np.ndarray) else getattr(traj, f.name))
            for f in dataclasses.fields(EvalTrajectory)
            if f.name != "step_metrics"
        },
        step_metrics={k: v[:n] for k, v in traj.step_metrics.items()},
    )
    meta = {"checkpoint": str(ckpt.path), "demo": env.cfg.demo}
    if getattr(env.cfg, "plan", None):
        meta["plan"] = env.cfg.plan
    if env.scene.table is not None:
        meta["table"] = dataclasses.asdict(env.scene.table)  # `wbm view` draws it
    save_eval_rollout(env, part, out / "rollout.npz", opts.sim, summary, meta)
    write_summary(out / "summary.json", summary)

    title = f"{ckpt.metadata.get('variant', ckpt.path.name)} on {pathlib.Path(env.cfg.demo).stem} ({opts.sim})"
    atomic_write_text(out / "summary.md", summary_markdown(title, {summary.get("variant") or "run": summary}))
    print(
        f"{title}: completion ratio {summary['completion_ratio']:.3f} ({summary['rollout_successes']}/{summary['episodes']} rollouts "
        f"succeed; task success {summary['task_success']:.0f}), ADD-AUC {summary['add_auc']:.3f}, "
        f"MP-SR {summary['mp_sr']:.3f}, {summary['invalid_frames']} invalid frames over {traj.num_episodes} episodes "
        f"(objects shifted by up to {100 * opts.object_noise:g} cm) -> {out}/rollout.npz, summary.json",
        flush=True,
    )
    return summary
