"""`TrackerPolicy`: the trained tracker as a frozen, jit-able function for other tasks.

The residual tasks run the tracker inside their own MJX envs, so everything here
is a pure jnp function of arrays:

    tracker = TrackerPolicy.load("data/checkpoints/tracker")
    obs = tracker.build_obs(root_quat_w, root_ang_vel_b, joint_pos, joint_vel, last_action,
                            anchor_pos_w, anchor_quat_w, ref_joint_pos, ref_anchor_pos_w,
                            ref_anchor_quat_w)                    # (D,)
    targets = tracker.policy(obs)                                  # (29,) joint position targets
    raw = tracker.action(obs)                                      # (29,) the raw action: feed it
                                                                   # back as next step's last_action

`build_obs` takes the robot state (pelvis orientation and angular velocity in the
pelvis frame, the 29 body joints, the torso anchor pose) and the reference window
at frames t + `future_steps` (`reference_window` slices one out of a trajectory).
`policy(obs) = ref_joint_pos[t + 1] + action_scale * action(obs)`; the reference
for t + 1 is read back from the observation itself (its `ref_joint_pos` block
holds it relative to the default pose), so `policy` needs nothing but `obs`.
The hands are not the tracker's: the caller sets them.

The checkpoint is a `wbm.rl.checkpoint` directory (`config.json` +
`policy.safetensors`) whose metadata `"tracker"` entry carries the observation
contract (future steps, default pose, action scales, joint and body names).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from robots.g1_dex3 import constants as c
from wbm.rl.checkpoint import CheckpointError, load_checkpoint, mean_action, policy_fingerprint, save_checkpoint
from wbm.rl.config import NetworkConfig, ppo_config
from wbm.rl.networks import init_actor_critic
from wbm.rl.normalizer import init_running_stats
from wbm.rl.ppo import TrainState
from wbm.tracker.config import tracker_env_config
from wbm.tracker.observations import critic_extra_layout, layout_size, layout_slices, policy_layout, policy_observation
from wbm.tracker.reference import window_indices

METADATA_KEY = "tracker"
METADATA_FORMAT = "wbm.tracker"
METADATA_VERSION = 1


@dataclasses.dataclass(frozen=True)
class TrackerSpec:
    """The observation/action contract of a tracker checkpoint.

    Attributes:
      future_steps: (K,) reference frames ahead of t in the observation (first = 1).
      default_joint_pos: (29,) the default pose observations are relative to (rad).
      action_scale: (29,) rad of target per unit action.
      joint_names: (29,) body joints, in action order.
      anchor_body: the anchor (torso_link).
      tracked_bodies: (L,) bodies of the training rewards.
      ctrl_dt: control period (s).
    """

    future_steps: tuple[int, ...]
    default_joint_pos: tuple[float, ...]
    action_scale: tuple[float, ...]
    joint_names: tuple[str, ...]
    anchor_body: str
    tracked_bodies: tuple[str, ...]
    ctrl_dt: float

    def to_json(self) -> dict[str, Any]:
        return {"format": METADATA_FORMAT, "version": METADATA_VERSION, **dataclasses.asdict(self)}

    @staticmethod
    def from_json(data: dict[str, Any], where: str) -> TrackerSpec:
        if data.get("format") != METADATA_FORMAT or data.get("version") != METADATA_VERSION:
            raise CheckpointError(
                f"{where}: metadata['{METADATA_KEY}'] has format {data.get('format')!r} version {data.get('version')!r}; "
                f"expected {METADATA_FORMAT!r} version {METADATA_VERSION}"
            )
        fields = {f.name for f in dataclasses.fields(TrackerSpec)}
        missing = fields - set(data)
        if missing:
            raise CheckpointError(f"{where}: metadata['{METADATA_KEY}'] lacks {sorted(missing)}")
        values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items() if k in fields}
        spec = TrackerSpec(**values)
        if tuple(spec.joint_names) != c.BODY_JOINTS:
            raise CheckpointError(f"{where}: the tracker's joint_names are not constants.BODY_JOINTS")
        for name in ("default_joint_pos", "action_scale"):
            if len(getattr(spec, name)) != c.NUM_BODY_JOINTS:
                raise CheckpointError(f"{where}: metadata['{METADATA_KEY}'].{name} has {len(getattr(spec, name))} entries, expected 29")
        if not spec.future_steps or spec.future_steps[0] != 1:
            raise CheckpointError(f"{where}: metadata['{METADATA_KEY}'].future_steps={spec.future_steps}; the first must be 1")
        return spec

    @property
    def layout(self) -> tuple[tuple[str, int], ...]:
        return policy_layout(len(self.future_steps))

    @property
    def obs_size(self) -> int:
        return layout_size(self.layout)


def reference_window(spec: TrackerSpec, ref_joint_pos, ref_anchor_pos_w, ref_anchor_quat_w, frame, last=None):
    """The reference at frames `frame + future_steps` (held at `last`, default the trajectory's end).

    ref_joint_pos `(T, 29)`, ref_anchor_pos_w `(T, 3)`, ref_anchor_quat_w `(T, 4)`; frame `()` int.
    Returns `(K, 29), (K, 3), (K, 4)`.
    """
    ref_joint_pos = jnp.asarray(ref_joint_pos)
    last = ref_joint_pos.shape[0] - 1 if last is None else last
    idx = window_indices(jnp.asarray(frame), jnp.asarray(last), spec.future_steps)
    return ref_joint_pos[idx], jnp.asarray(ref_anchor_pos_w)[idx], jnp.asarray(ref_anchor_quat_w)[idx]


class TrackerPolicy:
    """A loaded tracker (see the module docstring). Build with `TrackerPolicy.load(path)`."""

    def __init__(self, checkpoint, spec: TrackerSpec):
        if checkpoint.obs_sizes["policy"] != spec.obs_size:
            raise CheckpointError(
                f"{checkpoint.path}: the policy reads {checkpoint.obs_sizes['policy']} observations but the tracker "
                f"spec (future_steps={spec.future_steps}) describes {spec.obs_size}"
            )
        if checkpoint.action_size != c.NUM_BODY_JOINTS:
            raise CheckpointError(f"{checkpoint.path}: action size {checkpoint.action_size}, expected 29 body joints")
        self.checkpoint = checkpoint
        self.spec = spec
        self.params = jax.tree_util.tree_map(jnp.asarray, checkpoint.params)
        self.normalizer = jax.tree_util.tree_map(jnp.asarray, checkpoint.normalizer)
        self._config = checkpoint.config
        self._default = jnp.asarray(spec.default_joint_pos, jnp.float32)
        self._scale = jnp.asarray(spec.action_scale, jnp.float32)
        self._next_ref = layout_slices(spec.layout)["ref_joint_pos"]

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrackerPolicy:
        """A checkpoint directory (or a run's checkpoint root: its latest)."""
        ckpt = load_checkpoint(path)
        meta = ckpt.metadata.get(METADATA_KEY)
        if meta is None:
            raise CheckpointError(f"{ckpt.path}: metadata has no '{METADATA_KEY}' entry; not a tracker checkpoint")
        return cls(ckpt, TrackerSpec.from_json(meta, str(ckpt.path / "config.json")))

    @property
    def weights_sha256(self) -> str:
        """The fingerprint of the acting weights (`policy_fingerprint`): a residual trained on this tracker records
        it, so that a tracker retrained in place (`data/checkpoints/tracker`) is not silently put under an old
        residual, while a float32 policy copy of the same tracker is accepted."""
        return policy_fingerprint(self.checkpoint)

    @property
    def obs_size(self) -> int:
        return self.spec.obs_size

    @property
    def future_steps(self) -> tuple[int, ...]:
        return self.spec.future_steps

    def build_obs(
        self,
        root_quat_w,
        root_ang_vel_b,
        joint_pos,
        joint_vel,
        last_action,
        anchor_pos_w,
        anchor_quat_w,
        ref_joint_pos,
        ref_anchor_pos_w,
        ref_anchor_quat_w,
    ) -> jax.Array:
        """The policy observation `(D,)`; argument shapes as `observations.policy_observation`."""
        return policy_observation(
            root_quat_w, root_ang_vel_b, joint_pos, joint_vel, last_action, anchor_pos_w, anchor_quat_w,
            ref_joint_pos, ref_anchor_pos_w, ref_anchor_quat_w, self._default,
        )

    def apply(self, params, normalizer, obs) -> jax.Array:
        """Raw action `(..., 29)` for explicit parameters (to pass them as jit arguments)."""
        return mean_action(self._config, params, normalizer, obs)

    def action(self, obs) -> jax.Array:
        """The raw (deterministic) action `(..., 29)`; `obs (..., D)`."""
        return self.apply(self.params, self.normalizer, obs)

    def targets_from_action(self, obs, action) -> jax.Array:
        """Joint position targets `(..., 29)`: the t + 1 reference read from `obs` plus scale x action."""
        ref_next = jnp.asarray(obs)[..., self._next_ref][..., : c.NUM_BODY_JOINTS] + self._default
        return ref_next + self._scale * action

    def policy(self, obs) -> jax.Array:
        """Joint position targets `(..., 29)` for `obs (..., D)`; jit-able, parameters closed over."""
        return self.targets_from_action(obs, self.action(obs))

    def reference_window(self, ref_joint_pos, ref_anchor_pos_w, ref_anchor_quat_w, frame, last=None):
        """`reference_window(self.spec, ...)`."""
        return reference_window(self.spec, ref_joint_pos, ref_anchor_pos_w, ref_anchor_quat_w, frame, last)


def tracker_spec(env) -> TrackerSpec:
    """The spec of a `TrackingEnv` (what its checkpoints store)."""
    cfg = env.cfg
    return TrackerSpec(
        future_steps=tuple(int(s) for s in cfg.future_steps),
        default_joint_pos=tuple(float(x) for x in np.asarray(env.default_joint_pos)),
        action_scale=tuple(float(x) for x in np.asarray(env.action_scale)),
        joint_names=tuple(c.BODY_JOINTS),
        anchor_body=cfg.anchor_body,
        tracked_bodies=tuple(cfg.tracked_bodies),
        ctrl_dt=float(env.ctrl_dt),
    )


def default_tracker_spec(cfg=None) -> TrackerSpec:
    """The spec a tracker trained with `cfg` (default `tracker_env_config()`) stores, without building its env."""
    from wbm.tracker.task import action_scale, default_joint_pos

    cfg = tracker_env_config() if cfg is None else cfg
    return TrackerSpec(
        future_steps=tuple(int(s) for s in cfg.future_steps),
        default_joint_pos=tuple(float(x) for x in default_joint_pos()),
        action_scale=tuple(float(x) for x in action_scale(cfg)),
        joint_names=tuple(c.BODY_JOINTS),
        anchor_body=cfg.anchor_body,
        tracked_bodies=tuple(cfg.tracked_bodies),
        ctrl_dt=float(cfg.ctrl_dt),
    )


def save_untrained_tracker(path: str | os.PathLike, seed: int = 0, hidden: tuple[int, ...] = (32,)) -> os.PathLike:
    """Write a tracker checkpoint with freshly initialized weights (iteration 0) to the directory `path`.

    It has the observation contract of `default_tracker_spec()` and loads with
    `TrackerPolicy.load`: what tests and CPU smoke runs of the residual tasks
    use where no trained tracker is shipped. Its actions are small random
    offsets (the policy head's init gain), not a balance controller.
    """
    spec = default_tracker_spec()
    config = dataclasses.replace(ppo_config(), network=NetworkConfig(actor_hidden=tuple(hidden), critic_hidden=tuple(hidden)))
    obs_sizes = {"policy": spec.obs_size, "critic": spec.obs_size + layout_size(critic_extra_layout(len(spec.tracked_bodies)))}
    params = init_actor_critic(jax.random.PRNGKey(seed), config.network, obs_sizes, c.NUM_BODY_JOINTS)
    state = TrainState(
        params=params,
        opt_state=None,
        normalizer={g: init_running_stats(d) for g, d in obs_sizes.items()},
        envs=None,
        key=jax.random.PRNGKey(seed),
        iteration=jnp.zeros((), jnp.int32),
        lr=jnp.asarray(config.lr, jnp.float32),
        curriculum={},
        last_episode_return=jnp.zeros((), jnp.float32),
        last_episode_length=jnp.zeros((), jnp.float32),
    )
    return save_checkpoint(
        path, config, state, obs_sizes=obs_sizes, action_size=c.NUM_BODY_JOINTS,
        metadata={METADATA_KEY: spec.to_json(), "note": "untrained (initial weights), for tests and smoke runs"},
        include_env_state=False,
    )
