"""Virtual object controller (VOC): a PD wrench that carries objects along their reference.

CHORD (facts/reference_numbers.md, "Virtual object controller and curriculum")
helps the policy early in training by pulling every object root toward its
reference pose with a PD wrench plus gravity compensation, and driving each
articulation (hinge) toward its reference angle. A curriculum scale in [0, 1]
multiplies everything and anneals to 0, where the object is unassisted.

Conventions and choices (where the facts are silent, the choice is stated):

* **Scale 0 is exactly no wrench.** Gravity compensation is scaled too: at
  scale 1 the object floats along its reference, at scale 0 the robot must
  carry its whole weight. (A gravity term that did not scale would leave the
  object weightless at the end of the curriculum.) Every term is a product
  with the scale, so scale 0 gives exact zeros.
* **Gains.** The Sharpa release gains are per unit mass / inertia
  (k = 400 s^-2, d = 40 s^-1: critically damped at 20 rad/s), `mass_scaled=True`.
  The G1 release gains (k_lin 50, d_lin 10, k_ang 10, d_ang 0.1) carry no such
  note and are read as absolute (N/m, N s/m, N m/rad, N m s/rad): per unit
  inertia d_ang = 0.1 s^-1 would leave a damping ratio of ~0.016, while as
  absolute gains a ~1 kg, 10 cm box gets damping ratios of ~0.7 (linear) and
  ~0.35 (angular).
* **Stability clamp.** The wrench is explicit (applied through
  `xfrc_applied`), so absolute gains on a very light part can exceed what a
  semi-implicit step of `dt` damps stably. Effective per-unit-mass gains are
  capped at `k <= 1 / (4 dt^2)` and `d <= 1 / (2 dt)` (a quarter and a half of
  the explicit-Euler limits); the release gains on kg-scale objects never hit
  the cap.
* **Where.** The pose error is taken at the root body frame, which
  `wbm.sim.scene` places at the part's centre of mass; the force is applied at
  the COM (`xfrc_applied` semantics), the torque about it.
* **Articulations.** The facts give no joint-drive gains. The drive is
  per unit effective inertia (the dof's diagonal of the mass matrix at the
  model's qpos0), k = 400 s^-2, d = 40 s^-1, for both robots: critically damped
  at 20 rad/s and stable at the 5 and 10 ms physics steps used here.
* **Clamps.** The root force (PD + the root's own gravity compensation) is
  clamped in norm to `force_limit`, the torque to `torque_limit`, each joint
  torque to `joint_torque_limit`. Gravity compensation of non-root parts is
  applied at their own COMs (unclamped: it only cancels their weight).

The schedule: the published VOC scales and the env steps where they take
effect (`VOC_SCALES`, `VOC_SCALE_STEPS_M`), rescaled to a run's length, with
CHORD's rule that the CWS reward must converge before the VOC decays
(`voc_stage_advance`, `VocCurriculum`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wbm.math import quat_conj, quat_mul, quat_rotate, quat_to_matrix, quat_to_rotvec
from wbm.sim.scene import object_hinge_joint_name, part_body_name

Array = jax.Array

# ---------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class VocConfig:
    """Gains and clamps of the virtual object controller (see the module docstring)."""

    k_lin: float
    """Position gain: s^-2 if `mass_scaled` else N/m."""
    d_lin: float
    """Linear damping: s^-1 if `mass_scaled` else N s/m."""
    k_ang: float
    """Orientation gain: s^-2 if `mass_scaled` else N m/rad."""
    d_ang: float
    """Angular damping: s^-1 if `mass_scaled` else N m s/rad."""
    mass_scaled: bool
    """Gains are per unit mass (force) and per unit inertia (torque)."""
    force_limit: float
    """Clamp on the norm of the root force (N)."""
    torque_limit: float
    """Clamp on the norm of the root torque (N m)."""
    k_joint: float = 400.0
    """Joint drive gain per unit effective inertia (s^-2)."""
    d_joint: float = 40.0
    """Joint drive damping per unit effective inertia (s^-1)."""
    joint_torque_limit: float = 50.0
    """Clamp on each joint drive torque (N m)."""
    gravity_compensation: bool = True
    """Cancel the objects' weight (times the scale)."""
    warmup_steps: int = 20
    """Control steps after a reset during which the VOC is held at scale 1 (release: 20)."""


