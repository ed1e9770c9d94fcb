"""A toy control task in pure JAX that PPO must solve in seconds: a 2-D point mass reaching a goal.

The smallest env that exercises the whole interface: dict observations with a
privileged critic group, terminations (leaving the arena) and truncations
(time limit), per-term reward metrics, and curriculum entries (`goal_scale`,
the radius of the goal disk as a fraction of `goal_radius`, and the reward
weights `w/reach`, `w/effort`, `w/exit`).

Reward terms (`reward_terms`, see `wbm.rl.flashsac`): the reward is
`sum_k w_k term_k` with the unweighted terms in `metrics["term/<k>"]` and
the weighted ones in `metrics["reward/<k>"]`: reach `exp(-(d / sigma)^2)`,
effort `-|clip(action)|^2`, exit `1` on the terminating step.

Dynamics: double integrator, `vel += accel dt`, `pos += vel dt` (semi-implicit
Euler), `accel = max_accel * clip(action, -1, 1)`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.env import State
from wbm.rl.flashsac_config import FlashSACConfig, FlashSACNetworkConfig


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PointMassInfo:
    """Attributes: pos_w, vel_w, goal_w `(2,)` (m, m/s); step `()` int32 steps taken this episode."""

    pos_w: jax.Array
    vel_w: jax.Array
    goal_w: jax.Array
    step: jax.Array


@dataclasses.dataclass(frozen=True)
class PointMass:
    """Point mass on a plane; reward for being near a goal drawn at reset."""

    dt: float = 0.05
    """Control period (s)."""
    episode_steps: int = 100
    """Time limit (steps): the episode is truncated after it."""
    max_accel: float = 2.0
    """Acceleration at |action| = 1 (m/s^2)."""
    start_half_width: float = 1.0
    """Start position uniform in [-w, w]^2 (m)."""
    goal_radius: float = 1.0
    """Goals uniform in a disk of radius goal_radius x curriculum goal_scale (m)."""
    arena_half_width: float = 2.5
    """Leaving [-w, w]^2 terminates the episode (m)."""
    reach_sigma: float = 0.3
    """Reach reward exp(-(d / sigma)^2), d the distance to the goal (m)."""
    effort_weight: float = 0.01
    """Default curriculum weight `w/effort` of the penalty |clip(action)|^2."""
    exit_penalty: float = 10.0
    """Default penalty on the terminating step (curriculum weight `w/exit` = -exit_penalty)."""
    action_size: int = 2
    reward_terms: tuple[str, ...] = ("reach", "effort", "exit")
    """The reward terms, each weighted by `curriculum["w/<term>"]`."""

    def _obs(self, info: PointMassInfo, goal_scale: jax.Array) -> dict[str, jax.Array]:
        to_goal_w = info.goal_w - info.pos_w
        time_left = 1.0 - info.step.astype(jnp.float32) / self.episode_steps
        policy = jnp.concatenate([to_goal_w, info.vel_w])  # (4,)
        critic = jnp.concatenate([policy, time_left[None], goal_scale[None]])  # (6,) privileged: time, curriculum
        return {"policy": policy, "critic": critic}

    def default_weights(self) -> dict[str, jax.Array]:
        """`{"w/<term>": weight}`: the reward weights a curriculum without them gets."""
        return {
            "w/reach": jnp.asarray(1.0, jnp.float32),
            "w/effort": jnp.asarray(self.effort_weight, jnp.float32),
            "w/exit": jnp.asarray(-self.exit_penalty, jnp.float32),
        }

    def default_curriculum(self) -> dict[str, jax.Array]:
        return {"goal_scale": jnp.asarray(1.0, jnp.float32), **self.default_weights()}

    def reset(self, key: jax.Array, curriculum: dict[str, jax.Array] | None = None) -> State:
        curriculum = self.default_curriculum() if curriculum is None else curriculum
        k_pos, k_radius, k_angle = jax.random.split(key, 3)
        pos_w = jax.random.uniform(k_pos, (2,), minval=-self.start_half_width, maxval=self.start_half_width)
        radius = self.goal_radius * curriculum["goal_scale"] * jnp.sqrt(jax.random.uniform(k_radius))
        angle = jax.random.uniform(k_angle, minval=-jnp.pi, maxval=jnp.pi)
        goal_w = radius * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
        info = PointMassInfo(pos_w=pos_w, vel_w=jnp.zeros(2), goal_w=goal_w, step=jnp.zeros((), jnp.int32))
        zero = jnp.zeros(())
        return State(
            obs=self._obs(info, curriculum["goal_scale"]),
            reward=zero,
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            metrics={
                **{f"{p}/{k}": zero for p in ("reward", "term") for k in self.reward_terms},
                "distance": zero,
                "goal_scale": zero,
            },
            info=info,
            curriculum=curriculum,
        )

    def step(self, state: State, action: jax.Array) -> State:
        info: PointMassInfo = state.info
        a = jnp.clip(action, -1.0, 1.0)
        vel_w = info.vel_w + self.max_accel * a * self.dt
        pos_w = info.pos_w + vel_w * self.dt
        step = info.step + 1
        distance = jnp.linalg.norm(info.goal_w - pos_w)
        terminated = jnp.any(jnp.abs(pos_w) > self.arena_half_width)
        truncated = (step >= self.episode_steps) & ~terminated
        terms = {
            "reach": jnp.exp(-((distance / self.reach_sigma) ** 2)),
            "effort": -jnp.sum(a**2),
            "exit": terminated.astype(jnp.float32),
        }
        defaults = self.default_weights()  # a curriculum without weights (e.g. only goal_scale) uses these
        weighted = {
            k: jnp.asarray(state.curriculum.get(f"w/{k}", defaults[f"w/{k}"]), jnp.float32) * v for k, v in terms.items()
        }
        reward = sum(weighted.values())
        info = PointMassInfo(pos_w=pos_w, vel_w=vel_w, goal_w=info.goal_w, step=step)
        goal_scale = state.curriculum["goal_scale"]
        metrics = {f"reward/{k}": v for k, v in weighted.items()}
        metrics.update({f"term/{k}": v for k, v in terms.items()})
        return State(
            obs=self._obs(info, goal_scale),
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            metrics={**metrics, "distance": distance, "goal_scale": goal_scale},
            info=info,
            curriculum=state.curriculum,
        )


def pd_controller(obs: dict[str, jax.Array], kp: float = 2.0, kd: float = 2.0) -> jax.Array:
    """A hand-tuned reference policy (PD toward the goal), batched `(..., 4) -> (..., 2)`."""
    to_goal_w, vel_w = obs["policy"][..., :2], obs["policy"][..., 2:]
    return kp * to_goal_w - kd * vel_w


def point_mass_ppo_config() -> PPOConfig:
    """PPO sized for the toy task on a CPU: 128 envs, small MLPs, otherwise the PPO defaults."""
    return PPOConfig(
        num_envs=128,
        num_steps=24,
        num_iterations=60,
        network=NetworkConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), activation="elu", init_std=1.0),
    )


def point_mass_flashsac_config() -> FlashSACConfig:
    """FlashSAC sized for the toy task on a CPU: 8 envs, narrow trunks, a small buffer and warm-up.

    The release's networks (issue 27: BatchNorm on, critic BatchNorm in training mode over [(s, a); (s', a')],
    BN + ReLU after the down-projection, joint BN scale / bias projection) and the release's values: 2 blocks
    x4, RMSNorm, 101 atoms on [-5, 5], n-step 3, gamma 0.99, tau 0.01, lr 3e-4 cosine to 1.5e-4, alpha 0.01,
    target sigma 0.1, held noise, reward scaling, actor every 2nd update. Sized down (a CPU toy): envs, widths,
    batch, buffer, warm-up; 8 updates per collection (one update per env step: env steps, not updates, are
    what the toy test counts). Initial std 1 (PPO's) instead of the release's 0.1: the release's std is for
    residual policies that start on a good reference; here the reward (exp(-(d / 0.3)^2)) is ~0 until the goal
    is found (earlier networks, seed 0: 65 after 19,000 env steps with std 1; 18 after 10,000 with std 0.1).

    Actor head "upstream" (the FlashSAC library's and the release's default head; the residual recipes use
    the release's zero-gain "residual" head): the toy's mean must leave 0 quickly, which one gain per output
    moving at ~lr per Adam step does slowly. Measured (2-core CPU, env steps to a deterministic return of 65
    over 256 envs, evaluated every 400; PPO 43,008 / 43,008 / 33,792 on seeds 0 / 1 / 2): residual head
    8,800 / 10,800 / 7,200 (4.9x / 3.98x / 4.7x); upstream head 6,000 / 7,200 / 8,400 (7.2x / 6.0x / 4.02x;
    docs/benchmarks.md 2026-12-23); BatchNorm off beside it: 5,600 / 6,000 / 5,600.
    """
    return FlashSACConfig(
        num_envs=8,
        num_steps=25,
        num_iterations=200,
        updates_per_collection=8,
        batch_size=128,
        buffer_capacity=8 * 2500,
        learning_starts=800,
        precision="fp32",
        network=FlashSACNetworkConfig(actor_width=32, critic_width=64, init_std=1.0, actor_head="upstream"),
    )
