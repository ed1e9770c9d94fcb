"""The floating-wrist controller of the bimanual Sharpa configuration (numpy reference).

The CHORD release drives each wrist with "force/torque tracking, kp 25, torque limit
45" (facts/reference_numbers.md). We read it as a two-stage tracking law evaluated at
**every physics substep** (dt = 0.01 s; the policy runs at 20 Hz, 5 substeps):

    velocity command    v_cmd = v_ref + kp * (p_ref - p)                  (world)
                        w_cmd = w_ref + kp * log(q_ref * conj(q))         (world rotation vector)
    one-step tracking   a     = (v_cmd - v) / tau,   alpha = (w_cmd - w) / tau,   tau = dt
    wrench at the wrist F     = m (a + alpha x c) + m w x (w x c)         = A_F s + b_F
    origin (world)      T     = I_o alpha + m c x a + w x (I_o w)         = A_T s + b_T
    saturation          s in [0, 1] the largest scale of (a, alpha) that keeps every
                        component of F and T within [-45, 45] (N, N m); then clamp

with m, c (COM offset from the wrist origin) and I_o (inertia about the wrist origin)
the whole hand's, taken rigid **at the current finger pose** (`wrist_inertia_of`) and
rotated into the world with the palm's orientation. Below the limits (s = 1) and for a rigid hand this is the
Newton-Euler wrench that removes the velocity error in one step; the position loop
then closes with continuous-time poles at s^2 + s/tau + kp/tau = 0, i.e.
omega_n = sqrt(kp / tau) = 50 rad/s and damping ratio 1 / (2 sqrt(kp tau)) = 1 for
kp = 25 1/s and tau = 0.01 s (discretely: the pose error shrinks by 1 - kp dt = 0.75
per substep). The stiffness this presents to a wrench at the wrist origin is m kp / tau
(3.3 kN/m for the 1.315 kg hand) and I_o kp / tau in rotation (4-23 N m/rad): stiff
enough to carry a held object (5 N pressed on a fingertip 0.2 m out moves the wrist
7 mm), while the limit bounds what the wrist can push with. The release's code is not
public; this reading is ours, and every number is a field of `WristGains`.

Saturation scales the commanded accelerations (a, alpha) together instead of clipping
each wrench component on its own: F and T couple a and alpha through the hand's COM
offset c (m c x a is the torque that keeps a translating hand from tipping about its
off-centre COM). Clipping F alone lets the hand accelerate at the 45 N limit while T
still carries m c x a for the full, unreachable a: a torque of ~m |c| |a| with no
rotation error behind it. Measured in MuJoCo C (left hand, 1.315 kg, |c| = 6.7 cm,
target stepped along x, 3 s): per-component clipping spins the hand to 11.6 rad/s for a
10 cm step (0.12 rad of orientation error appears from none) and diverges for 30 cm
(angular velocity ~1e8 rad/s, NaN in MuJoCo); scaling keeps the commanded direction of
the spatial acceleration, the hand does not turn, and it settles (`tests/robots/test_sharpa.py`).

Why the current pose and not the open one: the one-step law removes a velocity error e
as e' = (1 - g) e, g the ratio of the inertia it assumes to the inertia the wrist shows,
so it is stable only for g < 2. With the open hand's inertia, curled fingers give g up to
2.57 about one palm axis (every finger joint at its upper limit; 2.45 over 300 random
finger poses), and a curled hand held still diverges in MuJoCo C (21 rad/s after 0.2 s,
9,700 rad/s after 0.4 s, then a non-finite state); at the pose itself g <= 1.1 (a locked
vs an articulated hand) and the same hand stays within 0.03 rad/s
(`tests/sim/test_sim_wrist.py`).

Two things the env must do for this to hold: evaluate it every substep (holding one
wrench for five substeps with tau = dt is unstable; if it must run at 20 Hz, set tau to
the hold time) and write the wrench to the wrist motors' ctrl (`WRIST_ACTUATORS`),
which apply it at the wrist origin in the world frame. Gravity is not in the law: the
model compensates the hand's weight (`HAND_GRAVCOMP`).

The jnp twin belongs in wbm/sim (same inputs, same formula); `tests/robots/test_sharpa.py`
checks this reference in MuJoCo C.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from robots.sharpa import constants as c
from robots.sharpa.kinematics import Side
from robots.sharpa.model import wrist_dof_slice, wrist_qpos_slice


@dataclasses.dataclass(frozen=True)
class WristGains:
    kp: float  # 1/s, pose error -> velocity command
    velocity_time_constant: float  # s, velocity error -> acceleration (tau)
    force_limit: float  # N, per axis
    torque_limit: float  # N m, per axis


def wrist_gains() -> WristGains:
    """The CHORD release's wrist gains with tau = one physics step."""
    return WristGains(
        kp=c.WRIST_KP,
        velocity_time_constant=c.PHYSICS_DT,
        force_limit=c.WRIST_FORCE_LIMIT,
        torque_limit=c.WRIST_TORQUE_LIMIT,
    )


