"""MuJoCo C backend: run an `MjxEnv` task on `mujoco.MjData` (evaluation, viewer, sim-to-sim).

The task's hooks (`initial_state`, `control`, `substep_control`, `observe`,
`evaluate`) are the same functions the MJX env runs; here they are jitted on
the CPU and fed arrays copied from `MjData` (`MjxEnv.view_from_mjdata`), while
MuJoCo C does the physics with `mj_step`. So a policy sees exactly the
observation code it was trained with, and differences between the two runs
come from the simulators alone (float64 C vs float32 MJX, contact generation).

One `MujocoBackend` owns one `MjData` (a single env). Domain randomization, if
the env has it, is written into the backend's own copy of the model at each
reset. MuJoCo C resets a diverging simulation itself (with a warning); the
backend reports such a step, and one whose velocities passed the env's
`PhysicsConfig.max_qvel`, through the same NaN guard as MJX (`terminated`,
`metrics["nan_resets"]`).
"""

from __future__ import annotations

import copy
import types
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wbm.sim.contacts import build_contact_layout
from wbm.sim.env import MjxEnv, State, SubstepView

_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


class MujocoBackend:
    """Steps one env of `env` in MuJoCo C with the env's own task code.

    Args:
      env: the MJX task (its hooks and its physics options).
      model: the MuJoCo model to simulate; default `env.mj_model`. A different
        model (e.g. the viewer variant of the scene) must have the same
        qpos/qvel/ctrl/body layout.
      on_substep: called with `(model, data)` after every `mj_step` (e.g. a
        `wbm.sim.contact_pairs.ContactProbe` that sees every physics step).
    """

    def __init__(
        self,
        env: MjxEnv,
        model: mujoco.MjModel | None = None,
        on_substep: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None,
    ):
        self.env = env
        self.on_substep = on_substep
        self.model = copy.deepcopy(env.mj_model if model is None else model)
        m0 = env.mj_model
        for field in ("nq", "nv", "nu", "nbody", "nsite"):
            if getattr(self.model, field) != getattr(m0, field):
                raise ValueError(
                    f"MujocoBackend: model.{field} = {getattr(self.model, field)} but the env's model has "
                    f"{getattr(m0, field)}; the C model must share the MJX model's layout"
                )
        if env.randomization is not None and self.model.ngeom != m0.ngeom:
            raise ValueError(
                "MujocoBackend: the env randomizes geom fields by id, but the C model has "
                f"{self.model.ngeom} geoms and the env's {m0.ngeom}; run the randomized env on its own model"
            )
        self.data = mujoco.MjData(self.model)
        self.layout = None  # the contact layout of *this* model (geom ids may differ from the env's)
        if env.contact_layout is not None:
            lay = env.contact_layout
            self.layout = build_contact_layout(self.model, lay.hand_links, lay.part_bodies, lay.per_link, lay.dist_threshold)
        self._nominal = {k: np.array(getattr(self.model, k)) for k in _RANDOMIZED_FIELDS}
        self._begin_reset = jax.jit(env.begin_reset)
        self._finish_reset = jax.jit(lambda view, info, cur: env.finish_reset(None, view, info, cur))
        self._begin_step = jax.jit(env.begin_step)
        self._substep = jax.jit(env.substep_control)
        self._finish_step = jax.jit(
            lambda view, info, action, cur, ok: env.finish_step(None, view, info, action, cur, ok)
        )

    def _apply_params(self, params: Any) -> None:
        for k, v in self._nominal.items():
            getattr(self.model, k)[...] = v
        if self.env.randomization is None or params is None:
            return
        base = types.SimpleNamespace(**{k: jnp.asarray(v, jnp.float32) for k, v in self._nominal.items()})
        for k, v in self.env.randomization.fields(base, params).items():
            getattr(self.model, k)[...] = np.asarray(v, dtype=np.float64)

    def reset(self, key: jax.Array, curriculum: Any = None) -> State:
        """A fresh env (the same `initial_state` as MJX); `State.data` is None (the data is `self.data`)."""
        curriculum, init, info = self._begin_reset(key, curriculum)
        self._apply_params(info.params)
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = np.asarray(init.qpos, np.float64)
        d.qvel[:] = np.asarray(init.qvel, np.float64)
        d.ctrl[:] = np.asarray(init.ctrl, np.float64)
        mujoco.mj_forward(self.model, d)
        return self._finish_reset(self.env.view_from_mjdata(d, self.model, self.layout), info, curriculum)

    def step(self, state: State, action) -> State:
        """One control step: `control`, `substeps` x (`substep_control`, `mj_step`), `evaluate`, `observe`."""
        action = jnp.asarray(action, jnp.float32)
        ctrl, info = self._begin_step(state, action)
        d = self.data
        before = [d.warning[w].number for w in _BAD_WARNINGS]
        f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))
        for _ in range(self.env.substeps):
            sub = SubstepView(time=f32(d.time), qpos=f32(d.qpos), qvel=f32(d.qvel), xpos=f32(d.xpos), xquat=f32(d.xquat))
            applied = self._substep(sub, ctrl, info, state.curriculum)
            d.ctrl[:] = np.asarray(applied.ctrl, np.float64)
            d.xfrc_applied[:] = np.asarray(applied.xfrc_applied, np.float64)
            d.qfrc_applied[:] = np.asarray(applied.qfrc_applied, np.float64)
            mujoco.mj_step(self.model, d)
            if self.on_substep is not None:
                self.on_substep(self.model, d)
        diverged = any(d.warning[w].number != b for w, b in zip(_BAD_WARNINGS, before))
        ok = (not diverged) and bool(self.env.state_ok(d.qpos, d.qvel))
        view = self.env.view_from_mjdata(d, self.model, self.layout)
        return self._finish_step(view, info, action, state.curriculum, jnp.asarray(ok))

    def rollout(
        self,
        policy: Callable[[Any], Any],
        key: jax.Array,
        num_steps: int,
        curriculum: Any = None,
        on_step: Callable[[mujoco.MjModel, mujoco.MjData, State], None] | None = None,
        stop_when_done: bool = True,
    ) -> dict[str, np.ndarray]:
        """Run `policy(obs) -> action` from a reset for up to `num_steps` control steps.

        Args:
          policy: maps one (unbatched) observation to one action `(A,)`.
          on_step: called after every step (e.g. a passive viewer's `sync`).
          stop_when_done: stop at the first terminated/truncated step.

        Returns:
          Time-major arrays: `qpos (T+1, nq)`, `qvel (T+1, nv)` (the reset state
          first), `action (T, A)`, `reward (T,)`, `terminated (T,)`,
          `truncated (T,)`, and `metrics/<name> (T,)`.
        """
        state = self.reset(key, curriculum)
        qpos, qvel = [self.data.qpos.copy()], [self.data.qvel.copy()]
        out: dict[str, list] = {"action": [], "reward": [], "terminated": [], "truncated": []}
        metrics: dict[str, list] = {}
        for _ in range(num_steps):
            action = np.asarray(policy(state.obs), np.float32)
            state = self.step(state, action)
            qpos.append(self.data.qpos.copy())
            qvel.append(self.data.qvel.copy())
            out["action"].append(action)
            out["reward"].append(float(state.reward))
            out["terminated"].append(bool(state.terminated))
            out["truncated"].append(bool(state.truncated))
            for k, v in state.metrics.items():
                metrics.setdefault(k, []).append(float(v))
            if on_step is not None:
                on_step(self.model, self.data, state)
            if stop_when_done and (bool(state.terminated) or bool(state.truncated)):
                break
        result = {k: np.asarray(v) for k, v in out.items()}
        result["qpos"] = np.asarray(qpos)
        result["qvel"] = np.asarray(qvel)
        result.update({f"metrics/{k}": np.asarray(v) for k, v in metrics.items()})
        return result


# Model fields `wbm.sim.randomize.DomainRandomization.fields` may write.
_RANDOMIZED_FIELDS = ("geom_friction", "body_mass", "body_inertia", "body_ipos", "actuator_gainprm", "actuator_biasprm")
