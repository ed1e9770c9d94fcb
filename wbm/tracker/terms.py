"""BeyondMimic's reward terms and terminations for whole-body tracking, pure jnp.

Kernels (from `wbm.rewards.tracking`; each is 1 on the reference and 1/e at
an error of sigma):

* `anchor_pos` = exp(-|p_a - p_a,ref|^2 / 0.3^2), `anchor_ori` = exp(-angle^2 / 0.4^2);
* `anchor_pos_fine`: the same anchor error at 0.1 m (not BeyondMimic's: `RewardOptions.anchor_pos_fine_sigma`),
  `anchor_pos_close` at 0.05 m (`RewardOptions.anchor_pos_close_sigma`);
* `body_pos` = exp(-mean_l |p_l - p~_l|^2 / 0.3^2) and `body_ori` (0.4) against the
  reference bodies re-anchored on the robot's anchor (x, y and yaw follow the robot:
  `relative_body_targets`), so they score posture, not drift; `body_pos_fine`: the same at 0.1 m (not BeyondMimic's:
  `RewardOptions.body_pos_fine_sigma`); `wrist_pos_close`: the two wrists' re-anchored error alone at 0.05 m
  (`RewardOptions.wrist_pos_close_sigma`);
* `body_lin_vel` (1.0 m/s) and `body_ang_vel` (3.14 rad/s): world-frame velocities;
* `planted_foot`: the world xy distance of each foot from the reference's while the reference plants it, at 0.05 m
  (not BeyondMimic's: `RewardOptions.planted_foot_sigma`);
* `com_over_feet`: the whole-body centre of mass's horizontal offset from the feet's midpoint against the
  reference's (not BeyondMimic's: `RewardOptions.com_over_feet_sigma`);

penalties: `action_rate` = sum (a - a_prev)^2, `joint_limit` = L1 excursion past
the soft limits, `foot_slip` = sum of |v_xy|^2 over the feet standing flat on the floor
(not BeyondMimic's: `RewardOptions.foot_slip_weight`). Reward = dt x sum_k w_k term_k (weights per second).

Terminations (failures; no bootstrap):

* `anchor_z`: |z_a - z_a,ref| > 0.25 m;
* `anchor_ori`: |g_z(q_a) - g_z(q_a,ref)| > 0.8, g = gravity in the anchor frame (a tilt
  difference; yaw never terminates);
* `end_effector_z`: any ankle/wrist with |z - z_ref| > 0.25 m (the re-anchoring keeps z);
* `anchor_xy`: the anchor's horizontal drift |xy_a - xy_a,ref| > 0.5 m (not BeyondMimic's: `TerminationOptions`).
"""

from __future__ import annotations

import typing

import jax
import jax.numpy as jnp

from wbm.rewards.tracking import (
    action_rate_l2,
    anchor_ori_exp,
    anchor_pos_exp,
    body_ang_vel_exp,
    body_lin_vel_exp,
    body_ori_exp,
    body_pos_exp,
    com_over_feet_exp,
    flat_foot_slip_l2,
    joint_limit_l1,
    planted_foot_pos_exp,
    relative_body_targets,
)
from wbm.tracker.config import RewardOptions, TerminationOptions
from wbm.tracker.observations import gravity_in_frame

Array = jax.Array


class FeetState(typing.NamedTuple):
    """The robot's feet for `foot_slip`: frame origins `pos_w (F, 3)`, `quat_w (F, 4)`, `lin_vel_w (F, 3)`, world;
    their sole spheres `sole_points_f (F, P, 3)` (centres, foot frame) and `sole_radius (F, P)` (m)."""

    pos_w: Array
    quat_w: Array
    lin_vel_w: Array
    sole_points_f: Array
    sole_radius: Array


KERNELS = (
    "anchor_pos", "anchor_pos_fine", "anchor_pos_close", "anchor_ori", "body_pos", "body_pos_fine", "wrist_pos_close",
    "body_ori", "body_lin_vel", "body_ang_vel", "planted_foot", "com_over_feet",
)
TERMINATIONS = ("anchor_z", "anchor_ori", "end_effector_z", "anchor_xy")
"""The failure flags of `tracking_terminations`, in the order a failure is named (`wbm.tracker.evaluate`)."""
PENALTIES = ("action_rate", "joint_limit", "foot_slip")