@dataclasses.dataclass(frozen=True)
class WristInertia:
    """Rigid-body inertia of one whole hand about its wrist origin, in the palm frame."""

    mass: float  # kg
    com_b: np.ndarray  # (3,) m, COM relative to the wrist origin, palm frame
    inertia_b: np.ndarray  # (3, 3) kg m^2 about the wrist origin, palm frame


def wrist_inertia(model: mujoco.MjModel, side: Side, qpos: np.ndarray | None = None) -> WristInertia:
    """Composite inertia of `side`'s hand (palm and every finger link) at `qpos`.

    Default `model.qpos0`: fingers at 0, i.e. the open hand (the result is in the palm
    frame, so the wrist pose does not matter). Works on any model that contains the
    hand (a scene with objects too). Equals the free joint's block of the joint-space
    mass matrix (tests check it against `mj_fullM`).
    """
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0 if qpos is None else qpos
    mujoco.mj_kinematics(model, data)
    return wrist_inertia_of(model, data, side)


def wrist_inertia_of(model: mujoco.MjModel, data: mujoco.MjData, side: Side) -> WristInertia:
    """`wrist_inertia` at the pose of `data` (its kinematics computed: `xpos`, `xipos`, `ximat`, `xmat`).

    What the controller must use at every step: the module docstring says why the open
    hand's inertia is not enough.
    """
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, c.WRIST_BODIES[side])
    bodies = [b for b in range(model.nbody) if _is_in_subtree(model, b, root)]
    p_w, r_w = data.xpos[root], data.xmat[root].reshape(3, 3)
    mass, first_moment, inertia_w = 0.0, np.zeros(3), np.zeros((3, 3))
    for b in bodies:
        m_b = model.body_mass[b]
        r = data.xipos[b] - p_w
        rot = data.ximat[b].reshape(3, 3)
        inertia_w += rot @ np.diag(model.body_inertia[b]) @ rot.T + m_b * (r @ r * np.eye(3) - np.outer(r, r))
        mass += m_b
        first_moment += m_b * r
    return WristInertia(mass=float(mass), com_b=r_w.T @ (first_moment / mass), inertia_b=r_w.T @ inertia_w @ r_w)


def _is_in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


def wrist_state(model: mujoco.MjModel, data: mujoco.MjData, side: Side) -> tuple[np.ndarray, ...]:
    """(pos_w (3,), quat_w (4,) wxyz, linvel_w (3,), angvel_w (3,)) of `side`'s wrist from qpos/qvel.

    The free joint's angular velocity is in the palm frame; it is rotated into the world.
    """
    qpos = data.qpos[wrist_qpos_slice(model, side)]
    qvel = data.qvel[wrist_dof_slice(model, side)]
    pos_w, quat_w = qpos[:3].copy(), qpos[3:].copy()
    angvel_w = quat_to_matrix(quat_w) @ qvel[3:]
    return pos_w, quat_w, qvel[:3].copy(), angvel_w


