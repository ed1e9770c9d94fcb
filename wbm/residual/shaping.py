"""Iterative reference shaping: a tracker command whose body joints put the frozen tracker's wrists on the plan's.

On the demos' plans the frozen tracker tracks every frame but leaves its wrists
12-15 cm from the plan's: it does not follow the plans' fast forward lean, its
pelvis stays ~11 cm behind (box_lift, MuJoCo C, `docs/results.md`). A residual
policy would have to learn to close that gap before it can learn to grasp.
Shaping closes it offline, as iterative learning control on the tracker's
*command*: the plan stays the task's target (rewards, evaluation, the
residual's observation of the wrists and objects) while the tracker is fed body
joints corrected so that its actual wrists land on the plan's:

1. roll out the frozen tracker on the command (first: the plan) in MuJoCo C,
   the G1 task's own backend (`wbm.residual.evaluate.run_mujoco_eval`): frame
   0, VOC 0, zero residual, the objects present;
2. per frame `f`, the wrists' error to the plan, `e = [p* - p; w log(q* q^-1)]`
   for both hands (world frame, `w = rotation_weight` m/rad), and the damped
   least-squares joint step of the waist and arm joints at the *robot's* state
   of that frame (the tracker follows a joint change with the robot's own
   kinematics, so its Jacobian is the one that maps the change onto the
   wrists): `dq = J^T (J J^T + lambda^2 I)^-1 e`;
3. `correction(f) += gain x dq(f + lead)` (the tracker lags its command by
   0-5 frames, `lead` looks that far ahead), smoothed by a zero-phase Gaussian
   of `smooth_s`, its rate limited to `max_rate`, its size to `max_correction`,
   the command clipped to the joints' soft limits; the anchor the tracker
   observes is the forward kinematics of the shaped joints on the plan's pelvis
   (`wbm.residual.g1_reference.with_tracker_command`); repeat. An update
   that makes the mean wrist error worse (the tracker's feet shuffle 5-13 cm,
   differently from one command to the next) is undone: the next one starts
   again from the best command with half the step (backtracking).

The correction lives on the plan's own frame grid (the command is a plan-format
file with the plan's frames, rate, robot frame and pelvis:
`wbm.residual.g1_reference.check_tracker_command`), so that what is shaped is
exactly what the task loads from the file (`G1ResidualConfig.tracker_command`).
The best iteration's command is returned.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import mujoco
import numpy as np

from robots.g1_dex3 import constants as c
from wbm.math import quat_conj, quat_mul, quat_to_rotvec
from wbm.motion.kinematics import g1_mj_model
from wbm.motion.plan import file_sha256, load_plan, save_plan
from wbm.residual.evaluate import run_mujoco_eval
from wbm.residual.g1_reference import load_g1_reference, with_tracker_command
from wbm.residual.scripted import feasibility_row
from wbm.tracker.policy import TrackerPolicy

COMMAND_SUFFIX = ".command.npz"


@dataclasses.dataclass(frozen=True)
class ShapingConfig:
    """Settings of `shape_tracker_command` (module docstring)."""

    iterations: int = 4
    """Shaping updates (each one rollout of the tracker; the plan's rollout comes first)."""
    joints: tuple[str, ...] = c.WAIST_JOINTS + c.ARM_JOINTS
    """Body joints the correction moves: the waist leans the trunk toward the table, the arms reach."""
    gain: float = 0.7
    """Share of each frame's damped least-squares step added per iteration."""
    damping: float = 0.05
    """lambda of the damped least squares (m), as `ScriptedGraspConfig.ik_damping`."""
    rotation_weight: float = 0.2
    """m per rad: the wrist orientation error's weight against its position error (as the scripted residual's)."""
    lead_steps: int = 2
    """Control steps the correction of frame f looks ahead for its error: the shipped tracker's arm and waist joints
    follow the plan's with a best-fit lag of 0-5 steps (median 2; box_lift, MuJoCo C, zero residual)."""
    smooth_s: float = 0.1
    """s: sigma of the zero-phase Gaussian that smooths each update over time (no new jerk)."""
    max_rate: float = 2.0
    """rad/s: the largest rate of change of the correction of any joint."""
    max_correction: float = 0.8
    """rad: the largest |correction| of any joint."""
    limit_factor: float = 0.9
    """The command stays inside this central share of each joint's range (the task's soft limits), or where the plan
    itself is when the plan is outside it."""
    steps: int | None = None
    """Control steps of each rollout (default: the whole plan); the frames after it are not corrected."""


@dataclasses.dataclass
class _Recorder:
    """A zero residual that records the simulator's state before every step (a `SimController`)."""

    action_size: int
    backend: Any = None
    qpos: list = dataclasses.field(default_factory=list)

    def begin(self, backend, state) -> None:
        self.backend, self.qpos = backend, []

    def act(self, state) -> np.ndarray:
        self.qpos.append(self.backend.data.qpos.copy())
        return np.zeros(self.action_size, np.float32)


def tracker_rollout(env, steps: int | None = None, object_noise: float = 0.0, key=None):
    """The frozen tracker alone (zero residual) from frame 0 at VOC 0 in MuJoCo C: `(EvalTrajectory, qpos (T, nq))`,
    record `i` at reference frame `i`."""
    rec = _Recorder(env.action_size)
    key = jax.random.PRNGKey(0) if key is None else key
    traj = run_mujoco_eval(env, rec, 1, key, env.eval_curriculum(object_noise), num_steps=steps)
    qpos = np.array([*rec.qpos, rec.backend.data.qpos.copy()])  # (T, nq): the last state too
    return traj, qpos


def _rotation_error_w(q_target: np.ndarray, q: np.ndarray) -> np.ndarray:
    """`(..., 3)` rotation vector of `q_target q^-1` (world frame), wxyz."""
    return np.asarray(quat_to_rotvec(quat_mul(np.asarray(q_target), quat_conj(np.asarray(q)))), np.float64)


def wrist_steps(env, qpos: np.ndarray, joints: tuple[str, ...], damping: float, rotation_weight: float):
    """Per recorded state `(T, nq)`: the damped least-squares step `(T, n)` of `joints` toward the plan's wrist poses
    at that frame (the floating base held), the wrists' position error `(T, 2)` m and orientation error `(T, 2)` rad."""
    m = env.mj_model
    d = mujoco.MjData(m)
    r = env.reference
    cols = np.array([m.jnt_dofadr[m.joint(j).id] for j in joints], np.int64)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    T = qpos.shape[0]
    steps, pos_err, rot_err = np.zeros((T, len(joints))), np.zeros((T, 2)), np.zeros((T, 2))
    for f in range(T):
        d.qpos[:] = qpos[f]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        rows, errs = [], []
        for h, body in enumerate(env.wrist_body):
            mujoco.mj_jacBody(m, d, jacp, jacr, int(body))
            e_pos = np.asarray(r.wrist_pos_w[f], np.float64)[h] - d.xpos[body]
            e_rot = _rotation_error_w(np.asarray(r.wrist_quat_w[f, h], np.float64), d.xquat[body])
            rows += [jacp[:, cols].copy(), rotation_weight * jacr[:, cols]]
            errs += [e_pos, rotation_weight * e_rot]
            pos_err[f, h], rot_err[f, h] = np.linalg.norm(e_pos), np.linalg.norm(e_rot)
        J, e = np.concatenate(rows), np.concatenate(errs)  # (12, n), (12,)
        steps[f] = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), e)
    return steps, pos_err, rot_err


