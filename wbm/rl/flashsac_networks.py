"""FlashSAC's networks as plain pytrees (no flax): inverted-residual MLPs with BatchNorm and RMSNorm.

A trunk (facts, "FlashSAC": networks) maps `x (B, D) -> (B, H)`:

    BatchNorm(x)                        input normalization (running statistics, rate 0.01)
    h = BatchNorm(x) @ embed            bias-free embedding (D, H)
    for each block:                     inverted residual block
        h = h + relu(BatchNorm(h @ up)) @ down        up (H, e H), down (e H, H), bias-free
    RMSNorm(h) x scale                  (H,)

The actor's head `(H, 2A)` gives the pre-tanh Gaussian's mean and log-std;
each critic's head `(H, atoms)` gives the logits of a categorical value
distribution over `atoms` evenly spaced on [v_min, v_max]. The two critics
are one ensemble: every critic leaf has a leading axis of 2, and `jax.vmap`
runs them.

BatchNorm keeps its running statistics in a separate pytree (`mean`, `var`
per layer), so that the optimizer never sees them: in training mode
(`train=True`) a layer normalizes with the batch's moments and returns the
statistics moved toward them by `bn_rate`; in evaluation mode it uses the
running statistics and returns them unchanged. `FlashSACNetworkConfig.batch_norm`
False makes every BatchNorm the identity (the toy preset's ablation).

Weight projection (`project_weights`, after every Adam step): every trunk
matrix's columns are rescaled to unit norm and every norm scale vector to
norm sqrt(features) (the norm of its all-ones init). The heads are not
projected: their biases and free scale set the output range (the mean
action, the logits).

`matmul` runs in the compute dtype (fp16 under mixed precision) on fp32
weights and returns fp32.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp

from wbm.rl.flashsac_config import FlashSACNetworkConfig
from wbm.rl.networks import orthogonal_init  # vmap-safe: the twin critics' init is vmapped (see its docstring)

BN_EPS = 1e-5
RMS_EPS = 1e-6
# The policy's log-std lives in [LOG_STD_MIN, LOG_STD_MAX] through a tanh (a smooth bound, no dead clip).
LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0
HEAD_GAIN = 0.01  # small heads: mean ~ 0, log-std ~ log(init_std), uniform critic logits at the start


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrunkParams:
    """Trainable trunk parameters.

    Attributes:
      in_scale, in_bias: `(D,)` affine of the input BatchNorm.
      embed: `(D, H)` bias-free embedding.
      blocks: per block `{"up": (H, eH), "bn_scale": (eH,), "bn_bias": (eH,), "down": (eH, H)}`.
      out_scale: `(H,)` RMSNorm scale.
    """

    in_scale: jax.Array
    in_bias: jax.Array
    embed: jax.Array
    blocks: tuple[dict[str, jax.Array], ...]
    out_scale: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrunkStats:
    """BatchNorm running statistics of a trunk: `inputs` `{"mean", "var"}` `(D,)`, `blocks` `(eH,)` each."""

    inputs: dict[str, jax.Array]
    blocks: tuple[dict[str, jax.Array], ...]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Net:
    """A trunk and its linear head: `head` `{"w": (H, out), "b": (out,)}`."""

    trunk: TrunkParams
    head: dict[str, jax.Array]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SACParams:
    """Trainable parameters: `actor` (head `(H, 2A)`), `critic` (2 stacked critics, head `(H, atoms)`)."""

    actor: Net
    critic: Net


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SACStats:
    """BatchNorm statistics of the actor and the (stacked) critics."""

    actor: TrunkStats
    critic: TrunkStats


def matmul(x: jax.Array, w: jax.Array, dtype: Any) -> jax.Array:
    """`x @ w` computed in `dtype`, returned as float32."""
    return jnp.matmul(x.astype(dtype), w.astype(dtype)).astype(jnp.float32)


def _unit_columns(w: jax.Array) -> jax.Array:
    return w / jnp.maximum(jnp.linalg.norm(w, axis=0, keepdims=True), 1e-12)


def _scale_norm(s: jax.Array) -> jax.Array:
    return s * (math.sqrt(s.shape[-1]) / jnp.maximum(jnp.linalg.norm(s, axis=-1, keepdims=True), 1e-12))


def init_bn_stats(size: int) -> dict[str, jax.Array]:
    return {"mean": jnp.zeros((size,), jnp.float32), "var": jnp.ones((size,), jnp.float32)}


def init_trunk(key: jax.Array, in_size: int, width: int, config: FlashSACNetworkConfig) -> tuple[TrunkParams, TrunkStats]:
    """Orthogonal matrices projected to unit columns, unit norm scales, zero biases; stats mean 0, var 1."""
    keys = jax.random.split(key, 1 + 2 * config.num_blocks)
    wide = config.expansion * width
    blocks, block_stats = [], []
    for i in range(config.num_blocks):
        blocks.append(
            {
                "up": _unit_columns(orthogonal_init((width, wide), 1.0)(keys[1 + 2 * i])),
                "bn_scale": jnp.ones((wide,), jnp.float32),
                "bn_bias": jnp.zeros((wide,), jnp.float32),
                "down": _unit_columns(orthogonal_init((wide, width), 1.0)(keys[2 + 2 * i])),
            }
        )
        block_stats.append(init_bn_stats(wide))
    params = TrunkParams(
        in_scale=jnp.ones((in_size,), jnp.float32),
        in_bias=jnp.zeros((in_size,), jnp.float32),
        embed=_unit_columns(orthogonal_init((in_size, width), 1.0)(keys[0])),
        blocks=tuple(blocks),
        out_scale=jnp.ones((width,), jnp.float32),
    )
    return params, TrunkStats(inputs=init_bn_stats(in_size), blocks=tuple(block_stats))


def batch_norm(
    x: jax.Array, scale: jax.Array, bias: jax.Array, stats: dict[str, jax.Array], train: bool, rate: float
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """`x (B, F)` normalized by the batch's moments (train) or the running ones (eval), then `x scale + bias`.

    Returns the output and the statistics: moved toward the batch moments by `rate` in training
    mode (`running = (1 - rate) running + rate batch`, the population variance), unchanged otherwise.
    """
    if train:
        axes = tuple(range(x.ndim - 1))
        mean = jnp.mean(x, axis=axes)
        var = jnp.mean(jnp.square(x - mean), axis=axes)
        new_stats = {
            "mean": (1.0 - rate) * stats["mean"] + rate * jax.lax.stop_gradient(mean),
            "var": (1.0 - rate) * stats["var"] + rate * jax.lax.stop_gradient(var),
        }
    else:
        mean, var, new_stats = stats["mean"], stats["var"], stats
    y = (x - mean) * jax.lax.rsqrt(var + BN_EPS)
    return y * scale + bias, new_stats


def rms_norm(x: jax.Array, scale: jax.Array) -> jax.Array:
    """`x / sqrt(mean(x^2) + eps) x scale` over the last axis."""
    return x * jax.lax.rsqrt(jnp.mean(jnp.square(x), axis=-1, keepdims=True) + RMS_EPS) * scale


def apply_trunk(
    params: TrunkParams, stats: TrunkStats, x: jax.Array, train: bool, rate: float, dtype: Any = jnp.float32,
    use_batch_norm: bool = True,
) -> tuple[jax.Array, TrunkStats]:
    """`x (B, D) -> (B, H)` and the (updated in training mode) statistics.

    `use_batch_norm` False (`FlashSACNetworkConfig.batch_norm`): every BatchNorm is the identity and the
    statistics come back unchanged.
    """
    norm = batch_norm if use_batch_norm else lambda x, scale, bias, st, train, rate: (x, st)
    h, in_stats = norm(x, params.in_scale, params.in_bias, stats.inputs, train, rate)
    h = matmul(h, params.embed, dtype)
    block_stats = []
    for block, bstats in zip(params.blocks, stats.blocks):
        z = matmul(h, block["up"], dtype)
        z, bstats = norm(z, block["bn_scale"], block["bn_bias"], bstats, train, rate)
        h = h + matmul(jax.nn.relu(z), block["down"], dtype)
        block_stats.append(bstats)
    return rms_norm(h, params.out_scale), TrunkStats(inputs=in_stats, blocks=tuple(block_stats))


def apply_net(
    net: Net, stats: TrunkStats, x: jax.Array, train: bool, rate: float, dtype: Any = jnp.float32,
    use_batch_norm: bool = True,
):
    """Trunk and head: `x (B, D) -> (B, out)`, statistics."""
    h, stats = apply_trunk(net.trunk, stats, x, train, rate, dtype, use_batch_norm)
    return matmul(h, net.head["w"], dtype) + net.head["b"], stats


def _init_head(key: jax.Array, width: int, out: int) -> dict[str, jax.Array]:
    w = orthogonal_init((width, out), HEAD_GAIN)(key)
    return {"w": w, "b": jnp.zeros((out,), jnp.float32)}


def init_sac(
    key: jax.Array, config: FlashSACNetworkConfig, actor_in: int, critic_in: int, action_size: int
) -> tuple[SACParams, SACStats]:
    """Actor `(actor_in,) -> (2A,)` and 2 critics `(critic_in + A,) -> (atoms,)`, with their statistics."""
    k_actor, k_actor_head, k_critic = jax.random.split(key, 3)
    a_trunk, a_stats = init_trunk(k_actor, actor_in, config.actor_width, config)
    actor = Net(trunk=a_trunk, head=_init_head(k_actor_head, config.actor_width, 2 * action_size))

    def one_critic(k):
        k_trunk, k_head = jax.random.split(k)
        trunk, stats = init_trunk(k_trunk, critic_in + action_size, config.critic_width, config)
        return Net(trunk=trunk, head=_init_head(k_head, config.critic_width, config.num_atoms)), stats

    critic, c_stats = jax.vmap(one_critic)(jax.random.split(k_critic, 2))
    return SACParams(actor=actor, critic=critic), SACStats(actor=a_stats, critic=c_stats)


def project_weights(net: Net) -> Net:
    """Unit-norm columns for every trunk matrix, norm sqrt(features) for every norm scale (heads untouched).

    Works on one net and on the stacked critics (leading ensemble axis) alike.
    """
    t = net.trunk
    blocks = tuple(
        {
            "up": _unit_columns(b["up"]),
            "bn_scale": _scale_norm(b["bn_scale"]),
            "bn_bias": b["bn_bias"],
            "down": _unit_columns(b["down"]),
        }
        for b in t.blocks
    )
    trunk = TrunkParams(
        in_scale=_scale_norm(t.in_scale),
        in_bias=t.in_bias,
        embed=_unit_columns(t.embed),
        blocks=blocks,
        out_scale=_scale_norm(t.out_scale),
    )
    return Net(trunk=trunk, head=net.head)


def log_std_from_raw(raw: jax.Array, init_std: float) -> jax.Array:
    """Bounded log-std `LOG_STD_MIN + (MAX - MIN)(tanh(raw + c) + 1) / 2`, with c such that raw = 0 gives log(init_std)."""
    frac = (math.log(init_std) - LOG_STD_MIN) / (LOG_STD_MAX - LOG_STD_MIN)
    if not 0.0 < frac < 1.0:
        raise ValueError(f"FlashSACNetworkConfig.init_std {init_std} is outside exp([{LOG_STD_MIN}, {LOG_STD_MAX}])")
    offset = math.atanh(2.0 * frac - 1.0)
    return LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(raw + offset) + 1.0)


def actor_distribution(
    actor: Net, stats: TrunkStats, x: jax.Array, config: FlashSACNetworkConfig, train: bool, dtype: Any = jnp.float32
) -> tuple[jax.Array, jax.Array, TrunkStats]:
    """Pre-tanh Gaussian `mean (B, A)`, `log_std (B, A)` and the actor's statistics."""
    out, stats = apply_net(actor, stats, x, train, config.bn_rate, dtype, config.batch_norm)
    mean, raw = jnp.split(out, 2, axis=-1)
    return mean, log_std_from_raw(raw, config.init_std), stats


