"""FlashSAC configuration: frozen dataclasses built by factory functions (no jax at import).

Defaults follow `facts/reference_numbers.md`, section "Off-policy learner of the
release: FlashSAC" (Kim et al., arXiv 2604.04539, as ported in the release's
FlashCHORD, Sharpa recipe): inverted-residual MLPs with BatchNorm (rate 0.01)
and RMSNorm, unit-norm weight projection, 2 categorical critics of 101 atoms on
[-5, 5], Adam (0.9, 0.999, 1e-8) with lr 3e-4 cosine to 1.5e-4, actor and
temperature every 2nd critic step, tau 0.01, alpha 0.01 at the start, target
sigma 0.1, held noise with a zeta(2) hold of at most 16 steps, fp16 matmuls
with a dynamic loss scale (65,536, x2 after 2,000 good steps), uniform replay,
batch 2,048, n-step 3, gamma 0.99, capacity 4.19M, learning from 409,600
transitions, 4,096 envs, 8 updates per collection.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Literal

Precision = Literal["auto", "fp32", "fp16"]
PRECISIONS = typing.get_args(Precision)
ReplayObsDtype = Literal["auto", "float32", "float16"]
ActorHead = Literal["residual", "upstream"]
ACTOR_HEADS = typing.get_args(ActorHead)
REPLAY_OBS_DTYPES = typing.get_args(ReplayObsDtype)


@dataclasses.dataclass(frozen=True)
class FlashSACNetworkConfig:
    """Actor and critic trunks: bias-free embedding, inverted residual blocks, RMSNorm."""

    actor_width: int = 256
    """Width of the actor's residual stream (release Sharpa and G1 recipes: 256; library default 128)."""
    critic_width: int = 512
    """Width of each critic's residual stream (release recipes: 512; library default 256)."""
    num_blocks: int = 2
    """Inverted residual blocks per trunk (release: 2)."""
    expansion: int = 4
    """Each block widens by this factor and narrows back (release: 4)."""
    batch_norm: bool = True
    """BatchNorm on the input and after each block matrix (release: on). Off: those layers are the identity
    (their scale, bias and statistics stay at their init and the ONNX export folds nothing); an ablation
    switch (toy, 2-core CPU: 5,600 / 6,000 / 5,600 env steps to 65 off against 6,000 / 7,200 / 8,400 on,
    docs/benchmarks.md 2026-12-23)."""
    bn_rate: float = 0.01
    """BatchNorm running-statistics rate: `running = (1 - rate) running + rate batch` (release: 0.01)."""
    init_std: float = 0.1
    """Initial policy standard deviation before the tanh, the same for every state (the actor head's gains
    start at 0; release: 0.1 Sharpa, 0.05 G1)."""
    actor_head: ActorHead = "residual"
    """"residual": the release's head for residual policies (zero-gain unit-direction mean and log-std: mean 0
    and std `init_std` in every state at the start); "upstream": the FlashSAC library's head (unit-direction
    mean and log-std plus biases, state-dependent from the start). `wbm.rl.flashsac_networks` has both."""
    log_std_min: float = -10.0
    """Lower bound of the log-std (through a tanh; upstream and release default: -10; G1 recipe: -12.3)."""
    log_std_max: float = 2.0
    """Upper bound of the log-std (upstream and release default: 2; Sharpa recipe: ln 0.15 = -1.897,
    `flashsac_config`; G1 recipe: -0.30, a std of at most 0.74)."""
    num_atoms: int = 101
    """Atoms of each critic's categorical distribution (release: 101)."""
    v_min: float = -5.0
    """Lowest atom (in scaled-reward units; release: -5)."""
    v_max: float = 5.0
    """Highest atom (release: 5)."""


