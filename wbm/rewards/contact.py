"""Contact rewards on support-function vectors: CWS matching, missed and
unintended contact, force closure, and a contact-position ablation term.

Inputs are support vectors `sigma (..., B)` from `wbm.rewards.wrench.support`
of the human's (`sigma_h`, from the demo) and the robot's (`sigma_r`, from the
simulator) contacts on the same part, in the same basis. Definitions and
constants: `shared/facts/reference_numbers.md`, "Contact wrench space".

A direction b is *active* for a side when its support exceeds `active`
(1e-3); a side *touches* a part when any direction is active. The kernels are
jitted (static: `mode`, `config`) so eager calls compile once.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp

Array = jax.Array

CWSMode = Literal["paper", "per_direction"]


def _masked_mean(x, mask, axis, empty: float | Array = 0.0):
    """Mean of `x` over `axis` where `mask`; `empty` where the mask is all False."""
    mask = mask.astype(x.dtype)
    count = jnp.sum(mask, axis=axis)
    total = jnp.sum(x * mask, axis=axis)
    return jnp.where(count > 0, total / jnp.maximum(count, 1.0), empty)


@functools.partial(jax.jit, static_argnames=("mode",))
def cws_reward(sigma_h, sigma_r, beta: float = 0.1, var: float = 0.1, mode: CWSMode = "paper", active: float = 1e-3) -> Array:
    """Contact-wrench-space matching reward in [0, 1] (1 = same wrench space).

    With `under_b = max(0, (1 - beta) sh_b - sr_b)` (robot short of the
    human's band) and `over_b = max(0, sr_b - (1 + beta) sh_b)` (robot beyond
    it), a robot support within +-beta of the human's costs nothing:

    * mode="paper" (CHORD eq. 3): `exp(-(sum_b under_b^2 + sum_b over_b^2) / var)`.
    * mode="per_direction" (public release): `k_b = exp(-(under_b^2 + over_b^2) / var)`
      averaged over the directions active for the human, with `k_b = 0` where
      the robot is inactive (a missed direction). With no human-active
      direction the mean is empty: 1 if the robot is inactive too (nothing
      to match, as paper mode gives), else 0.

    Args:
      sigma_h, sigma_r: `(..., B)` supports (>= 0).
      beta: relative tolerance band; var: kernel variance.
      mode: "paper" or "per_direction".
      active: activity threshold (per_direction only).

    Returns:
      `(...)` reward.
    """
    sh, sr = jnp.asarray(sigma_h), jnp.asarray(sigma_r)
    if sh.shape[-1:] != sr.shape[-1:]:
        raise ValueError(f"cws_reward: sigma_h {tuple(sh.shape)} and sigma_r {tuple(sr.shape)} need the same basis size B")
    under = jnp.maximum(0.0, (1.0 - beta) * sh - sr)
    over = jnp.maximum(0.0, sr - (1.0 + beta) * sh)
    if mode == "paper":
        return jnp.exp(-(jnp.sum(under**2, -1) + jnp.sum(over**2, -1)) / var)
    if mode == "per_direction":
        h_act, r_act = sh > active, sr > active
        k = jnp.where(r_act, jnp.exp(-(under**2 + over**2) / var), 0.0)  # (..., B)
        empty = jnp.where(jnp.any(r_act, -1), 0.0, 1.0)
        return _masked_mean(k, h_act, -1, empty)
    raise ValueError(f"cws_reward: mode={mode!r}, expected 'paper' or 'per_direction'")


@jax.jit
def missed_contact(sigma_h, sigma_r, active: float = 1e-3) -> Array:
    """Fraction `(...)` of the human-active directions where the robot is inactive.

    0 when the human touches nothing (nothing can be missed). Release weight -1.
    """
    sh, sr = jnp.asarray(sigma_h), jnp.asarray(sigma_r)
    h_act = sh > active
    missed = (sr <= active).astype(sh.dtype)
    return _masked_mean(missed, h_act, -1, 0.0)


@jax.jit
def unintended_contact(sigma_h, sigma_r, active: float = 1e-3) -> Array:
    """Penalty `(...)` for touching a part the human does not touch.

    Per part: `1 + mean_b(sr_b^2)` when the human is inactive in every
    direction and the robot is active in some, else 0. Averaged over one
    hand's parts this is the release's per-hand "count / parts + mean squared
    support"; `contact_terms` sums that over hands (weight -10).
    """
    sh, sr = jnp.asarray(sigma_h), jnp.asarray(sigma_r)
    untouched_h = ~jnp.any(sh > active, -1)
    touched_r = jnp.any(sr > active, -1)
    return jnp.where(untouched_h & touched_r, 1.0 + jnp.mean(sr**2, -1), 0.0)


@jax.jit
def force_closure_reward(sigma_r, eps: float = 0.01) -> Array:
    """Fraction `(...)` of the B directions with robot support > eps.

    1 means every sampled direction can be resisted, i.e. (sampled) force
    closure; used when the reference contacts are unreliable (CHORD app. E).
    """
    sr = jnp.asarray(sigma_r)
    return jnp.mean((sr > eps).astype(sr.dtype), -1)


@jax.jit
def contact_position_reward(h_pos, h_mask, r_pos, r_mask, sigma: float) -> Array:
    """Contact-location matching (DexMachina-style ablation), per part.

    `d_i = min_j ||h_i - r_j||` over valid robot contacts j, for each valid
    human contact i; reward `exp(-mean_i d_i / sigma)` (a one-sided chamfer
    distance under an exp kernel). No valid robot contact gives 0; no valid
    human contact gives 1 if the robot has none either, else 0 (the same
    convention as `cws_reward(mode="per_direction")`).

    Args:
      h_pos: `(..., Ch, 3)` human contact points in the part frame; h_mask `(..., Ch)`.
      r_pos: `(..., Cr, 3)` robot contact points in the same frame; r_mask `(..., Cr)`.
      sigma: length scale (m).

    Returns:
      `(...)` reward in [0, 1].
    """
    hp, rp = jnp.asarray(h_pos), jnp.asarray(r_pos)
    hm, rm = jnp.asarray(h_mask).astype(bool), jnp.asarray(r_mask).astype(bool)
    hp = jnp.where(hm[..., None], hp, 0.0)
    rp = jnp.where(rm[..., None], rp, 0.0)
    diff = hp[..., :, None, :] - rp[..., None, :, :]  # (..., Ch, Cr, 3)
    sq = jnp.sum(diff * diff, -1)
    # sqrt'(0) is infinite: floor the square so gradients stay finite at contact.
    dist = jnp.sqrt(jnp.maximum(sq, 1e-12))
    dist = jnp.where(rm[..., None, :], dist, jnp.inf)
    nearest = jnp.min(dist, -1)  # (..., Ch)
    any_r = jnp.any(rm, -1)
    nearest = jnp.where(any_r[..., None], nearest, 0.0)  # keep inf out of the mean
    mean_d = _masked_mean(nearest, hm, -1, 0.0)
    reward = jnp.where(any_r, jnp.exp(-mean_d / sigma), 0.0)
    return jnp.where(jnp.any(hm, -1), reward, jnp.where(any_r, 0.0, 1.0))


@dataclasses.dataclass(frozen=True)
class ContactRewardConfig:
    """Contact reward settings; `contact_terms` uses all but the weights.

    Weights are applied by the task (`weighted_contact_reward`); the defaults
    are the public release's (facts): CWS 10, missed -1, unintended -10.
    """

    beta: float = 0.1
    """Relative tolerance band of the CWS kernel."""
    var: float = 0.1
    """CWS kernel variance."""
    mode: CWSMode = "per_direction"
    """CWS kernel: "paper" (eq. 3) or "per_direction" (release). Default is the
    release's: eq. 3 sums squared errors over all 512 directions, so it is ~0
    unless the supports nearly match, which gives the policy little gradient
    early in training."""
    active: float = 1e-3
    """Support above which a direction is active."""
    force_closure_eps: float = 0.01
    """Support above which a direction counts for the force-closure reward."""
    weight_cws: float = 10.0
    """Weight of "cws" (release: 10)."""
    weight_missed: float = -1.0
    """Weight of "missed" (release: -1)."""
    weight_unintended: float = -10.0
    """Weight of "unintended" (release: -10)."""
    weight_force_closure: float = 0.0
    """Not published; 0 keeps it a logged metric. The reduced objective
    (`force_closure_contact_config`) turns it on instead of CWS."""


def chord_contact_config() -> ContactRewardConfig:
    """The release's contact reward (CWS + missed + unintended)."""
    return ContactRewardConfig()


