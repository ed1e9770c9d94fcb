"""Learners in pure JAX (no flax): FlashSAC (off-policy, replay on the device) and PPO; network
pytrees, observation normalization, sharding over local devices, checkpoints (safetensors + config.json).

Modules:
  env         the env interface (`State`, `autoreset_step`, `check_env`)
  config      `PPOConfig`, `NetworkConfig`, `ppo_config()`
  flashsac_config  `FlashSACConfig`, `flashsac_config()` (the release's recipe)
  networks    MLP pytrees, Gaussian policy helpers
  flashsac_networks  inverted-residual BatchNorm/RMSNorm trunks, categorical critics
  normalizer  running mean/var
  batch       `EnvBatch` (running envs and episode counters), `rollout_metrics`: what both learners share
  ppo         `rollout`, `compute_gae`, `ppo_update`, `train_iteration`, `make_train`
  flashsac    replay buffer, n-step categorical critics, `collect_step`, `train_iteration`
  learner     one interface over both (init, iteration, env steps per iteration)
  curriculum  `CurriculumInfo`, `StagedSchedule`
  loop        `train_loop` (host loop: chunks, progress, checkpoints, resume)
  checkpoint  `save_checkpoint`, `load_checkpoint`, `load_policy`
  progress    `TrainingLogger` (rich bar, CSV, PNG)
  sharding    the 1-D device mesh
  toy         `PointMass`, a toy task for tests
"""

# Names are imported on first use (PEP 562), so that `import wbm.rl.config` (the CLI's
# option dataclasses) does not pull in jax, optax and safetensors.
_EXPORTS = {
    "Checkpoint": "checkpoint",
    "Policy": "checkpoint",
    "load_checkpoint": "checkpoint",
    "load_policy": "checkpoint",
    "save_checkpoint": "checkpoint",
    "NetworkConfig": "config",
    "PPOConfig": "config",
    "network_config": "config",
    "ppo_config": "config",
    "FlashSACConfig": "flashsac_config",
    "flashsac_config": "flashsac_config",
    "FlashSACState": "flashsac",
    "CurriculumInfo": "curriculum",
    "StagedSchedule": "curriculum",
    "Env": "env",
    "State": "env",
    "autoreset_step": "env",
    "check_env": "env",
    "observation_sizes": "env",
    "train_loop": "loop",
    "TrainState": "ppo",
    "compute_gae": "ppo",
    "make_train": "ppo",
    "ppo_update": "ppo",
    "rollout": "ppo",
    "train_iteration": "ppo",
    "env_mesh": "sharding",
}


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wbm.rl' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"wbm.rl.{module}"), name)
    globals()[name] = value
    return value


__all__ = [
    "Checkpoint",
    "CurriculumInfo",
    "Env",
    "FlashSACConfig",
    "FlashSACState",
    "NetworkConfig",
    "PPOConfig",
    "Policy",
    "StagedSchedule",
    "State",
    "TrainState",
    "autoreset_step",
    "check_env",
    "compute_gae",
    "env_mesh",
    "flashsac_config",
    "load_checkpoint",
    "load_policy",
    "make_train",
    "network_config",
    "observation_sizes",
    "ppo_config",
    "ppo_update",
    "rollout",
    "save_checkpoint",
    "train_iteration",
    "train_loop",
]