@dataclasses.dataclass(frozen=True)
class FlashSACConfig:
    """The off-policy learner of the release (see the module docstring for sources)."""

    num_envs: int = 4096
    """Parallel envs (release Sharpa: 4096, G1: 2048)."""
    num_steps: int = 10
    """Collection steps per iteration (each: one env step of all envs, insert, `updates_per_collection`
    updates, next action). Not a reference value: the release logs every step; we scan 10 per compiled
    call so that the host's per-iteration logging stays small (a 250M-step run is 6,100 rows)."""
    num_iterations: int = 6100
    """Planned iterations (6,100 x 4,096 x 10 = the release's 250M steps): the state's `planned_env_steps`, over
    which the cosine lr decays, starts at `num_iterations x num_envs x num_steps`; a loop that plans its run
    otherwise sets that field (`wbm.residual.train._set_plan`)."""
    updates_per_collection: int = 8
    """Critic updates per collection step (release Sharpa: 8, replay ratio 4 with batch 2048 / 4096 envs)."""
    batch_size: int = 2048
    """Transitions per update (release: 2048)."""
    buffer_capacity: int = 4_194_304
    """Replay transitions in total (release Sharpa: 4.19M; each env keeps capacity // num_envs steps)."""
    learning_starts: int = 409_600
    """Transitions in the buffer before the first update (release: 409,600)."""
    n_step: int = 3
    """Steps of the n-step return (release Sharpa: 3, G1: 7)."""
    gamma: float = 0.99
    """Discount per step; the bootstrap is discounted by gamma^n."""
    tau: float = 0.01
    """Polyak rate of the target critic (parameters and BatchNorm statistics; release: 0.01)."""
    actor_every: int = 2
    """Actor and temperature updates on every `actor_every`-th critic update (release: 2)."""
    lr: float = 3e-4
    """Initial learning rate of actor, critic and temperature (release: 3e-4)."""
    lr_min: float = 1.5e-4
    """Final lr of the cosine schedule over the planned run (release: 1.5e-4)."""
    adam_b1: float = 0.9
    adam_b2: float = 0.999
    adam_eps: float = 1e-8
    residual_mean_lr_scale: float = 1.0
    """The residual actor head's mean gains and biases move at this x the actor's lr (the release's
    `residual_mean_learning_rate_multiplier`: 1 by default and in the G1 recipe, 0.1 in the Sharpa recipe,
    `flashsac_config`); the log-std half and the trunk keep the full lr. No effect on the "upstream" head."""
    init_alpha: float = 0.01
    """Initial entropy temperature; alpha itself is optimized (release: 0.01)."""
    target_sigma: float = 0.1
    """Per-dimension std whose Gaussian entropy is the target (release: 0.1 Sharpa, 0.07 G1)."""
    action_scale: float = 1.0
    """The env receives `action_scale x tanh(u)`; it enters the target entropy as dim(A) ln(scale)
    (release G1: 10; the Sharpa env scales residuals itself, so 1)."""
    noise_max_hold: int = 16
    """Longest hold of one exploration noise draw (steps; release: 16)."""
    noise_zeta: float = 2.0
    """Exponent of the truncated zeta distribution of the hold length (release: 2)."""
    reward_max_divisor: float = 5.0
    """Reward scale = max(std of the discounted return, lifetime max |return| / this) (release: 5)."""
    precision: Precision = "auto"
    """fp16: fp16 matmuls on fp32 weights with a dynamic loss scale; fp32: plain; auto: fp16 on GPUs,
    fp32 elsewhere (CPUs have no fast fp16 matmul)."""
    loss_scale_init: float = 65536.0
    """Initial dynamic loss scale under fp16 (release: 65,536)."""
    loss_scale_period: int = 2000
    """Good steps after which the loss scale doubles (release: 2,000); it halves on a non-finite step."""
    replay_obs_dtype: ReplayObsDtype = "float32"
    """Storage of the replay buffer's observations (`obs`, `next_obs`); sampling returns float32.
    float16 halves the buffer (nearly all of it is observations: `buffer_bytes` gives 37 GiB per run
    for the 4.19M-transition Sharpa recipe, tests/residual/test_replay_memory_check.py) at fp16 rounding (relative 2^-11; |x| > 65,504 overflows);
    auto: float16 on GPUs, float32 elsewhere (memory is not what limits a CPU run). Default float32:
    the Sharpa recipe's; the release stores G1 observations in fp16 (facts, "FlashSAC": replay)."""
    reset_pool: bool = False
    """As `PPOConfig.reset_pool`: auto-resets of an iteration come from one batch of fresh resets."""
    network: FlashSACNetworkConfig = dataclasses.field(default_factory=FlashSACNetworkConfig)
    """Actor and critic networks."""