def force_closure_contact_config() -> ContactRewardConfig:
    """Reduced objective for unreliable reference contacts (CHORD app. E):
    force closure replaces CWS matching and missed contact; its weight (10, the
    CWS weight it replaces) is our choice, the paper gives none."""
    return ContactRewardConfig(weight_cws=0.0, weight_missed=0.0, weight_force_closure=10.0)


@functools.partial(jax.jit, static_argnames=("config",))
def contact_terms(sigma_h, sigma_r, config: ContactRewardConfig) -> dict[str, Array]:
    """Reduced contact terms for one env (or a batch: leading axes broadcast).

    Args:
      sigma_h, sigma_r: `(..., H, K, B)` supports per hand and part.
      config: a `ContactRewardConfig`.

    Returns:
      dict of `(...)` arrays, unweighted:
      * "cws": mean of `cws_reward` over the (hand, part) pairs the human
        touches; 0 when the human touches nothing (no contact phase: no
        reward to earn, and the policy is not paid for staying away).
      * "missed": mean of `missed_contact` over the same pairs; 0 when none.
      * "unintended": per hand, the mean of `unintended_contact` over the K
        parts (wrongly touched parts / K + their mean squared support / K),
        **summed** over the H hands as the release does (a pair counts when
        the robot's hand touches a part the human's same hand does not). The
        mean over all H*K pairs would be 1/H of the release's strength.
      * "force_closure": for each part, the robot's two hands together (the
        union of their wrenches, whose support is the max over hands), mean of
        `force_closure_reward` over the parts the human touches with any hand;
        0 when none.
    """
    sh, sr = jnp.asarray(sigma_h), jnp.asarray(sigma_r)
    if sh.ndim < 3 or sr.ndim < 3 or sh.shape[-1] != sr.shape[-1]:
        raise ValueError(f"contact_terms: sigma_h {tuple(sh.shape)} and sigma_r {tuple(sr.shape)}, expected (..., H, K, B) each")
    c = config
    h_touch = jnp.any(sh > c.active, -1)  # (..., H, K)
    pair_axes = (-2, -1)
    cws = _masked_mean(cws_reward(sh, sr, c.beta, c.var, c.mode, c.active), h_touch, pair_axes, 0.0)
    missed = _masked_mean(missed_contact(sh, sr, c.active), h_touch, pair_axes, 0.0)
    unintended = jnp.sum(jnp.mean(unintended_contact(sh, sr, c.active), -1), -1)  # mean over parts, sum over hands
    sr_union = jnp.max(sr, axis=-3)  # (..., K, B): support of the union over hands
    part_touch = jnp.any(h_touch, -2)  # (..., K)
    fc = _masked_mean(force_closure_reward(sr_union, c.force_closure_eps), part_touch, -1, 0.0)
    return {"cws": cws, "missed": missed, "unintended": unintended, "force_closure": fc}


def weighted_contact_reward(terms: dict[str, Array], config: ContactRewardConfig) -> Array:
    """`sum_name weight_name * terms[name]` over the four `contact_terms` outputs."""
    c = config
    return (
        c.weight_cws * terms["cws"]
        + c.weight_missed * terms["missed"]
        + c.weight_unintended * terms["unintended"]
        + c.weight_force_closure * terms["force_closure"]
    )