def smoothed(x: np.ndarray, fps: float, sigma_s: float) -> np.ndarray:
    """`x (T, J)` smoothed over time by a zero-phase Gaussian of `sigma_s` seconds (the ends held)."""
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(np.asarray(x, np.float64), sigma_s * fps, axis=0, mode="nearest") if sigma_s > 0 else np.asarray(x, np.float64)


def rate_limited(x: np.ndarray, fps: float, max_rate: float) -> np.ndarray:
    """`x (T, J)` with its rate of change limited to `max_rate` per second: the mean of a forward and a backward
    limiter (zero-phase, and within the limit as a mean of two signals that are)."""
    step = max_rate / fps

    def limit(z):
        out = np.array(z, np.float64)
        for t in range(1, len(out)):
            out[t] = out[t - 1] + np.clip(out[t] - out[t - 1], -step, step)
        return out

    return 0.5 * (limit(x) + limit(x[::-1])[::-1])


def command_from_plan(plan, joint_pos: np.ndarray, meta: dict[str, Any]):
    """The tracker command (a `wbm.motion.plan.Plan`) of `plan` with body joints `joint_pos (T_plan, 29)`."""
    motion = dataclasses.replace(plan.motion, joint_pos=np.asarray(joint_pos, np.float64), meta={**dict(plan.motion.meta), **meta})
    return dataclasses.replace(plan, motion=motion)