def sharpa_voc_config() -> VocConfig:
    """CHORD release, bimanual Sharpa: k = 400 s^-2, d = 40 s^-1 scaled by mass / inertia; 200 N, 50 N m."""
    return VocConfig(
        k_lin=400.0, d_lin=40.0, k_ang=400.0, d_ang=40.0, mass_scaled=True, force_limit=200.0, torque_limit=50.0
    )


def g1_voc_config() -> VocConfig:
    """CHORD release, G1 whole body: k_lin 50, d_lin 10, k_ang 10, d_ang 0.1 (absolute); 60 N, 60 N m."""
    return VocConfig(
        k_lin=50.0,
        d_lin=10.0,
        k_ang=10.0,
        d_ang=0.1,
        mass_scaled=False,
        force_limit=60.0,
        torque_limit=60.0,
        joint_torque_limit=60.0,
    )


# ---------------------------------------------------------------------------
# Layout: where the objects live in the model (numpy, built once)
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class VocLayout:
    """Static indices and inertial numbers of the controlled objects (numpy).

    `R` object roots (free bodies), `B` object bodies (all parts), `J` hinges.

    Attributes:
      root_body: `(R,)` body ids of the roots.
      root_qpos_adr, root_dof_adr: `(R,)` addresses of the roots' free joints.
      root_mass: `(R,)` mass of each whole object (the root's subtree), kg: scales the PD.
      root_own_mass: `(R,)` the root body's own mass, kg: its gravity compensation.
      root_inertia: `(R, 3)` principal inertia of the root body, kg m^2.
      root_iquat: `(R, 4)` the root's inertia frame in its body frame (wxyz).
      body: `(B,)` ids of every object body; body_mass `(B,)` kg.
      hinge_qpos_adr, hinge_dof_adr: `(J,)`; hinge_inertia `(J,)` effective
        inertia (mass-matrix diagonal at qpos0, armature included), kg m^2.
      gravity: `(3,)` the model's gravity (m/s^2).
      dt: the physics timestep (s), for the stability clamp.
      nbody, nv: model sizes.
    """

    root_body: np.ndarray
    root_qpos_adr: np.ndarray
    root_dof_adr: np.ndarray
    root_mass: np.ndarray
    root_own_mass: np.ndarray
    root_inertia: np.ndarray
    root_iquat: np.ndarray
    body: np.ndarray
    body_mass: np.ndarray
    hinge_qpos_adr: np.ndarray
    hinge_dof_adr: np.ndarray
    hinge_inertia: np.ndarray
    gravity: np.ndarray
    dt: float
    nbody: int
    nv: int

    @property
    def num_roots(self) -> int:
        return int(self.root_body.shape[0])

    @property
    def num_hinges(self) -> int:
        return int(self.hinge_qpos_adr.shape[0])


