"""The functional MJX env core: state pytrees, decimation, the physics view, the NaN guard.

An env is an `MjxEnv` subclass (a task) built once and then immutable. It
follows the interface of `wbm/rl/env.py` structurally (this module does not
import `wbm.rl`):

* `env.action_size: int`;
* `env.reset(key, curriculum=None) -> State`, `env.step(state, action) -> State`,
  pure and **unbatched** (the trainer `jax.vmap`s them); auto-reset is the
  trainer's (`wbm.rl.env.autoreset_step`).

A task writes five hooks, each a pure function of arrays, so the same code runs
on MJX data and, through `wbm.sim.mujoco_c`, on arrays copied from
`mujoco.MjData`:

* `initial_state(key, curriculum) -> InitialState` (qpos, qvel, ctrl, task info);
* `control(info, action, curriculum, key) -> (ctrl, info)`, once per control step;
* `substep_control(sub, ctrl, info, curriculum) -> Applied`, once per
  physics substep (the VOC, perturbations, wrist wrench controllers: anything
  that must react within the control period); the default applies nothing;
* `observe(view, info, curriculum) -> obs`;
* `evaluate(view, info, action, curriculum) -> Evaluation` (reward, reward
  terms, terminated, truncated, updated info, extra metrics).

`view` is a `SimView`: plain arrays of the physics state after the step
(qpos, qvel, body poses and velocities, sites, actuator forces, sensors and the
contact readout per hand and part). The base class does the rest: decimation
(`substeps` `mjx.step`s per control step in a `lax.fori_loop`), the step
counter and time limit, reward-term metrics (`reward/<term>`), per-env domain
randomization (`wbm.sim.randomize`), and the NaN guard: an env whose physics
state, observation or reward is not finite, or whose velocities passed
`PhysicsConfig.max_qvel` (a blow-up on its way to NaN), reports `terminated = True`,
reward 0, a zeroed observation and `metrics["nan_resets"] = 1`, so the
trainer's auto-reset replaces it with a fresh reset and nothing non-finite
reaches the batch.

Physics options (solver, iterations, line search, cone, condim, disable flags,
timestep, backend) are a `PhysicsConfig`, applied to a copy of the compiled
model before it is put on the device, so a benchmark can sweep them.
"""

from __future__ import annotations

import abc
import copy
import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from wbm.errors import WbmError
from wbm.sim.contacts import (
    ContactLayout,
    ContactReadout,
    build_contact_layout,
    read_contacts_mjdata,
    read_contacts_mjx,
)

Array = jax.Array

IMPLS = ("jax", "warp")
SOLVERS = {"cg": mujoco.mjtSolver.mjSOL_CG, "newton": mujoco.mjtSolver.mjSOL_NEWTON}
CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}


class EnvError(WbmError, ValueError):
    """An env is misconfigured (names the field and the expectation)."""