def command_path_for(plan_path: str | pathlib.Path, folder: str | pathlib.Path | None = None) -> pathlib.Path:
    """`<folder>/<plan stem>.command.npz` (`box_lift.plan.npz` -> `box_lift.command.npz`; default folder: the plan's)."""
    plan_path = pathlib.Path(plan_path)
    stem = plan_path.name.removesuffix(".npz").removesuffix(".plan")
    return (plan_path.parent if folder is None else pathlib.Path(folder)) / f"{stem}{COMMAND_SUFFIX}"


def _row(env, traj, qpos, pos_err, correction_plan_grid, plan_fps) -> dict[str, Any]:
    """What one shaping iteration's rollout shows (printed, and stored in the command's meta)."""
    row = feasibility_row(env, traj)
    r = env.reference
    T = qpos.shape[0]
    q = qpos[:, env.body_qadr]  # (T, 29)
    plan_sq = np.sum((q - r.joint_pos[:T]) ** 2, -1)
    cmd_sq = np.sum((q - np.asarray(env.cmd_joint_pos)[:T]) ** 2, -1)
    sigma = env.cfg.body_sigma
    speed = np.abs(np.diff(correction_plan_grid, axis=0)) * plan_fps if len(correction_plan_grid) > 1 else np.zeros(1)
    row.update(
        wrist_err_max_cm=100.0 * float(pos_err.max()),
        pelvis_err_cm=100.0 * float(np.mean(np.linalg.norm(qpos[:, 0:3] - r.root_pos_w[:T], axis=-1))),
        body_term_vs_plan=float(np.mean(np.exp(-plan_sq / sigma**2))),
        body_term_vs_command=float(np.mean(np.exp(-cmd_sq / sigma**2))),
        correction_max_rad=float(np.abs(correction_plan_grid).max()),
        correction_rate_max=float(speed.max()),
        valid=bool(np.all(traj.valid)),
    )
    return row


def _shown(path) -> str:
    """`path` relative to the working folder when it lies under it (what a shipped file may name), else as given."""
    path = pathlib.Path(path)
    try:
        return str(path.resolve().relative_to(pathlib.Path.cwd().resolve()))
    except ValueError:
        return str(path)


