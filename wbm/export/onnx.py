"""ONNX export of a trained policy: the deterministic mean action as one small graph.

The graph is built with `onnx.helper` straight from the checkpoint's numpy
tensors (no torch, no tracing), opset 17, IR version 8 (readable by any
onnxruntime >= 1.12):

    obs     float32 [batch, D]        the policy observation group, un-normalized
      Sub   normalizer/policy/mean                        (when normalize_obs)
      Div   Sqrt(normalizer/policy/var + VAR_EPS)         (when normalize_obs)
      Clip  [-obs_clip, obs_clip]                         (when normalize_obs and obs_clip > 0)
      MatMul actor/i/w, Add actor/i/b, activation         (every hidden layer)
      MatMul actor/L/w, Add actor/L/b                     (linear head)
    action  float32 [batch, A]        the raw Gaussian mean

This is `wbm.rl.checkpoint.mean_action` (the JAX code multiplies by `rsqrt`
instead of dividing by `sqrt`: equal up to float32 rounding).

A FlashSAC checkpoint (`"algo": "flashsac"`) exports its deterministic actor,
`action_scale x tanh(mean)`, with every eval-mode BatchNorm folded into the
matrix it precedes or follows (no separate normalizer: the input BatchNorm's
statistics are the normalization):

    obs     float32 [batch, D]
      MatMul embed', Add c               input BatchNorm folded into the embedding
      per block: MatMul up', Add b', Relu, MatMul down', Add d', Relu, Add (residual)
                                         the BatchNorm after each matrix folded into it
      RMSNorm: x / Sqrt(ReduceMean(x^2) + eps) x scale
      MatMul head[:, :A], Add head_b[:A], Tanh, Mul action_scale
    action  float32 [batch, A] The output is the
policy's *raw* action: scaling it (a tracker's `action_scale` around its
reference, a residual's per-part scales) is the deployment's job, and the
model's metadata says how (see `metadata_props`).

`onnx` and `onnxruntime` are optional (`pip install wbm[export]`): they are
imported inside the functions, never at module import.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from collections.abc import Mapping
from typing import Any

import numpy as np

import wbm
from wbm.errors import WbmError
from wbm.fileio import atomic_write_bytes
from wbm.rl.checkpoint import (
    CONFIG_FILE,
    CheckpointError,
    POLICY_FILE,
    header_algo,
    load_checkpoint,
    load_policy,
    read_header,
    read_policy_tensors,
    resolve_checkpoint,
)
from wbm.rl.config import config_from_dict
from wbm.rl.flashsac_networks import BN_EPS, RMS_EPS, head_matrix
from wbm.rl.networks import ACTIVATIONS
from wbm.rl.normalizer import VAR_EPS

FORMAT = "wbm.export.onnx"
VERSION = 1
OPSET = 17
IR_VERSION = 8  # the IR of opset 17 (onnx 1.12); newer onnx would stamp an IR that older runtimes refuse
ONNX_FILE = "policy.onnx"
INPUT = "obs"
OUTPUT = "action"

# How each tracker / residual checkpoint's raw action becomes a command (for metadata_props).
_TRACKER_ACTION = (
    "joint_pos_target = ref_joint_pos[t+1] + action_scale * action, for the 29 body joints in joint_names order; "
    "ref_joint_pos[t+1] = default_joint_pos + the first 29 entries of the obs block 'ref_joint_pos'"
)
_RESIDUAL_ACTION = "command = reference + scale * action, per part of metadata['action_layout'] (see wbm.residual)"


class ExportError(WbmError, RuntimeError):
    """The export cannot run (onnx missing) or its result disagrees with the JAX policy."""


def _require_onnx():
    try:
        import onnx
    except ImportError:
        raise ExportError("ONNX export needs the `onnx` package: pip install 'wbm[export]'") from None
    return onnx


def resolve_source(path: str | os.PathLike) -> pathlib.Path:
    """The checkpoint folder behind `path` (`wbm.rl.checkpoint.resolve_checkpoint`), which must exist.

    `path` is a checkpoint folder (`iter_*` or a shipped folder such as
    data/checkpoints/tracker, with a config.json), a folder of iter_* checkpoints
    (its newest), or a run folder with such a `checkpoints/` folder (its newest).
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: not found")
    return resolve_checkpoint(path)


