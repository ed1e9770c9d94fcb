"""One interface over the two learners, PPO (`wbm.rl.ppo`) and FlashSAC (`wbm.rl.flashsac`).

The config's type picks the learner. Both train states have the fields the
trainers read: `params` and `normalizer` (what `mean_action` needs),
`envs`, `key`, `iteration`, `lr`, `curriculum`; FlashSAC's also has a
`buffer`, which checkpoints leave out.

    init_train_state(config, env, key, mesh)           -> state
    train_iteration(config, env, state, mesh, cur_fn)  -> (state, metrics)
    env_steps_per_iteration(config)                    -> num_envs x num_steps
    mean_action(config, params, normalizer, obs)       -> deterministic action (wbm.rl.checkpoint)
    fill_fresh(loaded, fresh)                          -> a loaded state whose unsaved parts
                                                          (envs, buffer) come from a fresh one
"""

from __future__ import annotations

import dataclasses
from typing import Any

from wbm.rl import ppo
from wbm.rl.config import PPOConfig, validate_config
from wbm.rl.flashsac_config import FlashSACConfig, validate_flashsac_config

LearnerConfig = PPOConfig | FlashSACConfig
ALGOS = ("flashsac", "ppo")


def algo_name(config: LearnerConfig) -> str:
    if isinstance(config, FlashSACConfig):
        return "flashsac"
    if isinstance(config, PPOConfig):
        return "ppo"
    raise TypeError(f"learner config is {type(config).__name__}; expected PPOConfig or FlashSACConfig")


def validate(config: LearnerConfig, num_devices: int = 1) -> None:
    if algo_name(config) == "flashsac":
        validate_flashsac_config(config, num_devices)
    else:
        validate_config(config, num_devices)


def env_steps_per_iteration(config: LearnerConfig) -> int:
    return int(config.num_envs * config.num_steps)


def init_train_state(config: LearnerConfig, env, key, mesh=None):
    if algo_name(config) == "flashsac":
        from wbm.rl import flashsac

        return flashsac.init_train_state(config, env, key, mesh)

    return ppo.init_train_state(config, env, key, mesh)


def train_iteration(config: LearnerConfig, env, ts, mesh=None, curriculum_fn=None):
    if algo_name(config) == "flashsac":
        from wbm.rl import flashsac

        return flashsac.train_iteration(config, env, ts, mesh, curriculum_fn)

    return ppo.train_iteration(config, env, ts, mesh, curriculum_fn)


def unsaved_fields(ts: Any) -> tuple[str, ...]:
    """Fields that a checkpoint may leave out (and `fill_fresh` restores)."""
    return tuple(f for f in ("envs", "buffer") if hasattr(ts, f))


def fill_fresh(loaded: Any, fresh: Any) -> Any:
    """`loaded` with every field it lacks (None: envs, buffer) taken from `fresh`."""
    return dataclasses.replace(
        loaded, **{f: getattr(fresh, f) for f in unsaved_fields(loaded) if getattr(loaded, f) is None}
    )