def tracking_kernels(
    cfg: RewardOptions,
    anchor_pos_w,
    anchor_quat_w,
    ref_anchor_pos_w,
    ref_anchor_quat_w,
    body_pos_w,
    body_quat_w,
    body_lin_vel_w,
    body_ang_vel_w,
    ref_body_pos_w,
    ref_body_quat_w,
    ref_body_lin_vel_w,
    ref_body_ang_vel_w,
    foot_index,
    wrist_index,
    com_w,
    ref_com_w,
) -> dict[str, Array]:
    """The twelve unweighted exp kernels `()` each (`KERNELS`).

    anchor `(3,)`, `(4,)`; bodies `(L, 3)` / `(L, 4)`, robot and reference, world frame; `foot_index (F,)`: the
    feet among the bodies (`planted_foot`, `com_over_feet`); `wrist_index (2,)`: the wrists (`wrist_pos_close`);
    whole-body centres of mass `(3,)`, robot and reference.
    """
    target_pos, target_quat = relative_body_targets(
        anchor_pos_w, anchor_quat_w, ref_anchor_pos_w, ref_anchor_quat_w, ref_body_pos_w, ref_body_quat_w
    )
    feet, ref_feet = body_pos_w[foot_index], ref_body_pos_w[foot_index]  # (F, 3) each
    return {
        "anchor_pos": anchor_pos_exp(anchor_pos_w, ref_anchor_pos_w, cfg.anchor_pos_sigma),
        "anchor_pos_fine": anchor_pos_exp(anchor_pos_w, ref_anchor_pos_w, cfg.anchor_pos_fine_sigma),
        "anchor_pos_close": anchor_pos_exp(anchor_pos_w, ref_anchor_pos_w, cfg.anchor_pos_close_sigma),
        "anchor_ori": anchor_ori_exp(anchor_quat_w, ref_anchor_quat_w, cfg.anchor_ori_sigma),
        "body_pos": body_pos_exp(body_pos_w, target_pos, cfg.body_pos_sigma),
        "body_pos_fine": body_pos_exp(body_pos_w, target_pos, cfg.body_pos_fine_sigma),
        "wrist_pos_close": body_pos_exp(body_pos_w[wrist_index], target_pos[wrist_index], cfg.wrist_pos_close_sigma),
        "body_ori": body_ori_exp(body_quat_w, target_quat, cfg.body_ori_sigma),
        "body_lin_vel": body_lin_vel_exp(body_lin_vel_w, ref_body_lin_vel_w, cfg.body_lin_vel_sigma),
        "body_ang_vel": body_ang_vel_exp(body_ang_vel_w, ref_body_ang_vel_w, cfg.body_ang_vel_sigma),
        "planted_foot": planted_foot_pos_exp(
            feet, ref_feet, ref_body_lin_vel_w[foot_index], cfg.planted_foot_sigma, cfg.planted_foot_speed
        ),
        "com_over_feet": com_over_feet_exp(com_w, feet, ref_com_w, ref_feet, cfg.com_over_feet_sigma),
    }


def tracking_penalties(
    cfg: RewardOptions, action, last_action, joint_pos, soft_lower, soft_upper, feet: FeetState
) -> dict[str, Array]:
    """The unweighted penalties `()` each (`PENALTIES`): `action_rate` (raw actions `(A,)`), `joint_limit` (body
    joints `(J,)` vs soft limits `(J,)`) and `foot_slip` (`feet`)."""
    return {
        "action_rate": action_rate_l2(action, last_action),
        "joint_limit": joint_limit_l1(joint_pos, soft_lower, soft_upper),
        "foot_slip": flat_foot_slip_l2(
            feet.pos_w, feet.quat_w, feet.lin_vel_w, feet.sole_points_f, feet.sole_radius, cfg.foot_slip_contact_height
        ),
    }


def weighted_terms(cfg: RewardOptions, raw: dict[str, Array], dt: float) -> dict[str, Array]:
    """`w_k x raw_k` (x dt when `cfg.scale_by_dt`) for every kernel and penalty in `raw`."""
    scale = dt if cfg.scale_by_dt else 1.0
    return {k: getattr(cfg, f"{k}_weight") * scale * v for k, v in raw.items()}


def tracking_terminations(
    cfg: TerminationOptions,
    anchor_pos_w,
    anchor_quat_w,
    ref_anchor_pos_w,
    ref_anchor_quat_w,
    end_effector_z,
    ref_end_effector_z,
) -> dict[str, Array]:
    """Failure flags `()` bool each (module docstring); end-effector heights `(E,)`."""
    g_robot = gravity_in_frame(anchor_quat_w)
    g_ref = gravity_in_frame(ref_anchor_quat_w)
    ee_err = jnp.abs(jnp.asarray(end_effector_z) - jnp.asarray(ref_end_effector_z))
    return {
        "anchor_z": jnp.abs(anchor_pos_w[2] - ref_anchor_pos_w[2]) > cfg.anchor_z,
        "anchor_ori": jnp.abs(g_robot[2] - g_ref[2]) > cfg.anchor_gravity_z,
        "end_effector_z": jnp.any(ee_err > cfg.end_effector_z),
        "anchor_xy": jnp.linalg.norm(anchor_pos_w[:2] - ref_anchor_pos_w[:2]) > cfg.anchor_xy,
    }