def _tensor(tensors: Mapping[str, np.ndarray], name: str, shape: tuple[int, ...], source: str) -> np.ndarray:
    if name not in tensors:
        raise CheckpointError(f"{source}: tensor {name!r} is missing (expected float32{list(shape)})")
    value = tensors[name]
    if value.shape != shape or value.dtype != np.float32:
        raise CheckpointError(f"{source}: tensor {name!r} is {value.dtype}{list(value.shape)}; expected float32{list(shape)}")
    return value


def read_policy(checkpoint: str | os.PathLike) -> dict[str, Any]:
    """What the graph needs from a checkpoint folder, read and checked tensor by tensor.

    Returns a dict: `path`, `header` (config.json), `config` (PPOConfig), `obs_size`,
    `action_size`, `layers` (list of `(w (in, out), b (out,))`, the actor), `mean` and
    `var` (`(D,)`, None without obs normalization). Only the actor and the policy
    normalizer are read: a checkpoint whose critic tensors are gone still exports.
    """
    path = pathlib.Path(checkpoint)
    header = read_header(path)
    source = str(path / CONFIG_FILE)
    if header_algo(header, source) == "flashsac":
        return _read_flashsac_policy(path, header)
    config = config_from_dict(header["ppo_config"], source=source)
    obs_sizes = header["obs_sizes"]
    if "policy" not in obs_sizes:
        raise CheckpointError(f"{source}: obs_sizes has no 'policy' group (has {sorted(obs_sizes)})")
    obs_size, action_size = int(obs_sizes["policy"]), int(header["action_size"])

    tensors = read_policy_tensors(path, header)  # float16 weights widened
    source = str(path / POLICY_FILE)

    sizes = (obs_size, *config.network.actor_hidden, action_size)
    layers = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        w = _tensor(tensors, f"params/actor/{i}/w", (fan_in, fan_out), source)
        b = _tensor(tensors, f"params/actor/{i}/b", (fan_out,), source)
        layers.append((w, b))
    extra = f"params/actor/{len(layers)}/w"
    if extra in tensors:
        raise CheckpointError(
            f"{source}: tensor {extra!r} exists but {CONFIG_FILE} describes {len(layers)} actor layers "
            f"(actor_hidden={list(config.network.actor_hidden)})"
        )
    mean = var = None
    if config.normalize_obs:
        mean = _tensor(tensors, "normalizer/policy/mean", (obs_size,), source)
        var = _tensor(tensors, "normalizer/policy/var", (obs_size,), source)
    return {
        "algo": "ppo",
        "path": path,
        "header": header,
        "config": config,
        "obs_size": obs_size,
        "action_size": action_size,
        "layers": layers,
        "mean": mean,
        "var": var,
    }


def _read_flashsac_policy(path: pathlib.Path, header: Mapping[str, Any]) -> dict[str, Any]:
    """A FlashSAC actor with its eval-mode BatchNorms folded (module docstring), as float32 numpy.

    Returns `read_policy`'s dict with `embed (D, H)`, `embed_bias (H,)`, `blocks` (list of
    `(up (H, eH), up_bias (eH,), down (eH, H), down_bias (H,))`), `out_scale (H,)`, `head (H, A)` (the mean
    half of `dir x gain`), `head_bias (A,)`,
    and `mean`, `var` `(D,)` the input BatchNorm's statistics.
    """
    ckpt = load_checkpoint(path)  # checks every tensor's name, shape and dtype
    config, A = ckpt.config, ckpt.action_size
    actor = jax_free(ckpt.params.actor)
    stats = jax_free(ckpt.normalizer.actor)
    t = actor.trunk

    def fold(scale, bias, st):
        if not config.network.batch_norm:  # the layers are the identity (FlashSACNetworkConfig.batch_norm)
            return np.ones_like(scale), np.zeros_like(bias)
        k = scale / np.sqrt(st["var"] + BN_EPS)
        return k, bias - st["mean"] * k

    k_in, c_in = fold(t.in_scale, t.in_bias, stats.inputs)
    embed = k_in[:, None] * t.embed
    embed_bias = c_in @ t.embed
    blocks = []
    for block, st in zip(t.blocks, stats.blocks):
        k_up, c_up = fold(block["up_scale"], block["up_bias"], st["up"])
        k_down, c_down = fold(block["down_scale"], block["down_bias"], st["down"])
        blocks.append((block["up"] * k_up[None, :], c_up, block["down"] * k_down[None, :], c_down))
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    return {
        "algo": "flashsac",
        "path": path,
        "header": header,
        "config": config,
        "obs_size": ckpt.obs_sizes["policy"],
        "action_size": A,
        "embed": f32(embed),
        "embed_bias": f32(embed_bias),
        "blocks": [tuple(f32(x) for x in b) for b in blocks],
        "out_scale": f32(t.out_scale),
        "head": f32(np.asarray(head_matrix(actor.head))[:, :A]),
        "head_bias": f32(actor.head["b"][:A]),
        "mean": f32(stats.inputs["mean"]),
        "var": f32(stats.inputs["var"]),
    }