def flashsac_network_config() -> FlashSACNetworkConfig:
    return FlashSACNetworkConfig()


SHARPA_MAX_STD = 0.15
"""The Sharpa recipe's largest policy std (the release's `log_std_max: -1.897` = ln 0.15, `sharpa_flash_sac.yaml`)."""


def flashsac_config() -> FlashSACConfig:
    """The release's Sharpa recipe (module docstring; `configs/experiment/sharpa_flash_sac.yaml`): the log-std
    bounded to [-10, ln 0.15] (std at most 0.15, 1.5 x the target sigma) and the residual mean head at 0.1 x lr.

    Without the bound the std leaves 0.1 for ~0.8 within the first few hundred updates whatever alpha
    (second GPU run, box_lift: 0.117 at 88 critic updates, 0.81 at 408, alpha 0.0099 -> 0.0092); the toy at
    the GPU's ratios (`benchmarks/flashsac_std.py --preset gpu-ratio`, 2-core CPU): 0.46 / 0.62 at 408
    updates with [-10, 2] and the mean at lr, 0.136 / 0.135 with this recipe (docs/results.md "The std jump")."""
    return FlashSACConfig(
        residual_mean_lr_scale=0.1,
        network=dataclasses.replace(flashsac_network_config(), log_std_max=math.log(SHARPA_MAX_STD)),
    )


def g1_flashsac_config() -> FlashSACConfig:
    """The release's G1 recipe (facts, "FlashSAC": G1 recipe and replay rows; `g1_recon_body_flash_sac.yaml`):
    2,048 envs, 4 updates per collection, action scale 10 (the env receives a = 10 tanh(u)), initial std 0.05
    and target sigma 0.07 before the scale (0.5 and 0.7 in action units), log-std in [-12.3, -0.30] (the
    release's G1 actor: its [-10, 2] on the scaled std, less ln 10), n-step 7, 10M transitions with fp16 observations (auto: fp16 on
    GPUs)."""
    return FlashSACConfig(
        num_envs=2048,
        updates_per_collection=4,
        n_step=7,
        target_sigma=0.07,
        action_scale=10.0,
        buffer_capacity=10_000_000,
        replay_obs_dtype="auto",
        network=FlashSACNetworkConfig(init_std=0.05, log_std_min=-12.3, log_std_max=-0.30),
    )


