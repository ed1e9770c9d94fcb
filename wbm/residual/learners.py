"""The residual task's learner configs (no jax at import): FlashSAC, the release's recipe of each robot
(the default of `wbm train residual`), and PPO, the baseline."""

from __future__ import annotations

import dataclasses
from typing import Any

from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.flashsac_config import FlashSACConfig, FlashSACNetworkConfig, flashsac_config, g1_flashsac_config

RESIDUAL_NUM_ENVS = 2048
"""Envs per run of `wbm train residual` (the release's G1 count; its Sharpa recipe has 4,096, whose replay at
the recipe's size does not fit an H100 beside 2-3 variants: tools/device/residual_installment.sh)."""


def residual_ppo_config(num_envs: int = RESIDUAL_NUM_ENVS, num_steps: int = 24, **overrides: Any) -> PPOConfig:
    """PPO for the residual task: the `wbm.rl` defaults (BeyondMimic/rsl_rl) with initial std 0.1.

    Std 0.1 as the release's learner starts (facts, FlashSAC "Sharpa recipe"):
    the policy starts near the reference; in MuJoCo C with VOC 1, raw-action
    noise of std 1 ends most box_lift episodes within ~10 steps (a wrist pushed
    > 0.15 m off).
    `num_iterations` is not used by the adaptive learning rate; the run length is
    the trainer's plan. `reset_pool`: one batch of fresh resets per iteration
    instead of one per step (a reset is an MJX forward pass, ~1/6 of a control step).
    """
    network = overrides.pop("network", NetworkConfig(init_std=0.1))
    overrides.setdefault("reset_pool", True)
    return PPOConfig(num_envs=num_envs, num_steps=num_steps, num_iterations=100_000, network=network, **overrides)


def residual_flashsac_config(num_envs: int, **overrides: Any) -> FlashSACConfig:
    """FlashSAC for the residual task: the library's defaults (`wbm.rl.flashsac_config`) and `overrides`.

    `num_iterations` only seeds the cosine lr's horizon: once the trainer has its plan,
    `wbm.residual.train._set_plan` writes it into the state's `planned_env_steps`, and the lr decays over the
    planned run. `reset_pool` as in `residual_ppo_config`.
    """
    overrides.setdefault("network", FlashSACNetworkConfig())
    overrides.setdefault("reset_pool", True)
    overrides.setdefault("num_iterations", 100_000)
    return FlashSACConfig(num_envs=num_envs, **overrides)


def flashsac_recipe(robot: str, num_envs: int = RESIDUAL_NUM_ENVS) -> FlashSACConfig:
    """`residual_flashsac_config` with the release's recipe of `robot`: `g1_flashsac_config` for "g1_dex3"
    (action scale 10: the G1 task's residuals are per unit of a = 10 tanh(u)), else `flashsac_config`
    (Sharpa: action scale 1, the env maps one action unit to the release's residual scales 0.05 m,
    0.15 rad, 0.15 rad)."""
    recipe = g1_flashsac_config() if robot == "g1_dex3" else flashsac_config()
    kept = {f.name: getattr(recipe, f.name) for f in dataclasses.fields(recipe) if f.name not in ("num_envs", "num_iterations", "reset_pool")}
    return residual_flashsac_config(num_envs, **kept)