def build_voc_layout(model: mujoco.MjModel, root_bodies: Sequence[str], hinge_joints: Sequence[str] = ()) -> VocLayout:
    """Indices for `voc_forces` from a compiled model.

    Args:
      model: the compiled scene.
      root_bodies: names of the object root bodies; each must have a free joint.
      hinge_joints: names of the object hinges to drive.

    Every body in a root's subtree gets gravity compensation.
    """
    roots, qadr, dadr = [], [], []
    for name in root_bodies:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise KeyError(f"VOC root body {name!r} is not in the model")
        jnt = model.body_jntadr[bid]
        if model.body_jntnum[bid] < 1 or model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"VOC root body {name!r} has no free joint; expected an object root (a free body)")
        roots.append(bid)
        qadr.append(model.jnt_qposadr[jnt])
        dadr.append(model.jnt_dofadr[jnt])
    roots_a = np.asarray(roots, dtype=np.int32)
    bodies = [b for b in range(model.nbody) if any(_is_descendant(model, b, r) for r in roots)]
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # the mass matrix at qpos0 for the hinge effective inertias
    mass_matrix = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass_matrix)
    hq, hd, hi = [], [], []
    for name in hinge_joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise KeyError(f"VOC hinge {name!r} is not in the model")
        if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"VOC hinge {name!r} is not a hinge joint")
        dof = model.jnt_dofadr[jid]
        hq.append(model.jnt_qposadr[jid])
        hd.append(dof)
        hi.append(mass_matrix[dof, dof])
    return VocLayout(
        root_body=roots_a,
        root_qpos_adr=np.asarray(qadr, dtype=np.int32),
        root_dof_adr=np.asarray(dadr, dtype=np.int32),
        root_mass=np.asarray(model.body_subtreemass[roots_a], dtype=np.float32).reshape(-1),
        root_own_mass=np.asarray(model.body_mass[roots_a], dtype=np.float32).reshape(-1),
        root_inertia=np.asarray(model.body_inertia[roots_a], dtype=np.float32).reshape(-1, 3),
        root_iquat=np.asarray(model.body_iquat[roots_a], dtype=np.float32).reshape(-1, 4),
        body=np.asarray(bodies, dtype=np.int32),
        body_mass=np.asarray(model.body_mass[bodies], dtype=np.float32).reshape(-1),
        hinge_qpos_adr=np.asarray(hq, dtype=np.int32),
        hinge_dof_adr=np.asarray(hd, dtype=np.int32),
        hinge_inertia=np.asarray(hi, dtype=np.float32),
        gravity=np.asarray(model.opt.gravity, dtype=np.float32),
        dt=float(model.opt.timestep),
        nbody=int(model.nbody),
        nv=int(model.nv),
    )


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


# ---------------------------------------------------------------------------
# Targets
# ---------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class VocTarget:
    """Reference the VOC pulls toward (unbatched).

    Attributes:
      root_pos_w: `(R, 3)` reference positions of the root frames (m).
      root_quat_w: `(R, 4)` reference orientations, wxyz.
      joint_pos: `(J,)` reference hinge angles (rad).
    """

    root_pos_w: Array
    root_quat_w: Array
    joint_pos: Array


def target_from_qpos(layout: VocLayout, qpos) -> VocTarget:
    """The target that holds the objects where `qpos (nq,)` has them."""
    qpos = jnp.asarray(qpos)
    idx = layout.root_qpos_adr[:, None]
    return VocTarget(
        root_pos_w=qpos[idx + np.arange(3)],
        root_quat_w=qpos[idx + 3 + np.arange(4)],
        joint_pos=qpos[layout.hinge_qpos_adr],
    )


# ---------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------


def _clamp_norm(x, limit: float):
    n = jnp.linalg.norm(x, axis=-1, keepdims=True)
    return x * jnp.minimum(1.0, limit / jnp.maximum(n, 1e-12))


def _per_unit_gains(k: float, d: float, inertia, mass_scaled: bool, dt: float):
    """Gains per unit mass/inertia `(...)`, capped for explicit-step stability."""
    inertia = jnp.asarray(inertia)
    if mass_scaled:
        k_u = jnp.full_like(inertia, k)
        d_u = jnp.full_like(inertia, d)
    else:
        safe = jnp.maximum(inertia, 1e-12)
        k_u, d_u = k / safe, d / safe
    return jnp.minimum(k_u, 0.25 / dt**2), jnp.minimum(d_u, 0.5 / dt)


