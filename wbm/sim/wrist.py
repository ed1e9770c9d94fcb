"""The Sharpa floating-wrist controller in jnp (the twin of `robots.sharpa.wrist_control`).

Same inputs, same formula as the numpy reference (its module docstring derives
it: a pose error -> velocity command with gain kp, tracked in one step `tau`
by the Newton-Euler wrench of the rigid hand, the accelerations scaled together
to fit the per-component limits). It must
run at every physics substep, so a Sharpa task calls `wrist_ctrl` from its
`substep_control` hook; `tests/sim/test_sim_wrist.py` checks it against the
reference.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from robots.sharpa import constants as sc
from robots.sharpa import model as sharpa_model
from robots.sharpa.wrist_control import WristGains, WristInertia, wrist_inertia
from wbm.math import quat_conj, quat_mul, quat_rotate, quat_to_matrix, quat_to_rotvec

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
      mass `(2,)`, com_b `(2, 3)`, inertia_b `(2, 3, 3)`: each open hand's rigid inertia.
      gains: the controller gains.
    """

    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuators: np.ndarray
    mass: np.ndarray
    com_b: np.ndarray
    inertia_b: np.ndarray
    gains: WristGains


def build_wrist_layout(model: mujoco.MjModel, gains: WristGains | None = None) -> WristLayout:
    """Indices and inertias of both Sharpa wrists in `model` (any scene holding the bimanual robot)."""
    from robots.sharpa.wrist_control import wrist_gains

    inertias: list[WristInertia] = [wrist_inertia(model, s) for s in sc.SIDES]
    return WristLayout(
        qpos_adr=np.array([sharpa_model.wrist_qpos_slice(model, s).start for s in sc.SIDES], np.int32),
        dof_adr=np.array([sharpa_model.wrist_dof_slice(model, s).start for s in sc.SIDES], np.int32),
        actuators=np.stack([sharpa_model.actuator_ids(model, sc.WRIST_ACTUATORS[s]) for s in sc.SIDES]).astype(np.int32),
        mass=np.array([i.mass for i in inertias], np.float32),
        com_b=np.stack([i.com_b for i in inertias]).astype(np.float32),
        inertia_b=np.stack([i.inertia_b for i in inertias]).astype(np.float32),
        gains=wrist_gains() if gains is None else gains,
    )


def wrist_ctrl(layout: WristLayout, qpos, qvel, ctrl, target_pos_w, target_quat_w) -> Array:
    """`ctrl (nu,)` with both wrists' wrench motors set to track `target_pos_w (2, 3)`, `target_quat_w (2, 4)`.

    Reads the free joints' state from `qpos`/`qvel` (the angular velocity is in
    the palm frame there and is rotated into the world).
    """
    qpos, qvel = jnp.asarray(qpos), jnp.asarray(qvel)
    qa, da = layout.qpos_adr[:, None], layout.dof_adr[:, None]
    pos_w = qpos[qa + np.arange(3)]  # (2, 3)
    quat_w = qpos[qa + 3 + np.arange(4)]  # (2, 4)
    linvel_w = qvel[da + np.arange(3)]
    angvel_w = quat_rotate(quat_w, qvel[da + 3 + np.arange(3)])
    wrench = wrist_wrench(
        layout.gains, layout.mass, layout.com_b, layout.inertia_b, pos_w, quat_w, linvel_w, angvel_w,
        target_pos_w, target_quat_w,
    )  # (2, 6)
    return jnp.asarray(ctrl).at[layout.actuators].set(wrench)