def squashed_sample(
    mean: jax.Array, log_std: jax.Array, noise: jax.Array, scale: float
) -> tuple[jax.Array, jax.Array]:
    """`action = scale tanh(mean + std noise)` and its log-density `(B,)` (tanh and scale Jacobians included)."""
    u = mean + jnp.exp(log_std) * noise
    log_gauss = -0.5 * jnp.sum(jnp.square(noise) + 2.0 * log_std + math.log(2.0 * math.pi), axis=-1)
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|
    log_jac = jnp.sum(2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u)), axis=-1)
    log_prob = log_gauss - log_jac - mean.shape[-1] * math.log(scale)
    return scale * jnp.tanh(u), log_prob


def atoms(config: FlashSACNetworkConfig) -> jax.Array:
    """`(atoms,)` the support of the critics' distributions."""
    return jnp.linspace(config.v_min, config.v_max, config.num_atoms, dtype=jnp.float32)


def critic_logits(
    critic: Net, stats: TrunkStats, x: jax.Array, action: jax.Array, config: FlashSACNetworkConfig, train: bool,
    dtype: Any = jnp.float32,
) -> tuple[jax.Array, TrunkStats]:
    """Both critics' logits `(2, B, atoms)` for critic obs `x (B, Dc)` and actions `(B, A)`; stacked statistics."""
    xa = jnp.concatenate([x, action], axis=-1)
    return jax.vmap(lambda c, s: apply_net(c, s, xa, train, config.bn_rate, dtype, config.batch_norm))(critic, stats)


def project_distribution(
    probs: jax.Array, target_atoms: jax.Array, support: jax.Array
) -> jax.Array:
    """The categorical projection (C51) of mass `probs (..., M)` at `target_atoms (..., M)` onto `support (M,)`.

    Each target atom is clipped to [support[0], support[-1]] and its mass split between the two
    nearest support atoms in proportion to closeness: `out_i = sum_j p_j max(0, 1 - |clip(z_j) - s_i| / dz)`.
    """
    dz = support[1] - support[0]
    z = jnp.clip(target_atoms, support[0], support[-1])
    weight = jnp.clip(1.0 - jnp.abs(z[..., None, :] - support[:, None]) / dz, 0.0, 1.0)  # (..., M_out, M_in)
    return jnp.sum(weight * probs[..., None, :], axis=-1)
