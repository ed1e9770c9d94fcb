"""Reward and observation pieces both residual tasks share (bimanual Sharpa, G1 + Dex3).

Every residual task reads the robot's contacts per hand, link and object part
(`wbm.sim.contacts`), turns them into friction-cone wrenches and their support
on the per-part basis (`robot_support`), and scores them against the human's
support with the same `wbm.rewards` kernels (`contact_reward_terms`); the
weights come from the curriculum (`weighted_terms`), so the contact-reward
variants differ only in numbers.

Unintended contact is the release's in both (`wbm.rewards.contact.contact_terms`:
mean over parts, summed over hands). One reduction differs between the
release's tasks and is an option here:

* `force_closure`: `"union"` scores the two hands' wrenches together on the
  parts the human touches (`contact_terms`); `"per_hand"` scores each hand's
  own grasp, the best part per hand, summed over hands (the release's G1:
  "force closure 5 per hand"). It needs no human contact at all: the reduced
  objective for video references, where the demo has none. `"human_gated"` is
  the release's G1 objective (`objectives/recon_body.py`): per hand, the
  fraction of basis directions where the best part's support exceeds eps,
  averaged over the hands the human uses at the frame (0 when it uses none).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from wbm.math import quat_rotate_inv, quat_to_matrix
from wbm.rewards.contact import (
    ContactRewardConfig,
    contact_position_reward,
    contact_terms,
    force_closure_reward,
)
from wbm.rewards.wrench import primitive_wrenches, support
from wbm.sim.contacts import ContactReadout, contacts_to_world

Array = jax.Array

FORCE_CLOSURE_MODES = ("union", "per_hand", "human_gated")


def robot_support(readout_points_p, readout_normals_p, readout_mask, basis, part_rc, mu: float, num_edges: int) -> Array:
    """`(H, K, B)` support of the robot's contacts (readout `(H, K, C, ...)`) in the per-part basis `(K, B, 6)`."""
    w, wm = primitive_wrenches(readout_points_p, readout_normals_p, readout_mask, mu, num_edges, part_rc)  # (H, K, C*E, 6)
    return support(basis, w, wm)


def contact_reward_terms(
    cfg: Any,
    sigma_h,
    sigma_r,
    human_points_p,
    human_mask,
    robot_points_p,
    robot_mask,
    force_closure: str = "union",
) -> dict[str, Array]:
    """Unweighted contact terms of one env and frame.

    Args:
      cfg: a residual task config (reads `cws_beta`, `cws_var`, `cws_mode`, `active`,
        `force_closure_eps`, `position_sigma`).
      sigma_h, sigma_r: `(H, K, B)` human and robot supports (same basis).
      human_points_p, human_mask: `(H, K, Ch, 3)`, `(H, K, Ch)` the demo's contacts.
      robot_points_p, robot_mask: `(H, K, Cr, 3)`, `(H, K, Cr)` the readout.
      force_closure: the reduction of the module docstring.

    Returns:
      `cws`, `missed`, `unintended`, `force_closure` (`wbm.rewards.contact.contact_terms`
      and the reduction above) and `position`: `contact_position_reward` averaged over the
      (hand, part) pairs the human touches (0 when the human touches nothing).
    """
    if force_closure not in FORCE_CLOSURE_MODES:
        raise ValueError(f"contact_reward_terms: force_closure={force_closure!r}, expected one of {FORCE_CLOSURE_MODES}")
    ccfg = ContactRewardConfig(
        beta=cfg.cws_beta, var=cfg.cws_var, mode=cfg.cws_mode, active=cfg.active, force_closure_eps=cfg.force_closure_eps
    )
    terms = dict(contact_terms(sigma_h, sigma_r, ccfg))
    if force_closure == "per_hand":
        fc = force_closure_reward(sigma_r, cfg.force_closure_eps)  # (H, K)
        terms["force_closure"] = jnp.sum(jnp.max(fc, -1), -1)
    elif force_closure == "human_gated":
        covered = jnp.mean((jnp.max(jnp.asarray(sigma_r), axis=1) > cfg.force_closure_eps).astype(jnp.float32), -1)  # (H,)
        uses = jnp.any(jnp.asarray(human_mask), axis=(1, 2)).astype(jnp.float32)  # (H,) the human touches something
        terms["force_closure"] = jnp.sum(covered * uses) / jnp.maximum(jnp.sum(uses), 1.0)
    pos = contact_position_reward(human_points_p, human_mask, robot_points_p, robot_mask, cfg.position_sigma)  # (H, K)
    touched = jnp.any(jnp.asarray(human_mask), -1).astype(jnp.float32)
    terms["position"] = jnp.sum(pos * touched) / jnp.maximum(jnp.sum(touched), 1.0)
    return terms


def weighted_terms(curriculum: dict[str, Any], unweighted: dict[str, Array], prefix: str = "w/") -> dict[str, Array]:
    """`{name: w/<name> * term}` for every reward term (weights read from the curriculum)."""
    return {k: jnp.asarray(curriculum[prefix + k], jnp.float32) * v for k, v in unweighted.items()}


def rotation_6d(quat) -> Array:
    """First two columns of the rotation matrix `(..., 6)` (a continuous orientation feature)."""
    m = quat_to_matrix(quat)
    return jnp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def contacts_in_frame(c: ContactReadout, part_pos_w, part_quat_w, frame_pos_w, frame_quat_w):
    """Per hand and link, the deepest contact over parts, in a frame per hand.

    Args:
      c: the readout `(H, K, L)` (one contact per link).
      part_pos_w, part_quat_w: `(K, 3)`, `(K, 4)`.
      frame_pos_w, frame_quat_w: `(H, 3)`, `(H, 4)` the frame of each hand's contacts
        (the Sharpa wrists; the G1 anchor, repeated).

    Returns:
      pos, normal `(H, L, 3)` in that frame (0 where no contact), mask `(H, L)`, normal force `(H, L)` N.
    """
    pts_w, nrm_w = contacts_to_world(c, part_pos_w, part_quat_w)  # (H, K, L, 3)
    key = jnp.where(c.mask, c.dist, jnp.inf)  # (H, K, L)
    k = jnp.argmin(key, axis=1)  # (H, L)
    take = lambda x: jnp.take_along_axis(x, k[:, None, :, None], axis=1)[:, 0]  # noqa: E731
    p = take(pts_w)
    n = take(nrm_w)
    mask = jnp.any(c.mask, axis=1)  # (H, L)
    q = frame_quat_w[:, None, :]
    p_b = quat_rotate_inv(q, p - frame_pos_w[:, None, :])
    n_b = quat_rotate_inv(q, n)
    m = mask[..., None]
    force = jnp.sum(jnp.where(c.mask, c.force, 0.0), axis=1)  # (H, L)
    return jnp.where(m, p_b, 0.0), jnp.where(m, n_b, 0.0), mask, force
