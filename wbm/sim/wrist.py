"""The Sharpa floating-wrist controller in jnp (the twin of `robots.sharpa.wrist_control`).

Same inputs, same formula as the numpy reference (its module docstring derives
it: a pose error -> velocity command with gain kp, tracked in one step `tau`
by the Newton-Euler wrench of the rigid hand, the accelerations scaled together
to fit the per-component limits). It must run at every physics substep, so a
Sharpa task calls `wrist_ctrl` from its `substep_control` hook;
`tests/sim/test_sim_wrist.py` checks it against the reference.

The hand's inertia is taken **at the current finger pose** (`hand_inertia`,
from the bodies' poses the substep hook reads), not at the open pose. The
one-step law removes a velocity error e as e' = (1 - g) e, where g is the
ratio of the inertia it assumes to the one the wrist actually has; it is
stable only for g < 2. With the open-pose inertia, curling the fingers makes
g reach 2.57 about one palm axis (all finger joints at their upper limits;
2.45 over 300 random finger poses; the composite inertia at the pose itself
leaves g <= 1.1, the gap between a locked and an articulated hand), and a
closed hand held still blows up in MuJoCo C: angular velocity 21 rad/s after
0.2 s, 9,700 rad/s and 12.6 m of position error after 0.4 s, then a non-finite
state (the residual policy's finger actions reach such poses: the MJX "wrist
blow-up" of issue 26, `docs/results.md`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from robots.sharpa import constants as sc
from robots.sharpa import model as sharpa_model
from robots.sharpa.wrist_control import WristGains, WristInertia, wrist_gains, wrist_inertia
from wbm.math import quat_conj, quat_mul, quat_rotate, quat_rotate_inv, quat_to_matrix, quat_to_rotvec

Array = jax.Array


def wrist_wrench(
    gains: WristGains,
    mass,
    com_b,
    inertia_b,
    pos_w,
    quat_w,
    linvel_w,
    angvel_w,
    target_pos_w,
    target_quat_w,
    target_linvel_w=0.0,
    target_angvel_w=0.0,
) -> Array:
    """World-frame wrench `[force; torque] (..., 6)` at the wrist origin.

    Args:
      gains: kp (1/s), velocity time constant tau (s), per-axis limits (N, N m).
      mass: `(...)` kg; com_b: `(..., 3)` COM from the wrist origin, palm frame;
        inertia_b: `(..., 3, 3)` about the wrist origin, palm frame.
      pos_w, linvel_w, target_pos_w: `(..., 3)`; quat_w, target_quat_w: `(..., 4)` wxyz;
      angvel_w: `(..., 3)` palm angular velocity, world frame.
    """
    pos_w, quat_w = jnp.asarray(pos_w), jnp.asarray(quat_w)
    rot_w = quat_to_matrix(quat_w)  # (..., 3, 3)
    v_cmd = target_linvel_w + gains.kp * (jnp.asarray(target_pos_w) - pos_w)
    w_cmd = target_angvel_w + gains.kp * quat_to_rotvec(quat_mul(jnp.asarray(target_quat_w), quat_conj(quat_w)))
    acc = (v_cmd - linvel_w) / gains.velocity_time_constant
    alpha = (w_cmd - angvel_w) / gains.velocity_time_constant
    com_w = jnp.einsum("...ij,...j->...i", rot_w, jnp.asarray(com_b))
    inertia_w = rot_w @ jnp.asarray(inertia_b) @ jnp.swapaxes(rot_w, -1, -2)
    w = jnp.asarray(angvel_w)
    m = jnp.asarray(mass)[..., None]
    # Wrench = A s + b (A: commanded accelerations, b: velocity products); s scales the
    # accelerations together to fit the limits (the reference's docstring says why).
    A = jnp.concatenate([m * (acc + jnp.cross(alpha, com_w)),
                         jnp.einsum("...ij,...j->...i", inertia_w, alpha) + m * jnp.cross(com_w, acc)], axis=-1)
    b = jnp.concatenate([m * jnp.cross(w, jnp.cross(w, com_w)),
                         jnp.cross(w, jnp.einsum("...ij,...j->...i", inertia_w, w))], axis=-1)
    limit = jnp.asarray([gains.force_limit] * 3 + [gains.torque_limit] * 3, A.dtype)
    mag = jnp.abs(A)
    safe = jnp.where(mag > 1e-12, mag, 1.0)
    bound = jnp.where(mag > 1e-12, (limit - jnp.sign(A) * b) / safe, jnp.inf)  # s <= bound per component
    scale = jnp.clip(bound.min(axis=-1), 0.0, 1.0)[..., None]
    return jnp.clip(A * scale + b, -limit, limit)


@dataclasses.dataclass(frozen=True, eq=False)
class WristLayout:
    """Where the two wrists live in a compiled bimanual model (numpy, built once).

    Attributes:
      qpos_adr, dof_adr: `(2,)` first qpos / qvel index of each wrist's free joint (left, right).
      actuators: `(2, 6)` ctrl indices of each wrist's wrench motors [force xyz, torque xyz].
      mass `(2,)`, com_b `(2, 3)`, inertia_b `(2, 3, 3)`: each open hand's rigid inertia (the
        fallback when `wrist_ctrl` gets no body poses).
      hand_bodies: `(2, NB)` body ids of each hand, its palm (the wrist body) first.
      body_mass `(2, NB)`, body_ipos `(2, NB, 3)`, body_iquat `(2, NB, 4)` wxyz, body_inertia
        `(2, NB, 3)`: each hand body's mass, COM and principal inertia frame in its body frame.
      gains: the controller gains.
    """

    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuators: np.ndarray
    mass: np.ndarray
    com_b: np.ndarray
    inertia_b: np.ndarray
    hand_bodies: np.ndarray
    body_mass: np.ndarray
    body_ipos: np.ndarray
    body_iquat: np.ndarray
    body_inertia: np.ndarray
    gains: WristGains


def _hand_bodies(model: mujoco.MjModel, side: str) -> np.ndarray:
    """Body ids of `side`'s hand (every body whose tree root is its free palm), the palm first."""
    root = model.body(sc.WRIST_BODIES[side]).id
    rest = [b for b in range(model.nbody) if b != root and model.body_rootid[b] == root]
    return np.array([root] + rest, np.int32)