def root_wrench(
    cfg: VocConfig,
    pos_w,
    quat_w,
    linvel_w,
    angvel_w,
    target_pos_w,
    target_quat_w,
    mass,
    weight_mass,
    inertia,
    iquat_w,
    gravity_w,
    scale,
    dt: float,
) -> tuple[Array, Array]:
    """PD wrench plus gravity compensation on object roots, world frame.

    force  = scale * (m (k_lin dp - d_lin v) - m_w g)  (per unit mass gains)
    torque = scale * I_w (k_ang dtheta - d_ang w)      (per unit inertia gains)

    with `dtheta = rotvec(q_ref q^-1)` (world frame) and `I_w` the world-frame
    inertia tensor (the angular PD runs per principal axis); absolute gains
    (`cfg.mass_scaled=False`) are first turned into per-unit gains with the
    mass / each principal inertia, then capped (module docstring). Clamped in
    norm to `cfg.force_limit`, `cfg.torque_limit`.

    Args:
      pos_w, linvel_w, target_pos_w: `(R, 3)`; quat_w, target_quat_w: `(R, 4)`.
      angvel_w: `(R, 3)` world-frame angular velocity.
      mass: `(R,)` mass that scales the PD (the whole object's);
      weight_mass: `(R,)` mass whose weight the root force cancels;
      inertia: `(R, 3)` principal; iquat_w: `(R, 4)` world orientation of the
        principal axes.
      gravity_w: `(3,)`.
      scale: `()` or `(R,)` curriculum scale.
      dt: physics timestep (s) for the stability clamp.

    Returns:
      force_w `(R, 3)` (N), torque_w `(R, 3)` (N m), zero where scale == 0.
    """
    mass = jnp.asarray(mass)
    inertia = jnp.asarray(inertia)
    scale = jnp.asarray(scale, dtype=mass.dtype)
    scale = jnp.broadcast_to(scale, mass.shape)[:, None]  # (R, 1)
    k_lin, d_lin = _per_unit_gains(cfg.k_lin, cfg.d_lin, mass, cfg.mass_scaled, dt)  # (R,)
    dp = jnp.asarray(target_pos_w) - jnp.asarray(pos_w)
    accel = k_lin[:, None] * dp - d_lin[:, None] * jnp.asarray(linvel_w)  # (R, 3) m/s^2
    force = mass[:, None] * accel
    if cfg.gravity_compensation:
        force = force - jnp.asarray(weight_mass)[:, None] * jnp.asarray(gravity_w)
    force = _clamp_norm(scale * force, cfg.force_limit)

    # Angular PD per principal axis: per-unit gains k / I_i (absolute) or k (scaled), capped,
    # so uncapped absolute gains give exactly torque = k dtheta - d w.
    k_ang, d_ang = _per_unit_gains(cfg.k_ang, cfg.d_ang, inertia, cfg.mass_scaled, dt)  # (R, 3)
    dtheta_w = quat_to_rotvec(quat_mul(jnp.asarray(target_quat_w), quat_conj(jnp.asarray(quat_w))))  # (R, 3)
    rot = quat_to_matrix(jnp.asarray(iquat_w))  # (R, 3, 3) principal axes in world
    dtheta_i = jnp.einsum("rji,rj->ri", rot, dtheta_w)
    omega_i = jnp.einsum("rji,rj->ri", rot, jnp.asarray(angvel_w))
    torque_i = inertia * (k_ang * dtheta_i - d_ang * omega_i)
    torque = jnp.einsum("rij,rj->ri", rot, torque_i)
    torque = _clamp_norm(scale * torque, cfg.torque_limit)
    return force, torque


def joint_drive(cfg: VocConfig, q, qd, target_q, inertia, scale, dt: float) -> Array:
    """Joint-position drive on hinges: `scale * I (k dq - d qd)`, clamped per joint.

    Args:
      q, qd, target_q, inertia: `(J,)`; scale `()`.

    Returns:
      `(J,)` joint torques (N m), zero where scale == 0.
    """
    inertia = jnp.asarray(inertia)
    k, d = _per_unit_gains(cfg.k_joint, cfg.d_joint, inertia, True, dt)
    tau = jnp.asarray(scale, inertia.dtype) * inertia * (k * (jnp.asarray(target_q) - q) - d * jnp.asarray(qd))
    return jnp.clip(tau, -cfg.joint_torque_limit, cfg.joint_torque_limit)