def validate_flashsac_config(config: FlashSACConfig, num_devices: int = 1) -> None:
    """Raises ValueError naming the field when `config` cannot run."""
    for field in (
        "num_envs", "num_steps", "num_iterations", "updates_per_collection", "batch_size", "buffer_capacity",
        "n_step", "actor_every", "noise_max_hold", "loss_scale_period",
    ):
        value = getattr(config, field)
        if not isinstance(value, int) or value <= 0:
            raise ValueError(f"FlashSACConfig.{field} is {value!r}; expected a positive int")
    if config.num_envs % num_devices:
        raise ValueError(f"FlashSACConfig.num_envs ({config.num_envs}) must be a multiple of the number of devices ({num_devices})")
    per_env = config.buffer_capacity // config.num_envs
    if per_env < config.n_step + 1:
        raise ValueError(
            f"FlashSACConfig.buffer_capacity ({config.buffer_capacity}) keeps {per_env} steps per env for "
            f"{config.num_envs} envs; expected at least n_step + 1 = {config.n_step + 1}"
        )
    if config.learning_starts < 0:
        raise ValueError(f"FlashSACConfig.learning_starts is {config.learning_starts}; expected >= 0")
    if not 0.0 < config.gamma <= 1.0:
        raise ValueError(f"FlashSACConfig.gamma is {config.gamma}; expected a value in (0, 1]")
    if not 0.0 < config.tau <= 1.0:
        raise ValueError(f"FlashSACConfig.tau is {config.tau}; expected a value in (0, 1]")
    if not 0.0 < config.lr_min <= config.lr:
        raise ValueError(f"FlashSACConfig.lr_min ({config.lr_min}) and lr ({config.lr}) need 0 < lr_min <= lr")
    for field in ("init_alpha", "target_sigma", "action_scale", "reward_max_divisor", "loss_scale_init", "residual_mean_lr_scale"):
        if not getattr(config, field) > 0.0:
            raise ValueError(f"FlashSACConfig.{field} is {getattr(config, field)}; expected > 0")
    if config.replay_obs_dtype not in REPLAY_OBS_DTYPES:
        raise ValueError(
            f"FlashSACConfig.replay_obs_dtype is {config.replay_obs_dtype!r}; expected one of {REPLAY_OBS_DTYPES}"
        )
    if config.precision not in PRECISIONS:
        raise ValueError(f"FlashSACConfig.precision is {config.precision!r}; expected one of {PRECISIONS}")
    net = config.network
    for field in ("actor_width", "critic_width", "num_blocks", "expansion", "num_atoms"):
        value = getattr(net, field)
        if not isinstance(value, int) or value <= 0:
            raise ValueError(f"FlashSACNetworkConfig.{field} is {value!r}; expected a positive int")
    if net.num_atoms < 2 or not net.v_min < net.v_max:
        raise ValueError(
            f"FlashSACNetworkConfig: atoms {net.num_atoms} on [{net.v_min}, {net.v_max}]; expected >= 2 atoms and v_min < v_max"
        )
    if not 0.0 < net.bn_rate <= 1.0 or not net.init_std > 0.0:
        raise ValueError(f"FlashSACNetworkConfig: bn_rate {net.bn_rate} must be in (0, 1] and init_std {net.init_std} > 0")
    if net.actor_head not in ACTOR_HEADS:
        raise ValueError(f"FlashSACNetworkConfig.actor_head is {net.actor_head!r}; expected one of {ACTOR_HEADS}")
    if not net.log_std_min < math.log(net.init_std) < net.log_std_max:
        raise ValueError(
            f"FlashSACNetworkConfig: log(init_std) = {math.log(net.init_std):.3g} must lie inside "
            f"(log_std_min, log_std_max) = ({net.log_std_min}, {net.log_std_max})"
        )


def flashsac_config_to_dict(config: FlashSACConfig) -> dict[str, Any]:
    """JSON-ready dict."""
    return dataclasses.asdict(config)


def flashsac_config_from_dict(data: dict[str, Any], source: str = "config") -> FlashSACConfig:
    """Inverse of `flashsac_config_to_dict`; `source` names the file in errors."""
    fields = {f.name for f in dataclasses.fields(FlashSACConfig)}
    unknown = set(data) - fields
    if unknown:
        raise ValueError(f"{source}: unknown FlashSACConfig fields {sorted(unknown)}; expected a subset of {sorted(fields)}")
    net = dict(data.get("network", {}))
    net_fields = {f.name for f in dataclasses.fields(FlashSACNetworkConfig)}
    unknown = set(net) - net_fields
    if unknown:
        raise ValueError(f"{source}: unknown FlashSACNetworkConfig fields {sorted(unknown)}")
    values = {k: v for k, v in data.items() if k != "network"}
    return FlashSACConfig(**values, network=FlashSACNetworkConfig(**net))
