"""The residual tasks behind one training and evaluation code path: the protocol and the registry.

`train_variants`, `wbm.residual.evaluate` and the CLI take any env that
follows `ResidualTask` (today `SharpaResidualEnv` and `G1ResidualEnv`); the
config's type picks the task (`build_task`), and a checkpoint's metadata
`robot` picks the config type back (`task_config_from_dict`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from wbm.errors import UsageError
from wbm.residual.config import SharpaResidualConfig, config_from_dict, config_to_dict, contact_reward_weights
from wbm.residual.g1_config import G1ResidualConfig, g1_config_from_dict, g1_config_to_dict

ROBOTS = {"sharpa": "sharpa_bimanual", "g1_dex3": "g1_dex3"}  # CLI name -> `robots.registry` name

TaskConfig = SharpaResidualConfig | G1ResidualConfig


class ResidualTask(Protocol):
    """What training and evaluation read from a residual env (besides the `wbm.sim.env.MjxEnv` interface).

    Attributes:
      robot_name: the `robots.registry` name (rollout files, checkpoints).
      cfg: the task config (`demo`, `weights`, `solver`, `iterations`, `ls_iterations`, `hand_table_collision`).
      reference: an `ObjectReference` (objects, part trajectories, hinges, interaction).
      num_frames, num_hinges: T and A of the reference; part_body `(K,)` body ids of the parts.
    """

    robot_name: str
    action_size: int
    episode_steps: int
    num_frames: int
    num_hinges: int
    part_body: np.ndarray

    def default_curriculum(self) -> dict[str, Any]: ...

    def eval_curriculum(self, init_object_noise: float = 0.0) -> dict[str, Any]: ...

    def hinge_angles(self, qpos) -> Any: ...

    def action_layout(self) -> dict[str, tuple[int, int]]: ...

    def rollout_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]: ...

    def record_robot(self, qpos) -> dict[str, Any]: ...

    def eval_frames(self, num_records: int) -> np.ndarray: ...

    def reference_robot(self, frames) -> dict[str, np.ndarray]: ...


def task_robot(cfg: TaskConfig) -> str:
    """The `robots.registry` name of a task config."""
    if isinstance(cfg, G1ResidualConfig):
        return "g1_dex3"
    if isinstance(cfg, SharpaResidualConfig):
        return "sharpa_bimanual"
    raise TypeError(f"task_robot: {type(cfg).__name__} is not a residual task config")


def build_task(cfg: TaskConfig, **kwargs: Any):
    """The env of a task config (`SharpaResidualEnv` or `G1ResidualEnv`; `kwargs` go to its constructor)."""
    if isinstance(cfg, G1ResidualConfig):
        from wbm.residual.g1_task import G1ResidualEnv

        return G1ResidualEnv(cfg, **kwargs)
    from wbm.residual.sharpa_task import SharpaResidualEnv

    return SharpaResidualEnv(cfg, **kwargs)


def task_config_to_dict(cfg: TaskConfig) -> dict[str, Any]:
    return g1_config_to_dict(cfg) if isinstance(cfg, G1ResidualConfig) else config_to_dict(cfg)


def task_config_from_dict(robot: str, data: dict[str, Any], source: str) -> TaskConfig:
    """The config of a checkpoint's metadata `task` entry, by its metadata `robot`."""
    if robot == "g1_dex3":
        return g1_config_from_dict(data, source)
    if robot == "sharpa_bimanual":
        return config_from_dict(data, source)
    raise ValueError(f"{source}: metadata robot {robot!r} is not a residual task robot ({sorted(ROBOTS.values())})")


def variant_config(cfg: TaskConfig, contact_reward: str) -> TaskConfig:
    """`cfg` with the contact reward `contact_reward` and its weights."""
    return dataclasses.replace(cfg, contact_reward=contact_reward, weights=contact_reward_weights(contact_reward, cfg.weights))


# The residual checkpoint's metadata key for the weights fingerprint of the tracker it was trained on.
TRACKER_SHA256_KEY = "tracker_sha256"


def tracker_fingerprint(env: ResidualTask) -> dict[str, str]:
    """The checkpoint metadata naming the frozen tracker's weights (a G1 env; the Sharpa's has no tracker: none)."""
    return {TRACKER_SHA256_KEY: env.tracker.weights_sha256} if hasattr(env, "tracker") else {}


def check_trained_tracker(metadata: dict[str, Any], env: ResidualTask, where: str) -> None:
    """Refuse to run a residual on a tracker other than the frozen one it was trained on.

    The residual's actions are corrections to that tracker's; a tracker retrained in place (the shipped
    `data/checkpoints/tracker` after a GPU installment) would put them under another policy without a sign.
    Checkpoints from before the fingerprint was recorded carry none and are not checked; nor is an env
    without a tracker (Sharpa).
    """
    trained_on = metadata.get(TRACKER_SHA256_KEY)
    if trained_on is not None and hasattr(env, "tracker") and trained_on != env.tracker.weights_sha256:
        raise UsageError(
            f"{where}: this residual was trained on the tracker whose weights have fingerprint {trained_on[:12]}..., but "
            f"{env.cfg.tracker} holds {env.tracker.weights_sha256[:12]}... (a retrained tracker?). Point "
            "metadata.task.tracker (or --tracker when training) at the tracker it was trained on."
        )
