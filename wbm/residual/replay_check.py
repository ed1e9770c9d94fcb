"""MJX vs MuJoCo C on one evaluation episode: record an MJX rollout's actions, replay them open loop in C.

A policy that succeeds in MJX and fails in MuJoCo C fails either because the
two simulators step the same state differently (contact generation, solver,
precision) or because a small difference grows through the closed loop. This
module separates the two: it runs one evaluation episode in MJX (frame 0, VOC
0, deterministic policy: `env.eval_curriculum`), keeps the applied raw
actions `(T, A)` and the trajectory, then feeds exactly those actions to the
same task in MuJoCo C from the same reset (`wbm.sim.mujoco_c.MujocoBackend`)
and measures how far the objects part. Either side may run other physics
options than the task's (`PhysicsConfig`), so a sweep can vary one setting at
a time; `benchmarks/sharpa_replay_check.py` is that sweep.

Both recorders return a `Track`: per recorded state (the reset first, then one
per control step) the object parts' positions, the wrists' positions and the
robot contact count of the env's readout, plus the per-step wrist error and
the finite flag.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wbm.residual.tasks import ResidualTask
from wbm.sim.contacts import read_contacts_mjdata, read_contacts_mjx


@dataclasses.dataclass(frozen=True)
class Track:
    """One episode, numpy, T + 1 recorded states (the reset first).

    Attributes:
      actions: `(T, A)` raw actions applied at each control step (what a replay feeds back).
      part_pos: `(T + 1, K, 3)` object part positions, world (m).
      wrist_pos: `(T + 1, B, 3)` the robot's floating bases (the two Sharpa wrists), world (m).
      contacts: `(T + 1,)` robot-object contacts the env's readout sees (`robot_contacts`).
      finite: `(T + 1,)` the physics state passes the NaN guard (`MjxEnv.state_ok`: finite, no blow-up).
      max_qvel: `(T + 1,)` largest |qvel| (rad/s or m/s): where a blow-up starts.
    """

    actions: np.ndarray
    part_pos: np.ndarray
    wrist_pos: np.ndarray
    contacts: np.ndarray
    finite: np.ndarray
    max_qvel: np.ndarray

    @property
    def num_steps(self) -> int:
        return int(self.actions.shape[0])


def _frame(env: ResidualTask, qpos, qvel, xpos, readout_mask) -> dict[str, np.ndarray]:
    qpos, qvel, xpos = (np.asarray(x, np.float64) for x in (qpos, qvel, xpos))
    robot = env.record_robot(jnp.asarray(qpos, jnp.float32))
    return {
        "part_pos": xpos[env.part_body],
        "wrist_pos": np.asarray(robot["base_pos"], np.float64),
        "contacts": float(np.sum(np.asarray(readout_mask))),
        "finite": bool(env.state_ok(qpos, qvel)),  # the NaN guard's test (a blow-up under way counts too)
        "max_qvel": float(np.max(np.abs(qvel))) if qvel.size else 0.0,
    }


def _track(actions: list, frames: list[dict]) -> Track:
    stack = lambda k: np.stack([f[k] for f in frames])  # noqa: E731
    A = np.asarray(actions, np.float32).reshape(len(actions), -1)
    return Track(
        actions=A,
        part_pos=stack("part_pos"),
        wrist_pos=stack("wrist_pos"),
        contacts=stack("contacts").astype(np.float64),
        finite=stack("finite").astype(bool),
        max_qvel=stack("max_qvel").astype(np.float64),
    )


def record_mjx(
    env: ResidualTask,
    key: jax.Array,
    curriculum: Any,
    num_steps: int,
    policy: Callable[[Any], Any] | None = None,
    actions: np.ndarray | None = None,
) -> Track:
    """One MJX episode of `env` (unbatched, jitted step) driven by `policy(obs) -> (A,)` or by `actions (T, A)`.

    Exactly one of `policy` and `actions` is given; with `actions` the run is an
    open-loop replay (`num_steps` is capped at their length).
    """
    if (policy is None) == (actions is None):
        raise ValueError("record_mjx: pass exactly one of policy and actions")

    reset = jax.jit(env.reset)
    step = jax.jit(env.step)
    readout = jax.jit(lambda d: read_contacts_mjx(env.contact_layout, d).mask)
    state = reset(key, curriculum)
    grab = lambda s: _frame(env, s.data.qpos, s.data.qvel, s.data.xpos, readout(s.data))  # noqa: E731
    frames, applied = [grab(state)], []
    n = num_steps if actions is None else min(num_steps, len(actions))
    for t in range(n):
        a = np.asarray(policy(state.obs) if actions is None else actions[t], np.float32)
        state = step(state, jnp.asarray(a))
        applied.append(a)
        frames.append(grab(state))
    return _track(applied, frames)


def replay_mujoco(env: ResidualTask, key: jax.Array, curriculum: Any, actions: np.ndarray) -> Track:
    """`actions (T, A)` applied open loop to `env` in MuJoCo C from the reset of `key` (the MJX reset's twin)."""
    from wbm.sim.mujoco_c import MujocoBackend

    be = MujocoBackend(env)
    state = be.reset(key, curriculum)
    d = be.data
    grab = lambda: _frame(env, d.qpos, d.qvel, d.xpos, read_contacts_mjdata(be.layout, be.model, d).mask)  # noqa: E731
    frames = [grab()]
    for a in np.asarray(actions, np.float32):
        state = be.step(state, a)
        frames.append(grab())
    return _track(list(np.asarray(actions, np.float32)), frames)


def divergence(a: Track, b: Track) -> dict[str, Any]:
    """How far two tracks of the same actions part: object gap (cm) per frame and its summary.

    Returns `gap_cm (T + 1,)` (the largest part's distance between the tracks,
    NaN where either is not finite), `max_cm`, `mean_cm`, `first_1cm` (the
    first frame whose gap exceeds 1 cm, or None), the contact counts of both,
    and `wrist_max_cm` (largest wrist gap).
    """
    n = min(len(a.part_pos), len(b.part_pos))
    ok = a.finite[:n] & b.finite[:n]
    gap = np.linalg.norm(a.part_pos[:n] - b.part_pos[:n], axis=-1).max(-1) * 100.0
    gap = np.where(ok, gap, np.nan)
    wrist = np.linalg.norm(a.wrist_pos[:n] - b.wrist_pos[:n], axis=-1).max(-1) * 100.0
    over = np.nonzero(np.nan_to_num(gap, nan=np.inf) > 1.0)[0]
    return {
        "gap_cm": gap,
        "max_cm": float(np.nanmax(gap)) if np.any(ok) else float("nan"),
        "mean_cm": float(np.nanmean(gap)) if np.any(ok) else float("nan"),
        "first_1cm": int(over[0]) if over.size else None,
        "wrist_max_cm": float(np.nanmax(np.where(ok, wrist, np.nan))) if np.any(ok) else float("nan"),
        "contacts_a": a.contacts[:n],
        "contacts_b": b.contacts[:n],
        "frames": int(n),
        "invalid_a": int(np.sum(~a.finite[:n])),
        "invalid_b": int(np.sum(~b.finite[:n])),
    }