# ---------------------------------------------------------------------------------------
# wxyz quaternion helpers, numpy, broadcasting over leading axes.


def quat_mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product q1 * q2 (apply q2 first)."""
    w1, x1, y1, z1 = np.moveaxis(np.asarray(q1, float), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(q2, float), -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit wxyz -> (..., 3, 3)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 3) axis * angle, angle in [0, pi] (shortest rotation)."""
    q = np.asarray(q, float)
    q = np.where(q[..., :1] < 0.0, -q, q)
    vec = q[..., 1:]
    sin_half = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(sin_half, q[..., :1])
    # angle / sin(angle/2) -> 2 as the angle -> 0
    scale = np.where(sin_half > 1e-12, angle / np.maximum(sin_half, 1e-12), 2.0)
    return vec * scale


# ---------------------------------------------------------------------------------------


def wrist_wrench_np(
    pos_w: np.ndarray,
    quat_w: np.ndarray,
    linvel_w: np.ndarray,
    angvel_w: np.ndarray,
    target_pos_w: np.ndarray,
    target_quat_w: np.ndarray,
    inertia: WristInertia,
    gains: WristGains,
    target_linvel_w: np.ndarray | float = 0.0,
    target_angvel_w: np.ndarray | float = 0.0,
) -> np.ndarray:
    """World-frame wrench [force (3), torque (3)] at the wrist origin; see the module docstring.

    Shapes broadcast over leading axes: positions/velocities `(..., 3)`, quaternions
    `(..., 4)` wxyz; returns `(..., 6)`, within the gains' per-component limits (the
    commanded accelerations scaled together to fit, then clamped).
    Velocities are of the wrist origin (linear) and of the palm (angular), world frame.
    """
    rot_w = quat_to_matrix(quat_w)  # (..., 3, 3)
    pos_err = np.asarray(target_pos_w, float) - pos_w
    rot_err = quat_to_rotvec(quat_mul(target_quat_w, quat_conj(quat_w)))
    v_cmd = target_linvel_w + gains.kp * pos_err
    w_cmd = target_angvel_w + gains.kp * rot_err
    acc = (v_cmd - linvel_w) / gains.velocity_time_constant  # (..., 3)
    alpha = (w_cmd - angvel_w) / gains.velocity_time_constant  # (..., 3)
    com_w = np.einsum("...ij,j->...i", rot_w, inertia.com_b)  # (..., 3)
    inertia_w = rot_w @ inertia.inertia_b @ np.swapaxes(rot_w, -1, -2)  # (..., 3, 3)
    w = np.asarray(angvel_w, float)
    # Wrench = A s + b: A from the commanded accelerations, b from the velocity products.
    a_force = inertia.mass * (acc + np.cross(alpha, com_w))
    a_torque = np.einsum("...ij,...j->...i", inertia_w, alpha) + inertia.mass * np.cross(com_w, acc)
    b_force = inertia.mass * np.cross(w, np.cross(w, com_w))
    b_torque = np.cross(w, np.einsum("...ij,...j->...i", inertia_w, w))
    A = np.concatenate([a_force, a_torque], axis=-1)  # (..., 6)
    b = np.concatenate([b_force, b_torque], axis=-1)
    limit = np.repeat([gains.force_limit, gains.torque_limit], 3)
    scale = acceleration_scale_np(A, b, limit)[..., None]
    return np.clip(A * scale + b, -limit, limit)


def acceleration_scale_np(A: np.ndarray, b: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Largest s in [0, 1] with |A_i s + b_i| <= limit_i for every component i of `(..., 6)`.

    For A_i != 0 the bound is s <= (limit_i - sign(A_i) b_i) / |A_i|; a component whose bias
    alone is past the limit (in A's direction) gives s = 0 (the final clamp then holds it).
    """
    mag = np.abs(A)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(mag > 1e-12, (limit - np.sign(A) * b) / np.where(mag > 1e-12, mag, 1.0), np.inf)
    return np.clip(bound.min(axis=-1), 0.0, 1.0)