def shape_tracker_command(task_cfg, cfg: ShapingConfig = ShapingConfig(), tracker=None, log: Callable[[str], None] | None = print):
    """Shape the tracker command of `task_cfg`'s plan (a `G1ResidualConfig`; its `tracker_command` is ignored).

    Returns `(command, rows)`: the best iteration's command (a `wbm.motion.plan.Plan`, its meta naming the plan,
    its hash, the settings and every iteration's row) and one row per rollout (iteration 0: the plan itself).
    """
    from wbm.residual.g1_task import CONTROL_HZ, G1ResidualEnv

    if cfg.iterations < 0:
        raise ValueError(f"ShapingConfig.iterations is {cfg.iterations}; expected >= 0")
    unknown = [j for j in cfg.joints if j not in c.BODY_JOINTS]
    if unknown:
        raise ValueError(f"ShapingConfig.joints: {unknown} are not G1 body joints (robots.g1_dex3.constants.BODY_JOINTS)")
    task_cfg = dataclasses.replace(task_cfg, tracker_command=None)
    plan = load_plan(task_cfg.plan)
    tracker = TrackerPolicy.load(task_cfg.tracker) if tracker is None else tracker
    base = load_g1_reference(
        task_cfg.demo, task_cfg.plan, CONTROL_HZ, num_directions=task_cfg.num_directions, mu=task_cfg.cone_mu,
        num_edges=task_cfg.cone_edges, basis_seed=task_cfg.basis_seed,
    )
    p = plan.motion
    t_plan = np.arange(p.num_frames) / p.fps
    t_ctrl = np.arange(base.num_frames) / CONTROL_HZ
    cols = np.array([c.BODY_JOINTS.index(j) for j in cfg.joints], np.int64)
    ranges = np.array([g1_mj_model().joint(j).range for j in c.BODY_JOINTS])  # (29, 2)
    centre, half = ranges.mean(-1), 0.5 * cfg.limit_factor * (ranges[:, 1] - ranges[:, 0])
    lo, hi = np.minimum(centre - half, p.joint_pos), np.maximum(centre + half, p.joint_pos)  # (T_plan, 29)
    meta = {"tracker_command": {"plan": _shown(task_cfg.plan), "plan_sha256": file_sha256(task_cfg.plan),
                                "tracker": _shown(task_cfg.tracker), "tracker_sha256": tracker.weights_sha256,
                                "shaping": dataclasses.asdict(cfg)}}
    correction = np.zeros_like(p.joint_pos)  # (T_plan, 29) on the plan's grid
    rows, commands = [], []
    best, scale = None, 1.0  # best: (row index, its correction, its update); scale: the backtracking factor
    for k in range(cfg.iterations + 1):
        command = command_from_plan(plan, p.joint_pos + correction, meta)
        env = G1ResidualEnv(task_cfg, tracker=tracker, reference=with_tracker_command(base, plan, task_cfg.plan, command))
        traj, qpos = tracker_rollout(env, cfg.steps)
        steps, pos_err, _ = wrist_steps(env, qpos, cfg.joints, cfg.damping, cfg.rotation_weight)
        row = {"iteration": k, **_row(env, traj, qpos, pos_err, correction, p.fps)}
        better = best is None or (row["valid"] and row["wrist_err_cm"] < rows[best[0]]["wrist_err_cm"])
        row["step_scale"] = scale
        row["kept"] = bool(better)
        rows.append(row)
        commands.append(command)
        if log is not None:
            log(
                f"iteration {k}: wrists {row['wrist_err_cm']:.1f} cm mean, {row['wrist_err_max_cm']:.1f} max; pelvis "
                f"{row['pelvis_err_cm']:.1f} cm; box up {100 * row['max_lift_m']:.1f} cm; first failure "
                f"{row['first_failure_frame']}; correction max {row['correction_max_rad']:.2f} rad"
                + ("" if better else f" (worse than iteration {best[0]}: back to it, half the step)")
            )
        if better:
            T = qpos.shape[0]
            ahead = np.minimum(np.arange(T) + cfg.lead_steps, T - 1)
            update = np.zeros((base.num_frames, len(c.BODY_JOINTS)))  # (T_ctrl, 29)
            update[:T, cols] = cfg.gain * steps[ahead]
            update = np.stack([np.interp(t_plan, t_ctrl, update[:, j]) for j in range(update.shape[1])], -1)  # (T_plan, 29)
            best, scale = (k, correction, smoothed(update, p.fps, cfg.smooth_s)), 1.0
        else:  # the tracker's feet shuffle differently from one command to the next: a step can overshoot
            scale *= 0.5
        if k == cfg.iterations:
            break
        correction = rate_limited(best[1] + scale * best[2], p.fps, cfg.max_rate)
        correction = np.clip(correction, -cfg.max_correction, cfg.max_correction)
        correction = np.clip(p.joint_pos + correction, lo, hi) - p.joint_pos
    out_meta = {"tracker_command": {**meta["tracker_command"], "iteration": best[0], "history": rows}}
    return command_from_plan(plan, commands[best[0]].motion.joint_pos, out_meta), rows


def save_tracker_command(path: str | pathlib.Path, command) -> pathlib.Path:
    """Write a tracker command (plan format) atomically."""
    return save_plan(path, command)