def jax_free(tree: Any) -> Any:
    """The pytree with float64 numpy leaves (folding in double precision, stored as float32)."""
    import jax

    return jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), tree)


class _Graph:
    """Nodes and initializers of one graph, with unique names."""

    def __init__(self, onnx):
        self.onnx = onnx
        self.nodes = []
        self.initializers = []

    def const(self, name: str, value) -> str:
        array = np.asarray(value, np.float32)
        self.initializers.append(self.onnx.numpy_helper.from_array(array, name))
        return name

    def op(self, op_type: str, inputs: list[str], name: str, **attrs) -> str:
        self.nodes.append(self.onnx.helper.make_node(op_type, inputs, [name], name=name, **attrs))
        return name


def _activation(g: _Graph, x: str, name: str, prefix: str) -> str:
    """`name` (see `wbm.rl.networks.ACTIVATIONS`) of `x`, in opset-17 ops."""
    if name == "elu":
        return g.op("Elu", [x], f"{prefix}/elu", alpha=1.0)
    if name == "relu":
        return g.op("Relu", [x], f"{prefix}/relu")
    if name == "tanh":
        return g.op("Tanh", [x], f"{prefix}/tanh")
    if name == "silu":  # x * sigmoid(x)
        return g.op("Mul", [x, g.op("Sigmoid", [x], f"{prefix}/sigmoid")], f"{prefix}/silu")
    if name == "gelu":  # jax.nn.gelu's default tanh form; the Gelu op only exists from opset 20
        x3 = g.op("Mul", [g.op("Mul", [x, x], f"{prefix}/x2"), x], f"{prefix}/x3")
        inner = g.op("Add", [x, g.op("Mul", [x3, g.const(f"{prefix}/c0", 0.044715)], f"{prefix}/cx3")], f"{prefix}/inner")
        t = g.op("Tanh", [g.op("Mul", [inner, g.const(f"{prefix}/c1", np.sqrt(2.0 / np.pi))], f"{prefix}/arg")], f"{prefix}/tanh")
        one_plus_t = g.op("Add", [t, g.const(f"{prefix}/one", 1.0)], f"{prefix}/1pt")
        cdf = g.op("Mul", [one_plus_t, g.const(f"{prefix}/half", 0.5)], f"{prefix}/cdf")
        return g.op("Mul", [x, cdf], f"{prefix}/gelu")

    raise ExportError(
        f"activation {name!r} has no ONNX form here (wbm.rl.networks supports {sorted(ACTIVATIONS)}; "
        "add it to wbm.export.onnx._activation)"
    )


def _metadata_props(policy: Mapping[str, Any], source: str) -> dict[str, str]:
    """String key/values a deployment reads (`onnxruntime` `get_modelmeta().custom_metadata_map`)."""
    config, header = policy["config"], policy["header"]
    metadata = dict(header.get("metadata", {}))
    if policy["algo"] == "flashsac":
        props = {
            "format": FORMAT,
            "version": str(VERSION),
            "wbm_version": wbm.__version__,
            "algo": "flashsac",
            "checkpoint": source,
            "iteration": str(header["iteration"]),
            "env_steps": str(header["env_steps"]),
            "obs_size": str(policy["obs_size"]),
            "action_size": str(policy["action_size"]),
            "tanh_scale": repr(float(config.action_scale)),  # "action_scale" is the tracker's joint scales
            "network": json.dumps(dataclasses.asdict(config.network)),
            "input": f"{INPUT}: float32 [batch, {policy['obs_size']}], the un-normalized 'policy' observation group",
            "output": f"{OUTPUT}: float32 [batch, {policy['action_size']}], the deterministic action tanh_scale x tanh(mean)",
            "metadata": json.dumps(metadata, sort_keys=True),
        }
        _action_props(props, metadata)
        return props
    props = {
        "format": FORMAT,
        "version": str(VERSION),
        "wbm_version": wbm.__version__,
        "checkpoint": source,
        "iteration": str(header["iteration"]),
        "env_steps": str(header["env_steps"]),
        "obs_size": str(policy["obs_size"]),
        "action_size": str(policy["action_size"]),
        "activation": config.network.activation,
        "actor_hidden": json.dumps(list(config.network.actor_hidden)),
        "normalize_obs": json.dumps(bool(config.normalize_obs)),
        "obs_clip": repr(float(config.obs_clip)) if config.normalize_obs else "0.0",
        "obs_var_eps": repr(VAR_EPS),
        "input": f"{INPUT}: float32 [batch, {policy['obs_size']}], the un-normalized 'policy' observation group",
        "output": f"{OUTPUT}: float32 [batch, {policy['action_size']}], the raw deterministic action (Gaussian mean)",
        "metadata": json.dumps(metadata, sort_keys=True),
    }
    _action_props(props, metadata)
    return props