def voc_forces(layout: VocLayout, cfg: VocConfig, qpos, qvel, target: VocTarget, scale) -> tuple[Array, Array]:
    """The VOC as applied forces of one env, from its generalized state.

    Reads only `qpos`/`qvel` (so it runs inside every physics substep, with MJX
    data or numpy arrays copied from `mujoco.MjData`).

    Args:
      qpos `(nq,)`, qvel `(nv,)`: the env's state.
      target: the reference.
      scale: `()` curriculum scale (see `effective_scale`).

    Returns:
      xfrc_applied `(nbody, 6)` (force, torque at each body's COM, world frame)
      and qfrc_applied `(nv,)`; all zeros at scale 0.
    """
    qpos, qvel = jnp.asarray(qpos), jnp.asarray(qvel)
    scale = jnp.asarray(scale, dtype=qpos.dtype)
    qa = layout.root_qpos_adr[:, None]
    da = layout.root_dof_adr[:, None]
    pos_w = qpos[qa + np.arange(3)]  # (R, 3)
    quat_w = qpos[qa + 3 + np.arange(4)]  # (R, 4)
    linvel_w = qvel[da + np.arange(3)]  # free joint: world-frame linear velocity of the body origin
    angvel_w = quat_rotate(quat_w, qvel[da + 3 + np.arange(3)])  # free joint: body-frame angular velocity
    iquat_w = quat_mul(quat_w, jnp.asarray(layout.root_iquat))
    force, torque = root_wrench(
        cfg,
        pos_w,
        quat_w,
        linvel_w,
        angvel_w,
        target.root_pos_w,
        target.root_quat_w,
        layout.root_mass,
        layout.root_own_mass,
        layout.root_inertia,
        iquat_w,
        layout.gravity,
        scale,
        layout.dt,
    )
    xfrc = jnp.zeros((layout.nbody, 6), dtype=qpos.dtype)
    child_bodies = layout.body[~np.isin(layout.body, layout.root_body)]
    if cfg.gravity_compensation and child_bodies.size:
        # The weight of every non-root part is cancelled at its own COM (the root force
        # cancels only the root's own weight), so hinges feel no gravity torque.
        child_mass = layout.body_mass[~np.isin(layout.body, layout.root_body)]
        lift = -scale * jnp.asarray(child_mass)[:, None] * jnp.asarray(layout.gravity)  # (B', 3)
        xfrc = xfrc.at[child_bodies, :3].add(lift)
    xfrc = xfrc.at[layout.root_body, :3].add(force)
    xfrc = xfrc.at[layout.root_body, 3:].add(torque)
    qfrc = jnp.zeros((layout.nv,), dtype=qpos.dtype)
    if layout.num_hinges:
        tau = joint_drive(
            cfg,
            qpos[layout.hinge_qpos_adr],
            qvel[layout.hinge_dof_adr],
            target.joint_pos,
            layout.hinge_inertia,
            scale,
            layout.dt,
        )
        qfrc = qfrc.at[layout.hinge_dof_adr].add(tau)
    return xfrc, qfrc


def effective_scale(cfg: VocConfig, curriculum_scale, steps_since_reset) -> Array:
    """`()` VOC scale of one env: 1 during the post-reset warm-up, then the curriculum's."""
    return jnp.where(
        jnp.asarray(steps_since_reset) < cfg.warmup_steps, 1.0, jnp.asarray(curriculum_scale, jnp.float32)
    )


# ---------------------------------------------------------------------------
# Schedule
# ---------------------------------------------------------------------------

# CHORD release: the VOC scale and the env steps (millions, of a 250M-step run)
# at which it takes effect. Read literally: the scale is set to VOC_SCALES[i]
# when training reaches VOC_SCALE_STEPS_M[i]; before the first entry it is 1.0.
VOC_SCALES = (1.0, 0.75, 0.5, 0.25, 0.1, 0.05, 0.025, 0.01, 0.0)
VOC_SCALE_STEPS_M = (20.0, 34.0, 49.0, 64.0, 79.0, 93.0, 108.0, 123.0, 138.0)
VOC_RUN_STEPS_M = 250.0