# ---------------------------------------------------------------------------
# Physics options
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Backend, decimation and solver options (None keeps the compiled model's value)."""

    substeps: int = 4
    """Physics steps per control step (G1/BeyondMimic: 4 x 5 ms = 50 Hz; Sharpa: 5 x 10 ms = 20 Hz)."""
    impl: str = "jax"
    """MJX backend: "jax" or "warp" (needs warp-lang and a GPU)."""
    timestep: float | None = None
    """Physics timestep (s)."""
    solver: str | None = None
    """"newton" or "cg"."""
    iterations: int | None = None
    """Constraint solver iterations."""
    ls_iterations: int | None = None
    """Line-search iterations per solver iteration."""
    cone: str | None = None
    """"pyramidal" or "elliptic" friction cones."""
    integrator: str | None = None
    """"euler", "implicitfast", "implicit" or "rk4"."""
    condim: int | None = None
    """Contact dimension for every collision geom (1 frictionless, 3 sliding friction, 4, 6)."""
    disable_eulerdamp: bool = False
    """Skip the implicit joint-damping solve of the Euler integrator (mjDSBL_EULERDAMP)."""
    naconmax: int | None = None
    """impl="warp": contacts allocated for all worlds together (MJX's `make_data(naconmax=)`)."""
    njmax: int | None = None
    """impl="warp": constraint rows per world."""
    max_qvel: float | None = 1e3
    """The NaN guard also treats a state with any |qvel| above this (rad/s or m/s) as diverged (None: only
    non-finite states). A blow-up passes through huge finite velocities before it turns non-finite: a curled
    Sharpa hand on the open-pose wrist controller went 21 -> 9,700 rad/s in 0.2 s, and the MJX evaluation
    that showed it averaged a wrist error of 1.3e6 m over its still-finite frames (issue 26). Ordinary motion
    stays far below: the Sharpa's fastest joints (distal finger joints in contact) reach ~60 rad/s."""


def apply_physics_options(model: mujoco.MjModel, cfg: PhysicsConfig) -> mujoco.MjModel:
    """A copy of `model` with the options of `cfg` applied (the original is untouched)."""
    m = copy.deepcopy(model)
    if cfg.substeps < 1:
        raise EnvError(f"PhysicsConfig.substeps={cfg.substeps}, expected >= 1")
    if cfg.impl not in IMPLS:
        raise EnvError(f"PhysicsConfig.impl={cfg.impl!r}, expected one of {IMPLS}")
    if cfg.timestep is not None:
        if not cfg.timestep > 0:
            raise EnvError(f"PhysicsConfig.timestep={cfg.timestep}, expected > 0")
        m.opt.timestep = cfg.timestep
    if cfg.solver is not None:
        if cfg.solver not in SOLVERS:
            raise EnvError(f"PhysicsConfig.solver={cfg.solver!r}, expected one of {sorted(SOLVERS)}")
        m.opt.solver = SOLVERS[cfg.solver]
    if cfg.iterations is not None:
        if cfg.iterations < 1:
            raise EnvError(f"PhysicsConfig.iterations={cfg.iterations}, expected >= 1")
        m.opt.iterations = cfg.iterations
    if cfg.ls_iterations is not None:
        if cfg.ls_iterations < 1:
            raise EnvError(f"PhysicsConfig.ls_iterations={cfg.ls_iterations}, expected >= 1")
        m.opt.ls_iterations = cfg.ls_iterations
    if cfg.cone is not None:
        if cfg.cone not in CONES:
            raise EnvError(f"PhysicsConfig.cone={cfg.cone!r}, expected one of {sorted(CONES)}")
        m.opt.cone = CONES[cfg.cone]
    if cfg.integrator is not None:
        if cfg.integrator not in INTEGRATORS:
            raise EnvError(f"PhysicsConfig.integrator={cfg.integrator!r}, expected one of {sorted(INTEGRATORS)}")
        m.opt.integrator = INTEGRATORS[cfg.integrator]
    if cfg.condim is not None:
        if cfg.condim not in (1, 3, 4, 6):
            raise EnvError(f"PhysicsConfig.condim={cfg.condim}, expected 1, 3, 4 or 6")
        collides = (m.geom_contype | m.geom_conaffinity) != 0
        m.geom_condim[collides] = cfg.condim
    if cfg.disable_eulerdamp:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    return m


# ---------------------------------------------------------------------------
# Pytrees
# ---------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EnvInfo:
    """Per-env bookkeeping (unbatched).

    Attributes:
      rng: `(2,)` uint32 key, split every step.
      step: `()` int32 control steps since the reset.
      last_action: `(A,)` the previous raw action (zeros after a reset).
      task: the task's own pytree (its typed dataclass), or None.
      params: per-env domain-randomization parameters (`wbm.sim.randomize`), or None.
    """

    rng: Array
    step: Array
    last_action: Array
    task: Any = None
    params: Any = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """What `reset` and `step` return; the fields of `wbm.rl.env.State` plus the physics.

    Attributes:
      data: the `mjx.Data` of this env (None in the MuJoCo C backend).
      obs: `(D,)` or a dict of obs groups (`"policy"`, optional `"critic"`).
      reward: `()` float; terminated, truncated: `()` bool.
      metrics: `dict[str, ()]`: `reward/<term>` per reward term, `nan_resets`,
        and the task's extra metrics.
      info: `EnvInfo`.
      curriculum: the training loop's curriculum pytree (`default_curriculum()` after a reset).
    """

    data: Any
    obs: Any
    reward: Array
    terminated: Array
    truncated: Array
    metrics: dict[str, Array]
    info: EnvInfo
    curriculum: Any = dataclasses.field(default_factory=dict)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimView:
    """The physics state after a step, as plain arrays (what observe/evaluate read).

    Poses and velocities are MuJoCo's after the last substep's kinematics (as in
    `mj_step`: positions are computed before the final integration; qpos/qvel
    are the integrated state).

    Attributes:
      time: `()` s.
      qpos: `(nq,)`; qvel: `(nv,)`; ctrl: `(nu,)`; actuator_force: `(nu,)`.
      xpos: `(nbody, 3)` body frame origins, world; xquat: `(nbody, 4)` wxyz.
      body_linvel_w: `(nbody, 3)` linear velocity of each body frame origin, world.
      body_angvel_w: `(nbody, 3)` angular velocity, world.
      subtree_com: `(nbody, 3)` centre of mass of each body's subtree, world (a free body's: its whole robot).
      site_xpos: `(nsite, 3)`; site_xmat: `(nsite, 3, 3)`.
      sensordata: `(nsensordata,)`.
      contacts: `ContactReadout` per hand and part, or None when the env has no contact layout.
    """

    time: Array
    qpos: Array
    qvel: Array
    ctrl: Array
    actuator_force: Array
    xpos: Array
    xquat: Array
    body_linvel_w: Array
    body_angvel_w: Array
    subtree_com: Array
    site_xpos: Array
    site_xmat: Array
    sensordata: Array
    contacts: ContactReadout | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SubstepView:
    """What the per-substep hook reads: the state entering the substep.

    qpos `(nq,)` and qvel `(nv,)` are current; xpos `(nbody, 3)` and xquat
    `(nbody, 4)` are from the previous substep's kinematics (one substep old),
    as MuJoCo leaves them after `mj_step`; time `()` s.
    """

    time: Array
    qpos: Array
    qvel: Array
    xpos: Array
    xquat: Array


class InitialState(NamedTuple):
    """What a task's `initial_state` returns: qpos `(nq,)`, qvel `(nv,)`, ctrl `(nu,)`, task info."""

    qpos: Array
    qvel: Array
    ctrl: Array
    task: Any = None


class Applied(NamedTuple):
    """Per-substep inputs: ctrl `(nu,)`, xfrc_applied `(nbody, 6)`, qfrc_applied `(nv,)`."""

    ctrl: Array
    xfrc_applied: Array
    qfrc_applied: Array


class Evaluation(NamedTuple):
    """What a task's `evaluate` returns.

    reward `()`; terms `dict[str, ()]` (each weighted term; logged as
    `reward/<name>`); terminated, truncated `()` bool (the base adds the time
    limit); info (updated `EnvInfo`); metrics `dict[str, ()]` extra per-step
    metrics.
    """

    reward: Array
    terms: dict[str, Array]
    terminated: Array
    truncated: Array
    info: EnvInfo
    metrics: dict[str, Array] = {}


def _body_velocities(cvel, xpos, subtree_com, body_rootid):
    """World-frame (linear at the body origin, angular) `(nbody, 3)` each from MuJoCo's `cvel`.

    `cvel` is `[angular; linear]` with the linear part at the subtree COM of the
    body's root; shifting to the body origin adds `w x (xpos - com)`.
    """
    ang = cvel[..., :3]
    lin = cvel[..., 3:] + jnp.cross(ang, xpos - subtree_com[body_rootid])
    return lin, ang


def physics_state_ok(qpos, qvel, max_qvel: float | None) -> Array:
    """`()` bool: qpos and qvel are finite and (unless `max_qvel` is None) every |qvel| <= max_qvel."""
    ok = all_finite((qpos, qvel))
    if max_qvel is not None:
        ok = ok & jnp.all(jnp.abs(jnp.asarray(qvel)) <= max_qvel)
    return ok


def all_finite(tree) -> Array:
    """`()` bool: every floating leaf of `tree` is finite."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.inexact)]
    return functools.reduce(jnp.logical_and, leaves, jnp.asarray(True))


# ---------------------------------------------------------------------------
# The base env
# ---------------------------------------------------------------------------


class MjxEnv(abc.ABC):
    """Base of every MJX task: holds the models and runs the step; immutable once built.

    Subclasses call `super().__init__(...)` in their `__init__`, set their own
    fields, and implement the hooks (module docstring). After the outermost
    `__init__` returns, setting an attribute raises.

    Attributes:
      mj_model: the MuJoCo model with the physics options applied (MuJoCo C runs this one).
      model: the `mjx.Model` on the default device.
      physics: the `PhysicsConfig`.
      substeps: physics steps per control step; ctrl_dt: control period (s).
      action_size: A; episode_steps: the time limit in control steps.
      contact_layout: the readout layout (rebuilt from `mj_model`, whose options may
        change MJX's contact buffer), or None.
      randomization: a `wbm.sim.randomize.DomainRandomization`, or None.
    """

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return

        @functools.wraps(init)
        def wrapped(self, *args, **kw):
            depth = self.__dict__.get("_init_depth", 0)
            object.__setattr__(self, "_init_depth", depth + 1)
            try:
                init(self, *args, **kw)
            finally:
                object.__setattr__(self, "_init_depth", depth)
            if depth == 0:
                object.__setattr__(self, "_frozen", True)

        cls.__init__ = wrapped

    def __setattr__(self, name: str, value: Any) -> None:
        if self.__dict__.get("_frozen", False):
            raise AttributeError(f"{type(self).__name__} is immutable after construction; cannot set {name!r}")
        object.__setattr__(self, name, value)

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        physics: PhysicsConfig,
        action_size: int,
        episode_steps: int,
        contact_layout: ContactLayout | None = None,
        randomization: Any = None,
    ):
        if action_size < 1:
            raise EnvError(f"action_size={action_size}, expected >= 1")
        if episode_steps < 1:
            raise EnvError(f"episode_steps={episode_steps}, expected >= 1")
        self.physics = physics
        self.mj_model = apply_physics_options(mj_model, physics)
        self.substeps = int(physics.substeps)
        self.ctrl_dt = float(self.mj_model.opt.timestep) * self.substeps
        self.action_size = int(action_size)
        self.episode_steps = int(episode_steps)
        if contact_layout is not None:
            # The MJX contact buffer depends on the options applied above (condim groups the
            # slots): rebuild the layout's tables from the model MJX will actually run.
            contact_layout = build_contact_layout(
                self.mj_model,
                contact_layout.hand_links,
                contact_layout.part_bodies,
                contact_layout.per_link,
                contact_layout.dist_threshold,
            )
        self.contact_layout = contact_layout
        self.randomization = randomization
        if physics.impl == "warp":
            self.model = mjx.put_model(self.mj_model, impl="warp")
            self._data_template = mjx.make_data(
                self.mj_model, impl="warp", naconmax=physics.naconmax, njmax=physics.njmax
            )
        else:
            self.model = mjx.put_model(self.mj_model, impl="jax")
            self._data_template = mjx.make_data(self.model, impl="jax")
        self._body_rootid = np.asarray(self.mj_model.body_rootid, dtype=np.int32)
        # reset and step are jitted so that they are traced once per argument types and reused: the trainer traces
        # them in check_env, again in its init and inside its iteration (vmap and scan of a jitted function reuse
        # its jaxpr). Measured (the tests' G1 residual job, docs/benchmarks.md, "Issue 31, ninth pass"): the plain
        # methods were traced 3 + 3 + 2 times, 104 -> 51 s of tracing of the process's 316 CPU s.
        self._reset_jit = jax.jit(self._traced_reset)
        self._step_jit = jax.jit(self._traced_step)

    # ---- hooks (override in tasks) -------------------------------------------------

    def default_curriculum(self) -> dict[str, Array]:
        """The curriculum pytree a reset writes (its structure is the curriculum's); {} by default."""
        return {}

    def initial_state(self, key: Array, curriculum: Any) -> InitialState:
        """The state a reset starts from; default: the model's qpos0 at rest."""
        m = self.mj_model
        return InitialState(
            qpos=jnp.asarray(m.qpos0, jnp.float32), qvel=jnp.zeros(m.nv), ctrl=jnp.zeros(m.nu), task=None
        )

    @abc.abstractmethod
    def control(self, info: EnvInfo, action: Array, curriculum: Any, key: Array) -> tuple[Array, EnvInfo]:
        """ctrl `(nu,)` for this control step from the raw action `(A,)`, and the updated info."""

    def substep_control(self, sub: SubstepView, ctrl: Array, info: EnvInfo, curriculum: Any) -> Applied:
        """Per-substep ctrl and applied forces; default: `ctrl` as is, no applied forces."""
        return Applied(
            ctrl=ctrl,
            xfrc_applied=jnp.zeros((self.mj_model.nbody, 6), jnp.float32),
            qfrc_applied=jnp.zeros((self.mj_model.nv,), jnp.float32),
        )

    @abc.abstractmethod
    def observe(self, view: SimView, info: EnvInfo, curriculum: Any):
        """The observation: `(D,)` or a dict of groups (`"policy"`, optional `"critic"`)."""

    @abc.abstractmethod
    def evaluate(self, view: SimView, info: EnvInfo, action: Array, curriculum: Any) -> Evaluation:
        """Reward, reward terms, terminated/truncated and the updated info after a step."""

    # ---- physics ----------------------------------------------------------------

    def model_for(self, info: EnvInfo):
        """The `mjx.Model` of one env: the shared one with its randomized fields, if any."""
        if self.randomization is None or info.params is None:
            return self.model
        return self.randomization.apply(self.model, info.params)

    def make_data(self, model, qpos, qvel, ctrl):
        """Fresh `mjx.Data` at (qpos, qvel, ctrl) with its kinematics and contacts computed."""
        d = self._data_template.replace(
            qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32), ctrl=jnp.asarray(ctrl, jnp.float32)
        )
        return mjx.forward(model, d)

    def simulate(self, model, data, ctrl: Array, info: EnvInfo, curriculum: Any):
        """`substeps` physics steps with the per-substep hook (`lax.fori_loop`)."""

        def substep(_, d):
            sub = SubstepView(time=d.time, qpos=d.qpos, qvel=d.qvel, xpos=d.xpos, xquat=d.xquat)
            applied = self.substep_control(sub, ctrl, info, curriculum)
            d = d.replace(ctrl=applied.ctrl, xfrc_applied=applied.xfrc_applied, qfrc_applied=applied.qfrc_applied)
            return mjx.step(model, d)

        return jax.lax.fori_loop(0, self.substeps, substep, data)

    def view(self, data) -> SimView:
        """`SimView` of MJX data (unbatched)."""
        lin, ang = _body_velocities(data.cvel, data.xpos, data.subtree_com, self._body_rootid)
        contacts = None if self.contact_layout is None else read_contacts_mjx(self.contact_layout, data)
        return SimView(
            time=data.time,
            qpos=data.qpos,
            qvel=data.qvel,
            ctrl=data.ctrl,
            actuator_force=data.actuator_force,
            xpos=data.xpos,
            xquat=data.xquat,
            body_linvel_w=lin,
            body_angvel_w=ang,
            subtree_com=data.subtree_com,
            site_xpos=data.site_xpos,
            site_xmat=data.site_xmat,
            sensordata=data.sensordata,
            contacts=contacts,
        )

    def view_from_mjdata(
        self, data: mujoco.MjData, model: mujoco.MjModel | None = None, layout: ContactLayout | None = None
    ) -> SimView:
        """`SimView` of MuJoCo C data (float32 numpy -> jnp), the same fields as `view`.

        `model`/`layout`: the C model and its contact layout when they are not the
        env's own (e.g. the viewer variant, whose extra visual geoms shift geom ids).
        """
        f = lambda x: jnp.asarray(np.asarray(x, dtype=np.float32))
        xpos, subtree_com, cvel = f(data.xpos), f(data.subtree_com), f(data.cvel)
        lin, ang = _body_velocities(cvel, xpos, subtree_com, self._body_rootid)
        contacts = None
        if self.contact_layout is not None:
            contacts = read_contacts_mjdata(layout or self.contact_layout, model or self.mj_model, data)
        return SimView(
            time=f(data.time),
            qpos=f(data.qpos),
            qvel=f(data.qvel),
            ctrl=f(data.ctrl),
            actuator_force=f(data.actuator_force),
            xpos=xpos,
            xquat=f(data.xquat),
            body_linvel_w=lin,
            body_angvel_w=ang,
            subtree_com=subtree_com,
            site_xpos=f(data.site_xpos),
            site_xmat=f(data.site_xmat).reshape(-1, 3, 3),
            sensordata=f(data.sensordata),
            contacts=contacts,
        )

    # ---- the interface ------------------------------------------------------------

    def begin_reset(self, key: Array, curriculum: Any = None):
        """The backend-independent first half of a reset: (curriculum, InitialState, EnvInfo)."""
        curriculum = self.default_curriculum() if curriculum is None else curriculum
        key, k_init, k_params = jax.random.split(key, 3)
        params = None if self.randomization is None else self.randomization.sample(k_params)
        init = self.initial_state(k_init, curriculum)
        info = EnvInfo(
            rng=key,
            step=jnp.zeros((), jnp.int32),
            last_action=jnp.zeros((self.action_size,), jnp.float32),
            task=init.task,
            params=params,
        )
        return curriculum, init, info

    def finish_reset(self, data, view: SimView, info: EnvInfo, curriculum: Any) -> State:
        """The second half: observation, zero reward and metrics of the step's structure."""
        obs = self.observe(view, info, curriculum)
        # Metrics must have the step's structure; only shapes are used, so XLA drops
        # this evaluation (zeros_like carries no data dependence).
        ev = self.evaluate(view, info, jnp.zeros((self.action_size,), jnp.float32), curriculum)
        metrics = jax.tree_util.tree_map(jnp.zeros_like, self._metrics(ev, jnp.asarray(False)))
        return State(
            data=data,
            obs=obs,
            reward=jnp.zeros((), jnp.float32),
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            metrics=metrics,
            info=info,
            curriculum=curriculum,
        )

    def reset(self, key: Array, curriculum: Any = None) -> State:
        """A fresh env: `initial_state`, forward kinematics, first observation (jitted: traced once per argument types)."""
        # The default curriculum given as an argument: `reset(key)` and the loop's `reset(key, curriculum)` then share
        # one trace when their curricula have the same types (the residual tasks'; check_env traces both).
        return self._reset_jit(key, self.default_curriculum() if curriculum is None else curriculum)

    def _traced_reset(self, key: Array, curriculum: Any) -> State:
        curriculum, init, info = self.begin_reset(key, curriculum)
        data = self.make_data(self.model_for(info), init.qpos, init.qvel, init.ctrl)
        return self.finish_reset(data, self.view(data), info, curriculum)

    def begin_step(self, state: State, action: Array) -> tuple[Array, EnvInfo]:
        """The backend-independent first half of a step: (ctrl, info) from the task's `control`."""
        action = jnp.asarray(action, jnp.float32)
        rng, key = jax.random.split(state.info.rng)
        info = dataclasses.replace(state.info, rng=rng)
        return self.control(info, action, state.curriculum, key)

    def finish_step(self, data, view: SimView, info: EnvInfo, action: Array, curriculum: Any, physics_ok) -> State:
        """The second half: evaluate, observe, time limit, NaN guard."""
        action = jnp.asarray(action, jnp.float32)
        info = dataclasses.replace(info, step=info.step + 1, last_action=action)
        ev = self.evaluate(view, info, action, curriculum)
        obs = self.observe(view, ev.info, curriculum)
        ok = physics_ok & all_finite(obs) & jnp.isfinite(ev.reward)
        bad = ~ok
        metrics = self._metrics(ev, bad)
        metrics = {k: jnp.where(bad, jnp.zeros_like(v), v) if k != "nan_resets" else v for k, v in metrics.items()}
        truncated = jnp.asarray(ev.truncated, bool) | (ev.info.step >= self.episode_steps)
        return State(
            data=data,
            obs=jax.tree_util.tree_map(lambda x: jnp.where(bad, jnp.zeros_like(x), x), obs),
            reward=jnp.where(bad, 0.0, jnp.asarray(ev.reward, jnp.float32)),
            terminated=jnp.asarray(ev.terminated, bool) | bad,
            truncated=truncated & ok,
            metrics=metrics,
            info=ev.info,
            curriculum=curriculum,
        )

    def step(self, state: State, action: Array) -> State:
        """One control step: `control`, `substeps` physics steps, `evaluate`, `observe` (jitted, as `reset`)."""
        return self._step_jit(state, action)

    def _traced_step(self, state: State, action: Array) -> State:
        ctrl, info = self.begin_step(state, action)
        data = self.simulate(self.model_for(info), state.data, ctrl, info, state.curriculum)
        physics_ok = self.state_ok(data.qpos, data.qvel)
        return self.finish_step(data, self.view(data), info, action, state.curriculum, physics_ok)

    def state_ok(self, qpos, qvel) -> Array:
        """`()` bool: the NaN guard's test of a physics state (finite, |qvel| <= `physics.max_qvel`)."""
        return physics_state_ok(qpos, qvel, self.physics.max_qvel)

    def _metrics(self, ev: Evaluation, bad) -> dict[str, Array]:
        metrics = {f"reward/{k}": jnp.asarray(v, jnp.float32) for k, v in ev.terms.items()}
        metrics.update({k: jnp.asarray(v, jnp.float32) for k, v in ev.metrics.items()})
        metrics["nan_resets"] = jnp.asarray(bad, jnp.float32)
        return metrics

    # ---- sizes --------------------------------------------------------------------

    def observation_size(self) -> Any:
        """Shapes of the observation (a `(D,)` tuple, or a dict of them), from `jax.eval_shape`."""
        state = jax.eval_shape(self.reset, jax.random.PRNGKey(0))
        return jax.tree_util.tree_map(lambda x: tuple(x.shape), state.obs)

    def select_reset(self, done, fresh: State, stepped: State) -> State:
        """`fresh` where `done`, else `stepped`, leaf by leaf (MJX-Warp keeps its shared buffers)."""
        if self.physics.impl == "warp":
            data = stepped.data.where(done, fresh.data)
            rest = jax.tree_util.tree_map(
                lambda f, s: jnp.where(done, f, s),
                dataclasses.replace(fresh, data=None),
                dataclasses.replace(stepped, data=None),
            )
            return dataclasses.replace(rest, data=data)
        return jax.tree_util.tree_map(lambda f, s: jnp.where(done, f, s), fresh, stepped)