def build_wrist_layout(model: mujoco.MjModel, gains: WristGains | None = None) -> WristLayout:
    """Indices and inertias of both Sharpa wrists in `model` (any scene holding the bimanual robot)."""
    inertias: list[WristInertia] = [wrist_inertia(model, s) for s in sc.SIDES]
    bodies = np.stack([_hand_bodies(model, s) for s in sc.SIDES])  # (2, NB): both hands have the same tree
    return WristLayout(
        qpos_adr=np.array([sharpa_model.wrist_qpos_slice(model, s).start for s in sc.SIDES], np.int32),
        dof_adr=np.array([sharpa_model.wrist_dof_slice(model, s).start for s in sc.SIDES], np.int32),
        actuators=np.stack([sharpa_model.actuator_ids(model, sc.WRIST_ACTUATORS[s]) for s in sc.SIDES]).astype(np.int32),
        mass=np.array([i.mass for i in inertias], np.float32),
        com_b=np.stack([i.com_b for i in inertias]).astype(np.float32),
        inertia_b=np.stack([i.inertia_b for i in inertias]).astype(np.float32),
        hand_bodies=bodies,
        body_mass=np.asarray(model.body_mass[bodies], np.float32),
        body_ipos=np.asarray(model.body_ipos[bodies], np.float32),
        body_iquat=np.asarray(model.body_iquat[bodies], np.float32),
        body_inertia=np.asarray(model.body_inertia[bodies], np.float32),
        gains=wrist_gains() if gains is None else gains,
    )


def hand_inertia(layout: WristLayout, xpos, xquat) -> tuple[Array, Array, Array]:
    """Each hand's rigid inertia at the pose of its bodies: mass `(2,)`, com_b `(2, 3)`, inertia_b `(2, 3, 3)`.

    `xpos (nbody, 3)`, `xquat (nbody, 4)` wxyz are the bodies' world poses; the result is in the
    palm frame, about the wrist origin (`robots.sharpa.wrist_control.wrist_inertia` at that pose).
    """
    p = jnp.asarray(xpos)[layout.hand_bodies]  # (2, NB, 3)
    q = jnp.asarray(xquat)[layout.hand_bodies]  # (2, NB, 4)
    palm_q = q[:, :1]
    rel_q = quat_mul(quat_conj(palm_q), q)  # body -> palm rotation, (2, NB, 4)
    frame_q = quat_mul(rel_q, jnp.asarray(layout.body_iquat))  # principal inertia frame -> palm
    com = quat_rotate_inv(palm_q, p - p[:, :1]) + quat_rotate(rel_q, jnp.asarray(layout.body_ipos))  # (2, NB, 3)
    rot = quat_to_matrix(frame_q)  # (2, NB, 3, 3)
    inertia_c = jnp.einsum("...ij,...j,...kj->...ik", rot, jnp.asarray(layout.body_inertia), rot)  # about each COM
    m = jnp.asarray(layout.body_mass)  # (2, NB)
    r2 = jnp.sum(com * com, axis=-1)[..., None, None]
    parallel = m[..., None, None] * (r2 * jnp.eye(3) - com[..., :, None] * com[..., None, :])
    mass = jnp.sum(m, axis=1)
    com_b = jnp.sum(m[..., None] * com, axis=1) / mass[:, None]
    return mass, com_b, jnp.sum(inertia_c + parallel, axis=1)


def wrist_ctrl(layout: WristLayout, qpos, qvel, ctrl, target_pos_w, target_quat_w, xpos=None, xquat=None) -> Array:
    """`ctrl (nu,)` with both wrists' wrench motors set to track `target_pos_w (2, 3)`, `target_quat_w (2, 4)`.

    Reads the free joints' state from `qpos`/`qvel` (the angular velocity is in
    the palm frame there and is rotated into the world). With the bodies' poses
    `xpos (nbody, 3)`, `xquat (nbody, 4)` the hand's inertia is the one at its
    current finger pose (`hand_inertia`; the module docstring says why a task
    must pass them); without, the open hand's.
    """
    qpos, qvel = jnp.asarray(qpos), jnp.asarray(qvel)
    qa, da = layout.qpos_adr[:, None], layout.dof_adr[:, None]
    pos_w = qpos[qa + np.arange(3)]  # (2, 3)
    quat_w = qpos[qa + 3 + np.arange(4)]  # (2, 4)
    linvel_w = qvel[da + np.arange(3)]
    angvel_w = quat_rotate(quat_w, qvel[da + 3 + np.arange(3)])
    if xpos is None:
        mass, com_b, inertia_b = layout.mass, layout.com_b, layout.inertia_b
    else:
        mass, com_b, inertia_b = hand_inertia(layout, xpos, xquat)
    wrench = wrist_wrench(
        layout.gains, mass, com_b, inertia_b, pos_w, quat_w, linvel_w, angvel_w, target_pos_w, target_quat_w,
    )  # (2, 6)
    return jnp.asarray(ctrl).at[layout.actuators].set(wrench)
