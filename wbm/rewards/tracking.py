"""Tracking rewards and penalties as pure kernels.

Every `*_exp` term is a Gaussian-type kernel `exp(-e / sigma^2)` of a squared
error `e`, in (0, 1], 1 at perfect tracking (`*_laplace`: `exp(-d / scale)` of
an unsquared distance); `sigma` is the error (m, rad,
m/s, rad/s) at which the reward falls to 1/e. `*_l2` / `*_l1` terms are
non-negative penalties (the task gives them negative weights). Leading axes
broadcast; the last axes are the ones named in each docstring. Positions in
m, quaternions wxyz, rotation errors are geodesic angles (rad).

The public kernels are jitted (one compile per shape in eager use; inlined
inside another jit). Defaults for the anchor/body terms are BeyondMimic's (facts: "Whole-body
tracking anchor"); object and imitation terms take their sigmas from the task.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from wbm.math import pose_relative, quat_angle_between, quat_conj, quat_mul, quat_rotate, yaw_quat

Array = jax.Array


@jax.jit
def pos_error(pos, pos_ref) -> Array:
    """Euclidean distance `(...)` between `(..., 3)` positions (m)."""
    d = jnp.asarray(pos) - jnp.asarray(pos_ref)
    return jnp.sqrt(jnp.maximum(jnp.sum(d * d, -1), 0.0))


@jax.jit
def rot_error(quat, quat_ref) -> Array:
    """Geodesic angle `(...)` in [0, pi] between `(..., 4)` wxyz rotations."""
    return quat_angle_between(quat, quat_ref)


def _sq_norm(d):
    return jnp.sum(d * d, -1)


# --- objects ---------------------------------------------------------------


@jax.jit
def object_pos_exp(pos_w, pos_ref_w, sigma: float) -> Array:
    """`exp(-||p - p_ref||^2 / sigma^2)`; `(..., 3) -> (...)` (one value per object part)."""
    return jnp.exp(-_sq_norm(jnp.asarray(pos_w) - jnp.asarray(pos_ref_w)) / sigma**2)


@jax.jit
def object_rot_exp(quat_w, quat_ref_w, sigma: float) -> Array:
    """`exp(-angle(q, q_ref)^2 / sigma^2)`; `(..., 4) -> (...)`."""
    return jnp.exp(-(rot_error(quat_w, quat_ref_w) ** 2) / sigma**2)


@jax.jit
def object_pose_exp(pos_w, quat_w, pos_ref_w, quat_ref_w, sigma_pos: float, sigma_rot: float) -> Array:
    """Product of `object_pos_exp` and `object_rot_exp`: high only when both match."""
    return object_pos_exp(pos_w, pos_ref_w, sigma_pos) * object_rot_exp(quat_w, quat_ref_w, sigma_rot)


def body_keypoints(offset: float) -> Array:
    """`(6, 3)` body-local keypoints at +-offset along x, y and z."""
    eye = jnp.eye(3, dtype=jnp.float32)
    return offset * jnp.concatenate([eye, -eye], axis=0)


@jax.jit
def object_keypoint_laplace(pos_w, quat_w, pos_ref_w, quat_ref_w, offset: float = 1.0, scale: float = 0.1) -> Array:
    """Object task of the CHORD release: `exp(-d / scale)`, d = mean keypoint distance; `(..., 3/4) -> (...)`.

    The 6 keypoints `body_keypoints(offset)` (release: +-1 m) are placed by the
    simulated and by the reference pose of each part; `d` is the mean of their
    6 distances (m), so position and rotation errors share one unit (a
    rotation by a small angle `a` about a part axis moves 4 of the 6 keypoints
    by `offset * a`). A Laplacian kernel (release scale 0.1 m) keeps a
    gradient `1 / scale` per metre at any error, where a Gaussian kernel's
    vanishes beyond a few sigmas.
    """
    kp = body_keypoints(offset)  # (6, 3)
    p, q = jnp.asarray(pos_w)[..., None, :], jnp.asarray(quat_w)[..., None, :]
    pr, qr = jnp.asarray(pos_ref_w)[..., None, :], jnp.asarray(quat_ref_w)[..., None, :]
    d = pos_error(p + quat_rotate(q, kp), pr + quat_rotate(qr, kp))  # (..., 6)
    return jnp.exp(-jnp.mean(d, -1) / scale)


@jax.jit
def relative_pose_exp(pos_w, quat_w, pos_ref_w, quat_ref_w, interaction_mask, sigma_pos: float, sigma_rot: float) -> Array:
    """Multi-object relative pose tracking, gated by the demo's interaction mask.

    For each ordered pair (i, j), the pose of j in i's frame `T_ij = T_i^-1 T_j`
    is compared with the reference's: `k_ij = exp(-||dp_ij||^2 / sigma_pos^2)
    * exp(-angle_ij^2 / sigma_rot^2)`. The result is the mean of `k_ij` over
    the pairs `interaction_mask[i, j]` marks (the diagonal is ignored), 0 when
    no pair interacts (the term is off outside interaction phases).

    Args:
      pos_w, pos_ref_w: `(..., K, 3)` object positions, simulated and reference.
      quat_w, quat_ref_w: `(..., K, 4)`.
      interaction_mask: `(..., K, K)` bool, from the demo only (never from the
        simulator, so the policy cannot switch the term off).

    Returns:
      `(...)` reward in [0, 1].
    """
    p, q = jnp.asarray(pos_w), jnp.asarray(quat_w)
    pr, qr = jnp.asarray(pos_ref_w), jnp.asarray(quat_ref_w)
    mask = jnp.asarray(interaction_mask).astype(bool)
    k = p.shape[-2]
    if mask.shape[-2:] != (k, k):
        raise ValueError(f"relative_pose_exp: interaction_mask has shape {tuple(mask.shape)}, expected (..., {k}, {k})")

    def rel(p, q):
        return pose_relative(p[..., :, None, :], q[..., :, None, :], p[..., None, :, :], q[..., None, :, :])  # (..., K, K, 3/4)

    rp, rq = rel(p, q)
    rpr, rqr = rel(pr, qr)
    kern = jnp.exp(-_sq_norm(rp - rpr) / sigma_pos**2) * jnp.exp(-(rot_error(rq, rqr) ** 2) / sigma_rot**2)
    mask = mask & ~jnp.eye(k, dtype=bool)
    m = mask.astype(kern.dtype)
    count = jnp.sum(m, (-2, -1))
    return jnp.where(count > 0, jnp.sum(kern * m, (-2, -1)) / jnp.maximum(count, 1.0), 0.0)


# --- imitation of the retargeted robot motion ------------------------------


@jax.jit
def joint_pos_exp(joint_pos, joint_pos_ref, sigma: float) -> Array:
    """`exp(-mean_j (q_j - q_ref_j)^2 / sigma^2)`; `(..., J) -> (...)`.

    Mean over joints (not sum) so one sigma means the same for hands with 7
    or 22 joints.
    """
    d = jnp.asarray(joint_pos) - jnp.asarray(joint_pos_ref)
    return jnp.exp(-jnp.mean(d * d, -1) / sigma**2)


@jax.jit
def wrist_pos_exp(wrist_pos_w, wrist_pos_ref_w, sigma: float) -> Array:
    """`exp(-mean_w ||p_w - p_ref_w||^2 / sigma^2)`; `(..., W, 3) -> (...)`."""
    d = jnp.asarray(wrist_pos_w) - jnp.asarray(wrist_pos_ref_w)
    return jnp.exp(-jnp.mean(_sq_norm(d), -1) / sigma**2)


@jax.jit
def wrist_rot_exp(wrist_quat_w, wrist_quat_ref_w, sigma: float) -> Array:
    """`exp(-mean_w angle_w^2 / sigma^2)`; `(..., W, 4) -> (...)`."""
    return jnp.exp(-jnp.mean(rot_error(wrist_quat_w, wrist_quat_ref_w) ** 2, -1) / sigma**2)


# --- whole-body tracking (BeyondMimic's set) -------------------------------


@jax.jit
def anchor_pos_exp(anchor_pos_w, anchor_pos_ref_w, sigma: float = 0.3) -> Array:
    """`exp(-||p - p_ref||^2 / sigma^2)` of the anchor body; `(..., 3) -> (...)`. BeyondMimic: w 0.5, sigma 0.3."""
    return jnp.exp(-_sq_norm(jnp.asarray(anchor_pos_w) - jnp.asarray(anchor_pos_ref_w)) / sigma**2)


@jax.jit
def anchor_ori_exp(anchor_quat_w, anchor_quat_ref_w, sigma: float = 0.4) -> Array:
    """`exp(-angle^2 / sigma^2)` of the anchor body; `(..., 4) -> (...)`. BeyondMimic: w 0.5, sigma 0.4."""
    return jnp.exp(-(rot_error(anchor_quat_w, anchor_quat_ref_w) ** 2) / sigma**2)


@jax.jit
def relative_body_targets(anchor_pos_w, anchor_quat_w, anchor_pos_ref_w, anchor_quat_ref_w, body_pos_ref_w, body_quat_ref_w):
    """Reference bodies re-anchored on the robot's anchor (heading and ground position).

    The reference motion is moved so that its anchor sits at the robot's
    anchor in x, y and yaw, keeping the reference's height, roll and pitch:
    `dq = yaw(q_anchor q_anchor_ref^-1)`, `p_target = [x_a, y_a, z_a_ref] +
    R(dq) (p_body_ref - p_anchor_ref)`, `q_target = dq q_body_ref`. The body
    terms then score posture, not drift (BeyondMimic's "relative" bodies).

    Args:
      anchor_pos_w, anchor_quat_w: `(..., 3)`, `(..., 4)` the robot's anchor.
      anchor_pos_ref_w, anchor_quat_ref_w: the reference anchor.
      body_pos_ref_w, body_quat_ref_w: `(..., L, 3)`, `(..., L, 4)` reference bodies.

    Returns:
      `(body_pos_target_w (..., L, 3), body_quat_target_w (..., L, 4))`.
    """
    pa, qa = jnp.asarray(anchor_pos_w), jnp.asarray(anchor_quat_w)
    pr, qr = jnp.asarray(anchor_pos_ref_w), jnp.asarray(anchor_quat_ref_w)
    dq = yaw_quat(quat_mul(qa, quat_conj(qr)))[..., None, :]  # (..., 1, 4)
    origin = jnp.concatenate([pa[..., :2], pr[..., 2:]], -1)[..., None, :]  # (..., 1, 3)
    pos = origin + quat_rotate(dq, jnp.asarray(body_pos_ref_w) - pr[..., None, :])
    quat = quat_mul(jnp.broadcast_to(dq, jnp.shape(body_quat_ref_w)), body_quat_ref_w)
    return pos, quat


@jax.jit
def body_pos_exp(body_pos_w, body_pos_target_w, sigma: float = 0.3) -> Array:
    """`exp(-mean_l ||p_l - p_target_l||^2 / sigma^2)`; `(..., L, 3) -> (...)`. BeyondMimic: w 1.0, sigma 0.3."""
    d = jnp.asarray(body_pos_w) - jnp.asarray(body_pos_target_w)
    return jnp.exp(-jnp.mean(_sq_norm(d), -1) / sigma**2)


@jax.jit
def body_ori_exp(body_quat_w, body_quat_target_w, sigma: float = 0.4) -> Array:
    """`exp(-mean_l angle_l^2 / sigma^2)`; `(..., L, 4) -> (...)`. BeyondMimic: w 1.0, sigma 0.4."""
    return jnp.exp(-jnp.mean(rot_error(body_quat_w, body_quat_target_w) ** 2, -1) / sigma**2)


@jax.jit
def body_lin_vel_exp(body_lin_vel_w, body_lin_vel_ref_w, sigma: float = 1.0) -> Array:
    """`exp(-mean_l ||v_l - v_ref_l||^2 / sigma^2)`; `(..., L, 3) -> (...)`. BeyondMimic: w 1.0, sigma 1.0."""
    d = jnp.asarray(body_lin_vel_w) - jnp.asarray(body_lin_vel_ref_w)
    return jnp.exp(-jnp.mean(_sq_norm(d), -1) / sigma**2)


@jax.jit
def body_ang_vel_exp(body_ang_vel_w, body_ang_vel_ref_w, sigma: float = 3.14) -> Array:
    """`exp(-mean_l ||w_l - w_ref_l||^2 / sigma^2)`; `(..., L, 3) -> (...)`. BeyondMimic: w 1.0, sigma 3.14."""
    d = jnp.asarray(body_ang_vel_w) - jnp.asarray(body_ang_vel_ref_w)
    return jnp.exp(-jnp.mean(_sq_norm(d), -1) / sigma**2)


# --- regularizers ----------------------------------------------------------


@jax.jit
def action_rate_l2(action, prev_action) -> Array:
    """`sum_i (a_i - a_prev_i)^2`; `(..., A) -> (...)`. BeyondMimic weight -0.1; CHORD release -0.005."""
    d = jnp.asarray(action) - jnp.asarray(prev_action)
    return jnp.sum(d * d, -1)


@jax.jit
def action_l2(action) -> Array:
    """`sum_i a_i^2`; `(..., A) -> (...)`. CHORD release weight -0.002."""
    a = jnp.asarray(action)
    return jnp.sum(a * a, -1)


@jax.jit
def flat_foot_slip_l2(foot_pos_w, foot_quat_w, foot_lin_vel_w, sole_points_f, sole_radius, contact_height) -> Array:
    """`sum_f flat_f |v_xy,f|^2` (m^2/s^2): horizontal speed of each foot that stands flat on the floor.

    A foot is flat when the bottoms of all its sole spheres are below `contact_height` (m): sliding a planted
    sole is penalized, a heel rising about the toes (whose frame origin moves while the toes stay put) is not.
    Feet: `foot_pos_w (F, 3)`, `foot_quat_w (F, 4)`, `foot_lin_vel_w (F, 3)` of the foot frame origins, world;
    `sole_points_f (F, P, 3)` sphere centres in each foot's frame, `sole_radius (F, P)`.
    """
    centres_w = jnp.asarray(foot_pos_w)[:, None, :] + quat_rotate(jnp.asarray(foot_quat_w)[:, None, :], sole_points_f)
    flat = jnp.all(centres_w[..., 2] - sole_radius < contact_height, axis=-1)  # (F,)
    v_xy = jnp.asarray(foot_lin_vel_w)[:, :2]
    return jnp.sum(jnp.where(flat, jnp.sum(v_xy * v_xy, -1), 0.0), -1)


@jax.jit
def planted_foot_pos_exp(foot_pos_w, ref_foot_pos_w, ref_foot_lin_vel_w, sigma: float, planted_speed: float) -> Array:
    """Mean over the feet of `exp(-||p_xy - p_ref,xy||^2 / sigma^2)`, a foot counting 1 while the reference's foot
    moves (horizontal speed >= `planted_speed`, m/s): where the reference plants a foot, the robot's stands there,
    in the world. Feet `(F, 3)` frame origins, robot and reference, and the reference's velocities `(F, 3)`."""
    d = jnp.asarray(foot_pos_w)[:, :2] - jnp.asarray(ref_foot_pos_w)[:, :2]
    planted = jnp.linalg.norm(jnp.asarray(ref_foot_lin_vel_w)[:, :2], axis=-1) < planted_speed
    return jnp.mean(jnp.where(planted, jnp.exp(-_sq_norm(d) / sigma**2), 1.0), -1)


def com_over_feet_exp(com_w, foot_pos_w, ref_com_w, ref_foot_pos_w, sigma: float) -> Array:
    """`exp(-||e||^2 / sigma^2)`, `e` the horizontal offset of the whole-body centre of mass from the feet's
    midpoint, robot's minus reference's: how far the robot leans (or sits back) over its feet compared with the
    reference, wherever both stand. COMs `(3,)`, feet `(F, 3)` frame origins, world frame."""
    lead = jnp.asarray(com_w)[:2] - jnp.mean(jnp.asarray(foot_pos_w)[:, :2], axis=0)
    ref_lead = jnp.asarray(ref_com_w)[:2] - jnp.mean(jnp.asarray(ref_foot_pos_w)[:, :2], axis=0)
    return jnp.exp(-_sq_norm(lead - ref_lead) / sigma**2)


@jax.jit
def soft_joint_limits(lower, upper, factor: float = 1.0):
    """Limits shrunk about their midpoint to `factor` of the range; `(J,), (J,) -> (J,), (J,)`."""
    lo, hi = jnp.asarray(lower), jnp.asarray(upper)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * factor
    return mid - half, mid + half


@jax.jit
def joint_limit_l1(joint_pos, lower, upper) -> Array:
    """`sum_j max(0, lower_j - q_j) + max(0, q_j - upper_j)` (rad); `(..., J) -> (...)`.

    0 inside the limits, growing linearly outside. BeyondMimic weight -10.
    Pass `soft_joint_limits(...)` to penalize before the hard stop.
    """
    q = jnp.asarray(joint_pos)
    return jnp.sum(jnp.maximum(0.0, jnp.asarray(lower) - q) + jnp.maximum(0.0, q - jnp.asarray(upper)), -1)
