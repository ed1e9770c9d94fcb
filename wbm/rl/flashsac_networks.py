"""FlashSAC's networks as plain pytrees (no flax): inverted-residual MLPs with BatchNorm and RMSNorm.

A trunk (facts, "FlashSAC": networks) maps `x (B, D) -> (B, H)`:

    BatchNorm(x)                        input normalization (running statistics, rate 0.01)
    h = BatchNorm(x) @ embed            bias-free embedding (D, H)
    for each block:                     inverted residual block (upstream `FlashSACBlock`)
        z = relu(BatchNorm(h @ up))                   up (H, e H), bias-free
        h = h + relu(BatchNorm(z @ down))             down (e H, H), bias-free
    RMSNorm(h) x scale                  (H,)

The actor's head gives the pre-tanh Gaussian's mean and raw log-std `(B, 2A)`
as `(h @ dir) x gain + b` (`actor_head` "residual", the release's head for
residual policies, `GainedUnitLinear`): `dir (H, 2A)` unit columns, `gain
(2A,)` zero at the start, so the mean is 0 and the std exactly `init_std`
for every state until the gains grow; or as `h @ dir + b` ("upstream", the
library's `NormalTanhPolicy`, for tasks learned from scratch). Each
critic's head `(H, atoms)` (unit columns, plus a bias) gives the logits of a
categorical value distribution over `atoms` evenly spaced on [v_min, v_max].
The two critics are one ensemble: every critic leaf has a leading axis of 2,
and `jax.vmap` runs them.

BatchNorm keeps its running statistics in a separate pytree (`mean`, `var`
per layer), so that the optimizer never sees them: in training mode
(`train=True`) a layer normalizes with the batch's moments and returns the
statistics moved toward them by `bn_rate`; in evaluation mode it uses the
running statistics and returns them unchanged. `FlashSACNetworkConfig.batch_norm`
False makes every BatchNorm the identity (an ablation switch).

Weight projection (`project_weights`, after every Adam step; upstream
`normalize_parameters`, the release's `project_unit_parameters`): every
matrix's columns (trunk, the actor head's `dir`, the critic head's `w`) are
rescaled to unit norm; each BatchNorm's scale and bias are rescaled
*together* so that `|scale|^2 + |bias|^2 = features`; each RMSNorm scale to
norm sqrt(features). Head biases and the actor head's gains stay free: they
set the output range.

BatchNorm running variances are the unbiased batch variance (x B / (B - 1)),
as torch's `F.batch_norm` and the release keep them.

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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrunkParams:
    """Trainable trunk parameters.

    Attributes:
      in_scale, in_bias: `(D,)` affine of the input BatchNorm.
      embed: `(D, H)` bias-free embedding.
      blocks: per block `{"up": (H, eH), "up_scale", "up_bias": (eH,), "down": (eH, H), "down_scale",
        "down_bias": (H,)}` (the BatchNorm after each matrix).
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
    """BatchNorm running statistics of a trunk: `inputs` `{"mean", "var"}` `(D,)`; `blocks` per block
    `{"up": {"mean", "var"} (eH,), "down": {"mean", "var"} (H,)}`."""

    inputs: dict[str, jax.Array]
    blocks: tuple[dict[str, jax.Array], ...]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Net:
    """A trunk and its linear head: actor `{"dir": (H, 2A), "gain": (2A,) (residual head only), "b": (2A,)}`,
    critic `{"w": (H, atoms), "b": (atoms,)}` (module docstring)."""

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