def _action_props(props: dict[str, str], metadata: Mapping[str, Any]) -> None:
    """How a tracker's or a residual policy's action becomes a command."""
    tracker = metadata.get("tracker")
    if isinstance(tracker, Mapping):
        for key in ("joint_names", "default_joint_pos", "action_scale", "future_steps", "ctrl_dt"):
            if key in tracker:
                props[key] = json.dumps(tracker[key])
        props["action_meaning"] = _TRACKER_ACTION
    elif "action_layout" in metadata:
        props["action_layout"] = json.dumps(metadata["action_layout"])
        props["action_meaning"] = _RESIDUAL_ACTION


def _flashsac_graph(g: _Graph, policy: Mapping[str, Any]) -> None:
    """The folded FlashSAC actor (module docstring), `INPUT -> OUTPUT`."""
    h = g.op("MatMul", [INPUT, g.const("actor/embed", policy["embed"])], "actor/embed/matmul")
    h = g.op("Add", [h, g.const("actor/embed_bias", policy["embed_bias"])], "actor/embed/out")
    for i, (up, up_bias, down, down_bias) in enumerate(policy["blocks"]):
        z = g.op("MatMul", [h, g.const(f"actor/block{i}/up", up)], f"actor/block{i}/up/matmul")
        z = g.op("Add", [z, g.const(f"actor/block{i}/up_bias", up_bias)], f"actor/block{i}/bn")
        z = g.op("Relu", [z], f"actor/block{i}/relu")
        z = g.op("MatMul", [z, g.const(f"actor/block{i}/down", down)], f"actor/block{i}/down/matmul")
        z = g.op("Add", [z, g.const(f"actor/block{i}/down_bias", down_bias)], f"actor/block{i}/down_bn")
        z = g.op("Relu", [z], f"actor/block{i}/down_relu")
        h = g.op("Add", [h, z], f"actor/block{i}/out")
    sq = g.op("Mul", [h, h], "actor/rms/sq")
    ms = g.op("ReduceMean", [sq], "actor/rms/mean", axes=[-1], keepdims=1)
    rms = g.op("Sqrt", [g.op("Add", [ms, g.const("actor/rms/eps", RMS_EPS)], "actor/rms/plus_eps")], "actor/rms/rms")
    h = g.op("Mul", [g.op("Div", [h, rms], "actor/rms/unit"), g.const("actor/rms/scale", policy["out_scale"])], "actor/rms/out")
    m = g.op("MatMul", [h, g.const("actor/head", policy["head"])], "actor/head/matmul")
    m = g.op("Add", [m, g.const("actor/head_bias", policy["head_bias"])], "actor/mean")
    t = g.op("Tanh", [m], "actor/tanh")
    g.op("Mul", [t, g.const("actor/action_scale", policy["config"].action_scale)], OUTPUT)


