"""MLP actor-critic as plain pytrees (no flax) and diagonal-Gaussian helpers.

A layer is `{"w": (in, out), "b": (out,)}`; an MLP is a tuple of layers; the
activation follows every layer but the last. All functions take any leading
batch shape: `x (..., in) -> (..., out)`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp

from wbm.rl.config import NetworkConfig

Layer = dict[str, jax.Array]
MLP = tuple[Layer, ...]

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "elu": jax.nn.elu,
    "relu": jax.nn.relu,
    "tanh": jnp.tanh,
    "silu": jax.nn.silu,
    "gelu": jax.nn.gelu,
}

# Orthogonal init gains as in CleanRL's ppo_continuous_action: sqrt(2) hidden,
# 0.01 on the policy head (initial actions ~ 0 so the log-std drives
# exploration), 1.0 on the value head.
HIDDEN_GAIN = math.sqrt(2.0)
POLICY_HEAD_GAIN = 0.01
VALUE_HEAD_GAIN = 1.0

_LOG_2PI = math.log(2.0 * math.pi)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ActorCriticParams:
    """Trainable parameters.

    Attributes:
      actor: MLP `(D_policy,) -> (A,)`, the Gaussian mean.
      critic: MLP `(D_critic,) -> (1,)`, the state value.
      log_std: `(A,)` state-independent log standard deviation of the policy.
    """

    actor: MLP
    critic: MLP
    log_std: jax.Array


def activation_fn(name: str) -> Callable[[jax.Array], jax.Array]:
    try:
        return ACTIVATIONS[name]
    except KeyError:
        raise ValueError(f"NetworkConfig.activation is {name!r}; expected one of {sorted(ACTIVATIONS)}") from None


@functools.lru_cache(maxsize=None)
def orthogonal_init(shape: tuple[int, int], scale: float) -> Callable[[jax.Array], jax.Array]:
    """`key -> (fan_in, fan_out)` orthogonal matrix (QR of a Gaussian), whose batched form (under `jax.vmap`)
    runs one QR after another instead of one batched QR.

    Why: on the CPU, jaxlib's batched LAPACK QR splits its batch into tasks on XLA's intra-op thread pool
    (one thread per core) and blocks its pool thread until they finish. When as many batched QRs as there
    are pool threads run at once (the actor's and critic's layers of `jax.vmap`ped variants on a 2-core
    machine), every thread waits and none runs a task: `jit(vmap(init))` of two variants with 512-wide
    layers never returned on the 2-core CPU (`wbm train residual --variants cws,none` froze with CPU time
    at 0 while the main thread waited in `BlockUntilReady`). Unbatched QRs run inline and cost nothing
    measurable at init. The values are those of `jax.nn.initializers.orthogonal` for each key.
    """
    init = jax.nn.initializers.orthogonal(scale=scale)

    @jax.custom_batching.custom_vmap
    def orthogonal(key):
        return init(key, shape, jnp.float32)

    @orthogonal.def_vmap
    def _one_at_a_time(axis_size, in_batched, key):
        if not in_batched[0]:
            return orthogonal(key), False
        return jax.lax.map(orthogonal, key), True

    return orthogonal


def init_mlp(key: jax.Array, sizes: Sequence[int], output_gain: float, hidden_gain: float = HIDDEN_GAIN) -> MLP:
    """Orthogonal weights (gain `hidden_gain`, last layer `output_gain`), zero biases.

    `sizes = (in, h1, ..., out)`.
    """
    keys = jax.random.split(key, len(sizes) - 1)
    layers = []
    for i, (k, fan_in, fan_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        gain = output_gain if i == len(sizes) - 2 else hidden_gain
        w = orthogonal_init((int(fan_in), int(fan_out)), float(gain))(k)
        layers.append({"w": w, "b": jnp.zeros((fan_out,), jnp.float32)})
    return tuple(layers)


def apply_mlp(layers: MLP, x: jax.Array, activation: str) -> jax.Array:
    """`x (..., in) -> (..., out)`; activation between layers, linear output."""
    act = activation_fn(activation)
    for i, layer in enumerate(layers):
        x = x @ layer["w"] + layer["b"]
        if i < len(layers) - 1:
            x = act(x)
    return x


def init_actor_critic(
    key: jax.Array, config: NetworkConfig, obs_sizes: Mapping[str, int], action_size: int
) -> ActorCriticParams:
    """Fresh parameters for `obs_sizes` (`{"policy": D}` and optional `"critic"`)."""
    k_actor, k_critic = jax.random.split(key)
    d_policy = obs_sizes["policy"]
    d_critic = obs_sizes.get("critic", d_policy)
    actor = init_mlp(k_actor, (d_policy, *config.actor_hidden, action_size), POLICY_HEAD_GAIN)
    critic = init_mlp(k_critic, (d_critic, *config.critic_hidden, 1), VALUE_HEAD_GAIN)
    log_std = jnp.full((action_size,), math.log(config.init_std), jnp.float32)
    return ActorCriticParams(actor=actor, critic=critic, log_std=log_std)


def actor_mean(params: ActorCriticParams, x: jax.Array, activation: str) -> jax.Array:
    """Normalized policy obs `(..., D)` -> action mean `(..., A)`."""
    return apply_mlp(params.actor, x, activation)


def critic_value(params: ActorCriticParams, x: jax.Array, activation: str) -> jax.Array:
    """Normalized critic obs `(..., Dc)` -> value `(...)`."""
    return apply_mlp(params.critic, x, activation)[..., 0]


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Log density of a diagonal Gaussian, summed over the last axis: `(..., A) -> (...)`."""
    z = (x - mean) * jnp.exp(-log_std)
    return -0.5 * jnp.sum(z**2 + 2.0 * log_std + _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian `(..., A) -> (...)`: sum of log_std + 0.5 log(2 pi e)."""
    return jnp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)


def gaussian_kl(mean_p: jax.Array, log_std_p: jax.Array, mean_q: jax.Array, log_std_q: jax.Array) -> jax.Array:
    """KL(p || q) of diagonal Gaussians, summed over the last axis: `(..., A) -> (...)`."""
    var_p = jnp.exp(2.0 * log_std_p)
    var_q = jnp.exp(2.0 * log_std_q)
    return jnp.sum(log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2.0 * var_q) - 0.5, axis=-1)