def voc_schedule_steps(total_env_steps: float) -> tuple[float, ...]:
    """The published change points rescaled to a run of `total_env_steps` (9 env-step counts)."""
    return tuple(s / VOC_RUN_STEPS_M * float(total_env_steps) for s in VOC_SCALE_STEPS_M)


def voc_nominal_scale(env_steps, total_env_steps: float) -> Array:
    """`()` the published schedule at `env_steps` of a `total_env_steps` run, never held back."""
    steps = jnp.asarray(voc_schedule_steps(total_env_steps), jnp.float32)
    i = jnp.sum(jnp.asarray(env_steps, jnp.float32) >= steps) - 1  # -1 before the first change point
    return jnp.asarray(VOC_SCALES, jnp.float32)[jnp.clip(i, 0, len(VOC_SCALES) - 1)]


def voc_stage_durations(total_env_steps: float) -> tuple[float, ...]:
    """Minimum env steps of stages 0..7 (stage i holds VOC_SCALES[i]; stage 8 lasts forever).

    Stage 0 runs from 0 to the second change point (the scale is 1.0 before and
    at the first); stage i > 0 from change point i to i + 1.
    """
    s = voc_schedule_steps(total_env_steps)
    return (s[1],) + tuple(b - a for a, b in zip(s[1:-1], s[2:]))


def voc_stage_advance(stage, stage_start, env_steps, durations: Sequence[float], converged) -> tuple[Array, Array]:
    """One update of the held schedule ("the CWS reward must converge before the VOC decays").

    Stage `stage` (scale `VOC_SCALES[stage]`) started at `stage_start` env steps.
    It advances to the next stage when it has lasted its duration **and** the
    CWS reward has converged; otherwise it holds, and every later change point
    shifts by the delay (durations count from each stage's actual start). At
    most one stage per call; the last stage never ends.

    Args:
      stage: `()` int; stage_start, env_steps: `()` env steps.
      durations: minimum lengths of all stages but the last (`voc_stage_durations`).
      converged: `()` bool, the convergence flag of this update.

    Returns:
      (stage, stage_start) after the update.
    """
    stage = jnp.asarray(stage, jnp.int32)
    last = len(durations)
    dur = jnp.asarray((*durations, 0.0), jnp.float32)[jnp.minimum(stage, last)]
    ready = (stage < last) & (jnp.asarray(env_steps, jnp.float32) - stage_start >= dur) & jnp.asarray(converged)
    new_stage = jnp.where(ready, stage + 1, stage).astype(jnp.int32)
    new_start = jnp.where(ready, jnp.asarray(env_steps, jnp.float32), jnp.asarray(stage_start, jnp.float32))
    return new_stage, new_start


def converged_update(fast, slow, count, value, fast_rate: float, slow_rate: float):
    """Two exponential moving averages of a metric and the number of updates seen.

    Returns (fast, slow, count) after folding in `value`; the first value
    initializes both averages.
    """
    first = count == 0
    fast = jnp.where(first, value, (1.0 - fast_rate) * fast + fast_rate * value)
    slow = jnp.where(first, value, (1.0 - slow_rate) * slow + slow_rate * value)
    return fast, slow, count + 1


def is_converged(fast, slow, count, min_updates: int, rel_tol: float, abs_tol: float) -> Array:
    """A metric has converged when its fast and slow averages agree.

    `|fast - slow| <= max(rel_tol |slow|, abs_tol)` after at least `min_updates`
    updates: a rising reward keeps the fast average ahead of the slow one, a
    plateau brings them together.
    """
    return (count >= min_updates) & (jnp.abs(fast - slow) <= jnp.maximum(rel_tol * jnp.abs(slow), abs_tol))