def build_model(checkpoint: str | os.PathLike):
    """The `onnx.ModelProto` of the checkpoint folder `checkpoint` (checked with `onnx.checker`)."""
    onnx = _require_onnx()
    helper = onnx.helper
    policy = read_policy(checkpoint)
    config = policy["config"]
    g = _Graph(onnx)

    x = INPUT
    if policy["algo"] == "flashsac":
        _flashsac_graph(g, policy)
    elif config.normalize_obs:
        x = g.op("Sub", [x, g.const("normalizer/policy/mean", policy["mean"])], "normalizer/centered")
        var = g.const("normalizer/policy/var", policy["var"])
        var_eps = g.op("Add", [var, g.const("normalizer/var_eps", VAR_EPS)], "normalizer/var_plus_eps")
        std = g.op("Sqrt", [var_eps], "normalizer/std")
        x = g.op("Div", [x, std], "normalizer/scaled")
        if config.obs_clip > 0.0:
            lo, hi = g.const("normalizer/clip_min", -config.obs_clip), g.const("normalizer/clip_max", config.obs_clip)
            x = g.op("Clip", [x, lo, hi], "normalizer/clipped")
    last = len(policy.get("layers", ())) - 1
    for i, (w, b) in enumerate(policy.get("layers", ())):
        y = g.op("MatMul", [x, g.const(f"actor/{i}/w", w)], f"actor/{i}/matmul")
        x = g.op("Add", [y, g.const(f"actor/{i}/b", b)], OUTPUT if i == last else f"actor/{i}/linear")
        if i < last:
            x = _activation(g, x, config.network.activation, f"actor/{i}")

    graph = helper.make_graph(
        g.nodes,
        "wbm_policy",
        [helper.make_tensor_value_info(INPUT, onnx.TensorProto.FLOAT, ["batch", policy["obs_size"]])],
        [helper.make_tensor_value_info(OUTPUT, onnx.TensorProto.FLOAT, ["batch", policy["action_size"]])],
        initializer=g.initializers,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="wbm",
        producer_version=wbm.__version__,
        doc_string=f"wbm policy from {policy['path']}: obs [batch, {policy['obs_size']}] -> mean action [batch, {policy['action_size']}]",
    )
    model.ir_version = IR_VERSION
    helper.set_model_props(model, _metadata_props(policy, str(policy["path"])))
    onnx.checker.check_model(model, full_check=True)
    return model


def export_onnx(checkpoint: str | os.PathLike, out: str | os.PathLike | None = None) -> pathlib.Path:
    """Writes the ONNX policy of `checkpoint` (see `resolve_source`) to `out`, atomically.

    `out` defaults to `<checkpoint folder>/policy.onnx`. Returns the path written.
    """
    path = resolve_source(checkpoint)
    model = build_model(path)
    out = path / ONNX_FILE if out is None else pathlib.Path(out)
    atomic_write_bytes(out, model.SerializeToString())
    return out


def onnx_session(onnx_path: str | os.PathLike, threads: int = 1):
    """An onnxruntime CPU session of `onnx_path` (`threads` intra-op threads)."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise ExportError("running an ONNX policy needs `onnxruntime`: pip install 'wbm[export]'") from None
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(onnx_path), sess_options=options, providers=["CPUExecutionProvider"])


def check_observations(checkpoint: str | os.PathLike, count: int = 64, seed: int = 0) -> np.ndarray:
    """`(count, D)` float32 test observations around the checkpoint's normalizer statistics.

    Rows are mean + std * N(0, 1) * s with s cycling through 0.5, 2 and 1.5 x obs_clip
    (4 without a clip), so that some entries land beyond the clip.
    """
    policy = read_policy(checkpoint)
    config = policy["config"]
    d = policy["obs_size"]
    clip = getattr(config, "obs_clip", 0.0) if getattr(config, "normalize_obs", False) else 0.0
    wide = 1.5 * clip if clip > 0.0 else 4.0
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((count, d)) * np.resize([0.5, 2.0, wide], count)[:, None]
    if policy["mean"] is None:
        return z.astype(np.float32)
    std = np.sqrt(policy["var"].astype(np.float64) + VAR_EPS)
    return (policy["mean"] + std * z).astype(np.float32)


def compare_with_jax(onnx_path: str | os.PathLike, checkpoint: str | os.PathLike, obs: np.ndarray) -> float:
    """Max |ONNX action - JAX mean action| over `obs (N, D)` (the JAX side is `wbm.rl.checkpoint.load_policy`)."""
    obs = np.asarray(obs, np.float32)
    expected = np.asarray(load_policy(checkpoint)(obs))
    (got,) = onnx_session(onnx_path).run([OUTPUT], {INPUT: obs})
    if got.shape != expected.shape:
        raise ExportError(f"{onnx_path}: action has shape {got.shape}; the JAX policy gives {expected.shape}")
    return float(np.max(np.abs(got - expected))) if got.size else 0.0