def _affine_norm(scale: jax.Array, bias: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`(scale, bias) x sqrt(F) / sqrt(|scale|^2 + |bias|^2)`: the pair projected together (upstream)."""
    sq = jnp.sum(jnp.square(scale) + jnp.square(bias), axis=-1, keepdims=True)
    factor = math.sqrt(scale.shape[-1]) * jax.lax.rsqrt(sq + 1e-8)
    return scale * factor, bias * factor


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
                "up_scale": jnp.ones((wide,), jnp.float32),
                "up_bias": jnp.zeros((wide,), jnp.float32),
                "down": _unit_columns(orthogonal_init((wide, width), 1.0)(keys[2 + 2 * i])),
                "down_scale": jnp.ones((width,), jnp.float32),
                "down_bias": jnp.zeros((width,), jnp.float32),
            }
        )
        block_stats.append({"up": init_bn_stats(wide), "down": init_bn_stats(width)})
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
    mode (`running = (1 - rate) running + rate batch`; the running variance is the unbiased one,
    x B / (B - 1), as torch and the release), unchanged otherwise. The batch itself is normalized
    with the population variance.
    """
    if train:
        axes = tuple(range(x.ndim - 1))
        count = math.prod(x.shape[:-1])
        mean = jnp.mean(x, axis=axes)
        var = jnp.mean(jnp.square(x - mean), axis=axes)
        unbiased = var * (count / max(count - 1, 1))
        new_stats = {
            "mean": (1.0 - rate) * stats["mean"] + rate * jax.lax.stop_gradient(mean),
            "var": (1.0 - rate) * stats["var"] + rate * jax.lax.stop_gradient(unbiased),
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
        z, up_stats = norm(matmul(h, block["up"], dtype), block["up_scale"], block["up_bias"], bstats["up"], train, rate)
        z = jax.nn.relu(z)
        z, down_stats = norm(
            matmul(z, block["down"], dtype), block["down_scale"], block["down_bias"], bstats["down"], train, rate
        )
        h = h + jax.nn.relu(z)
        block_stats.append({"up": up_stats, "down": down_stats})
    return rms_norm(h, params.out_scale), TrunkStats(inputs=in_stats, blocks=tuple(block_stats))


def head_matrix(head: dict[str, jax.Array]) -> jax.Array:
    """`(H, out)` the head's effective matrix: `dir x gain` (residual actor head), `dir` (upstream), `w` (critic)."""
    if "gain" in head:
        return head["dir"] * head["gain"]
    return head["dir"] if "dir" in head else head["w"]


def apply_net(
    net: Net, stats: TrunkStats, x: jax.Array, train: bool, rate: float, dtype: Any = jnp.float32,
    use_batch_norm: bool = True,
):
    """Trunk and head: `x (B, D) -> (B, out)`, statistics."""
    h, stats = apply_trunk(net.trunk, stats, x, train, rate, dtype, use_batch_norm)
    if "gain" in net.head:  # gain after the unit-direction matmul (GainedUnitLinear)
        out = matmul(h, net.head["dir"], dtype) * net.head["gain"]
    else:
        out = matmul(h, net.head["dir" if "dir" in net.head else "w"], dtype)
    return out + net.head["b"], stats


def _init_critic_head(key: jax.Array, width: int, out: int) -> dict[str, jax.Array]:
    return {"w": _unit_columns(orthogonal_init((width, out), 1.0)(key)), "b": jnp.zeros((out,), jnp.float32)}


def _init_actor_head(key: jax.Array, width: int, action_size: int, config: FlashSACNetworkConfig) -> dict[str, jax.Array]:
    """Unit columns `dir`; the log-std half's bias at `log_std_offset` (raw 0 -> init_std).

    "residual" (`actor_head`): zero gains, so the mean is 0 and the std exactly `init_std` in every state
    (the release's residual head). "upstream": no gains, the mean and raw log-std vary with the state from
    the start (upstream's `NormalTanhPolicy`; its log-std bias starts at 0, here at the offset).
    """
    bias = jnp.concatenate([
        jnp.zeros((action_size,), jnp.float32),
        jnp.full((action_size,), log_std_offset(config), jnp.float32),
    ])
    head = {"dir": _unit_columns(orthogonal_init((width, 2 * action_size), 1.0)(key)), "b": bias}
    if config.actor_head == "residual":
        head["gain"] = jnp.zeros((2 * action_size,), jnp.float32)
    return head


def init_sac(
    key: jax.Array, config: FlashSACNetworkConfig, actor_in: int, critic_in: int, action_size: int
) -> tuple[SACParams, SACStats]:
    """Actor `(actor_in,) -> (2A,)` and 2 critics `(critic_in + A,) -> (atoms,)`, with their statistics."""
    k_actor, k_actor_head, k_critic = jax.random.split(key, 3)
    a_trunk, a_stats = init_trunk(k_actor, actor_in, config.actor_width, config)
    actor = Net(trunk=a_trunk, head=_init_actor_head(k_actor_head, config.actor_width, action_size, config))

    def one_critic(k):
        k_trunk, k_head = jax.random.split(k)
        trunk, stats = init_trunk(k_trunk, critic_in + action_size, config.critic_width, config)
        return Net(trunk=trunk, head=_init_critic_head(k_head, config.critic_width, config.num_atoms)), stats

    critic, c_stats = jax.vmap(one_critic)(jax.random.split(k_critic, 2))
    return SACParams(actor=actor, critic=critic), SACStats(actor=a_stats, critic=c_stats)


def project_weights(net: Net) -> Net:
    """The weight projection of the module docstring (matrices, BatchNorm pairs, RMSNorm scale, head matrix).

    Works on one net and on the stacked critics (leading ensemble axis) alike.
    """
    t = net.trunk
    blocks = []
    for b in t.blocks:
        up_scale, up_bias = _affine_norm(b["up_scale"], b["up_bias"])
        down_scale, down_bias = _affine_norm(b["down_scale"], b["down_bias"])
        blocks.append({
            "up": _unit_columns(b["up"]), "up_scale": up_scale, "up_bias": up_bias,
            "down": _unit_columns(b["down"]), "down_scale": down_scale, "down_bias": down_bias,
        })
    in_scale, in_bias = _affine_norm(t.in_scale, t.in_bias)
    trunk = TrunkParams(
        in_scale=in_scale,
        in_bias=in_bias,
        embed=_unit_columns(t.embed),
        blocks=tuple(blocks),
        out_scale=_scale_norm(t.out_scale),
    )
    matrix = "dir" if "dir" in net.head else "w"
    return Net(trunk=trunk, head=dict(net.head, **{matrix: _unit_columns(net.head[matrix])}))


def log_std_offset(config: FlashSACNetworkConfig) -> float:
    """The raw value whose bounded log-std (`log_std_from_raw`) is log(init_std): the head's initial bias."""
    lo, hi = config.log_std_min, config.log_std_max
    frac = (math.log(config.init_std) - lo) / (hi - lo)
    if not 0.0 < frac < 1.0:
        raise ValueError(f"FlashSACNetworkConfig.init_std {config.init_std} is outside exp([{lo}, {hi}])")
    return math.atanh(2.0 * frac - 1.0)


def log_std_from_raw(raw: jax.Array, config: FlashSACNetworkConfig) -> jax.Array:
    """Bounded log-std `log_std_min + (max - min)(tanh(raw) + 1) / 2` (upstream `NormalTanhPolicy`)."""
    lo, hi = config.log_std_min, config.log_std_max
    return lo + 0.5 * (hi - lo) * (jnp.tanh(raw) + 1.0)


def actor_distribution(
    actor: Net, stats: TrunkStats, x: jax.Array, config: FlashSACNetworkConfig, train: bool, dtype: Any = jnp.float32
) -> tuple[jax.Array, jax.Array, TrunkStats]:
    """Pre-tanh Gaussian `mean (B, A)`, `log_std (B, A)` and the actor's statistics."""
    out, stats = apply_net(actor, stats, x, train, config.bn_rate, dtype, config.batch_norm)
    mean, raw = jnp.split(out, 2, axis=-1)
    return mean, log_std_from_raw(raw, config), stats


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