@dataclasses.dataclass(frozen=True)
class VocCurriculum:
    """The VOC schedule as a curriculum function `(curriculum, info) -> curriculum`.

    Pure and jit-traceable; `info` is the training loop's per-iteration record
    (attributes `env_steps` `()` and `metrics: dict[str, ()]`, as
    `wbm.rl.curriculum.CurriculumInfo`). The curriculum entries it owns are
    those of `initial()`; `voc_scale` is what the env reads.
    """

    total_env_steps: float
    """Length of the run; the published change points are rescaled to it."""
    metric: str = "env/reward/cws"
    """Metric whose convergence gates each decay (the mean CWS reward)."""
    fast_rate: float = 0.3
    """Update rate of the fast average of the metric (per iteration; time constant ~3 iterations)."""
    slow_rate: float = 0.05
    """Update rate of the slow average (time constant ~20 iterations)."""
    rel_tol: float = 0.02
    """Converged when the averages agree within this fraction of the slow one..."""
    abs_tol: float = 1e-3
    """...or within this absolute margin."""
    min_updates: int = 50
    """Iterations before convergence can be declared at all."""
    gate: bool = True
    """False: follow the published schedule without holding (ablation)."""

    @staticmethod
    def initial() -> dict[str, Array]:
        """The curriculum entries at the start of training."""
        return {
            "voc_scale": jnp.asarray(VOC_SCALES[0], jnp.float32),
            "voc_stage": jnp.asarray(0, jnp.int32),
            "voc_stage_start": jnp.asarray(0.0, jnp.float32),
            "voc_metric_fast": jnp.asarray(0.0, jnp.float32),
            "voc_metric_slow": jnp.asarray(0.0, jnp.float32),
            "voc_metric_count": jnp.asarray(0, jnp.int32),
        }

    def __call__(self, curriculum: Mapping[str, Any], info: Any) -> dict[str, Any]:
        missing = sorted(set(self.initial()) - set(curriculum))
        if missing:
            raise KeyError(
                f"VocCurriculum: the env's curriculum {sorted(curriculum)} lacks {missing}; "
                f"merge VocCurriculum.initial() into the curriculum its reset returns"
            )
        out = dict(curriculum)
        if self.gate:
            if self.metric not in info.metrics:
                raise KeyError(f"VocCurriculum.metric {self.metric!r} is not a metric; have {sorted(info.metrics)}")
            fast, slow, count = converged_update(
                curriculum["voc_metric_fast"],
                curriculum["voc_metric_slow"],
                curriculum["voc_metric_count"],
                jnp.asarray(info.metrics[self.metric], jnp.float32),
                self.fast_rate,
                self.slow_rate,
            )
            converged = is_converged(fast, slow, count, self.min_updates, self.rel_tol, self.abs_tol)
            out.update(voc_metric_fast=fast, voc_metric_slow=slow, voc_metric_count=count.astype(jnp.int32))
        else:
            converged = jnp.asarray(True)
        stage, start = voc_stage_advance(
            curriculum["voc_stage"],
            curriculum["voc_stage_start"],
            info.env_steps,
            voc_stage_durations(self.total_env_steps),
            converged,
        )
        out["voc_stage"] = stage
        out["voc_stage_start"] = start
        out["voc_scale"] = jnp.asarray(VOC_SCALES, jnp.float32)[stage]
        return out


def scene_voc_layout(model: mujoco.MjModel, scene) -> VocLayout:
    """The VOC layout of every object of a `wbm.sim.scene.SceneSpec`.

    Roots in object order; hinges in the objects' `hinges` order (object 0's,
    then object 1's: the demo's articulation order), so `VocTarget.joint_pos`
    is a row of the demo's `articulation (T, A)`.
    """
    roots = tuple(part_body_name(o, o.root) for o in scene.objects)
    hinges = tuple(object_hinge_joint_name(o, h.name) for o in scene.objects for h in o.hinges)
    return build_voc_layout(model, roots, hinges)
