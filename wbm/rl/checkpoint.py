"""Checkpoints: safetensors for arrays, `config.json` for config and metadata; no pickles.

A checkpoint is a directory, written atomically (a hidden temp directory in
the same parent, then `os.replace`):

    <root>/iter_00000100/
        config.json               format, version, algo ("ppo" or "flashsac") and its
                                  config (`ppo_config` / `flashsac_config`), obs/action sizes,
                                  iteration, env steps, lr, normalizer (for
                                  reading; the tensors are authoritative), metadata
        policy.safetensors        params/... and normalizer/...: what inference needs (for
                                  FlashSAC the actor and its BatchNorm statistics only)
        train_state.safetensors   the whole TrainState (optimizer, envs, key,
                                  counters, lr, curriculum): what exact resume needs;
                                  with `include_env_state=False` everything but the
                                  envs (`config.json` says `"env_state": false`), and
                                  a resume starts them from fresh resets. A FlashSAC
                                  state's replay buffer is left out unless
                                  `include_replay` (`"replay": false`): a resumed run
                                  refills it through the warm-up; a kept state may leave out
                                  the tensors its policy file holds bit for bit
                                  (`omit_policy_tensors_from_state`; config.json names them)

A policy copy (`write_policy_copy`: what is shipped in data/checkpoints) has
config.json and policy.safetensors only; with `"policy_weights": "float16"` in
its header the `params/...` tensors are stored as float16 (half the file) and
widened to float32 on load, the `normalizer/...` statistics staying float32.

A resume onto an env whose curriculum has another layout (the tracker's library grew: its per-clip
sampling tables are longer) reads everything but `curriculum/...` and `envs/...` and takes the curriculum
from the caller (`wbm.rl.loop.train_loop(resume_curriculum=...)`; the tracker's is
`wbm.tracker.train`'s, which matches clips by the `sampling_layout` in the metadata).

Tensor names are the pytree paths joined by "/" (`params/actor/0/w`,
`normalizer/policy/mean`, `opt_state/1/0/mu/actor/0/w`, `envs/state/info/...`).
Loading fills a template pytree (from `jax.eval_shape`) and checks every
name, shape and dtype.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
import re
import shutil
import uuid
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from wbm.errors import WbmError
from wbm.fileio import atomic_path, atomic_write_text, describe_format
from wbm.rl.config import PPOConfig, config_from_dict, config_to_dict
from wbm.rl.env import Obs, obs_groups
from wbm.rl.flashsac_config import FlashSACConfig, flashsac_config_from_dict, flashsac_config_to_dict
from wbm.rl.flashsac_networks import init_sac
from wbm.rl.networks import ActorCriticParams, actor_mean, init_actor_critic
from wbm.rl.normalizer import RunningStats, init_running_stats, normalize

FORMAT = "wbm.rl.checkpoint"
VERSION = 1
CONFIG_FILE = "config.json"
POLICY_FILE = "policy.safetensors"
# Header flag of a PPO policy copy that holds the actor alone (`write_policy_copy`): no value function to load.
ACTOR_ONLY_KEY = "actor_only"
STATE_FILE = "train_state.safetensors"
# config.json's "files" entry naming the train-state tensors that live in the policy file only
# (`omit_policy_tensors_from_state`): a resume reads them from there.
STATE_IN_POLICY_KEY = "state_in_policy"
RUN_CHECKPOINTS = "checkpoints"  # a training run folder keeps its iter_* checkpoints here
_DIR_RE = re.compile(r"^iter_(\d+)$")
POLICY_WEIGHTS = ("float32", "float16")  # how a policy file may store its params/... tensors


class CheckpointError(WbmError, ValueError):
    """A checkpoint is missing, malformed, or does not match what loads it."""


def checkpoint_name(iteration: int) -> str:
    return f"iter_{iteration:08d}"


def tree_path_name(path) -> str:
    """A pytree key path as `a/b/0` (attribute names, dict keys, sequence indices)."""
    parts = []
    for entry in path:
        for attr in ("name", "key", "idx"):
            if hasattr(entry, attr):
                parts.append(str(getattr(entry, attr)))
                break
        else:
            raise CheckpointError(f"unsupported pytree path entry {entry!r}")
    return "/".join(parts)


def flatten_tree(tree: Any, prefix: str) -> dict[str, np.ndarray]:
    """`{prefix/path: host array}` for every leaf (typed PRNG keys are stored as their raw data)."""
    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if jax.dtypes.issubdtype(getattr(leaf, "dtype", None), jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        name = "/".join(p for p in (prefix, tree_path_name(path)) if p)
        out[name] = np.asarray(leaf, order="C")  # (ascontiguousarray would turn 0-d into 1-d)
    return out


def unflatten_tree(
    template: Any,
    tensors: Mapping[str, np.ndarray],
    prefix: str,
    source: str,
    defaults: Mapping[str, float] | None = None,
) -> Any:
    """Fills `template` (arrays or ShapeDtypeStructs) with `tensors[prefix/path]`, checking shapes and dtypes.

    `defaults`: `{name: value}` for tensors that checkpoints written before they existed lack (the value is
    broadcast to the template leaf's shape and dtype); any other missing tensor is an error.
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    filled = []
    for path, leaf in leaves:
        name = "/".join(p for p in (prefix, tree_path_name(path)) if p)
        if name not in tensors and defaults is not None and name in defaults:
            filled.append(np.full(tuple(leaf.shape), defaults[name], dtype=np.dtype(leaf.dtype)))
            continue
        if name not in tensors:
            raise CheckpointError(f"{source}: tensor {name!r} is missing (the checkpoint was written by a different setup)")
        value = tensors[name]
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            raw_shape = jax.eval_shape(jax.random.key_data, leaf).shape
            if value.shape != raw_shape:
                raise CheckpointError(f"{source}: tensor {name!r} has shape {value.shape}; expected key data {raw_shape}")
            filled.append(jax.random.wrap_key_data(value, impl=jax.random.key_impl(leaf)))
            continue
        if value.shape != tuple(leaf.shape) or value.dtype != np.dtype(leaf.dtype):
            raise CheckpointError(
                f"{source}: tensor {name!r} is {value.dtype}{list(value.shape)}; expected "
                f"{np.dtype(leaf.dtype)}{list(leaf.shape)}"
            )
        filled.append(value)
    return jax.tree_util.tree_unflatten(treedef, filled)


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """The policy part of a checkpoint (what `load_checkpoint` returns).

    Attributes:
      path: the checkpoint directory.
      config: the learner config it was trained with (PPOConfig or FlashSACConfig).
      obs_sizes: `{"policy": D}` and optional `"critic": Dc`.
      action_size: A.
      iteration: iterations completed; env_steps: env steps completed.
      params: actor-critic parameters (numpy leaves; FlashSAC: `SACParams`).
      normalizer: running stats per obs group (numpy leaves; FlashSAC: the BatchNorm `SACStats`).
      metadata: the JSON metadata the trainer stored (task, joint names, ...).
    """

    path: pathlib.Path
    config: PPOConfig | FlashSACConfig
    obs_sizes: dict[str, int]
    action_size: int
    iteration: int
    env_steps: int
    params: ActorCriticParams
    normalizer: dict[str, RunningStats]
    metadata: dict[str, Any]


CONFIG_KEYS = {"ppo": "ppo_config", "flashsac": "flashsac_config"}


def header_algo(header: Mapping[str, Any], source: str = CONFIG_FILE) -> str:
    """The learner of a checkpoint header ("ppo" when the field predates FlashSAC)."""
    algo = header.get("algo", "ppo")
    if algo not in CONFIG_KEYS:
        raise CheckpointError(f"{source}: algo is {algo!r}; expected one of {sorted(CONFIG_KEYS)}")
    return algo


def learner_config_to_dict(config: Any) -> dict[str, Any]:
    if isinstance(config, FlashSACConfig):
        return flashsac_config_to_dict(config)
    return config_to_dict(config)


def header_config(header: Mapping[str, Any], source: str = CONFIG_FILE) -> PPOConfig | FlashSACConfig:
    """The learner config stored in a checkpoint header."""
    algo = header_algo(header, source)
    data = header[CONFIG_KEYS[algo]]
    return flashsac_config_from_dict(data, source) if algo == "flashsac" else config_from_dict(data, source)


def _params_template(config: Any, obs_sizes: Mapping[str, int], action_size: int) -> Any:
    if isinstance(config, FlashSACConfig):
        d = obs_sizes["policy"]
        params = jax.eval_shape(
            lambda: init_sac(jax.random.PRNGKey(0), config.network, d, obs_sizes.get("critic", d), action_size)[0]
        )
        return dataclasses.replace(params, critic=None)  # a policy file holds the actor only
    return jax.eval_shape(lambda: init_actor_critic(jax.random.PRNGKey(0), config.network, obs_sizes, action_size))


def _normalizer_template(obs_sizes: Mapping[str, int], config: Any = None, action_size: int = 0) -> Any:
    if isinstance(config, FlashSACConfig):  # BatchNorm statistics; the critics' input holds the action
        d = obs_sizes["policy"]
        stats = jax.eval_shape(
            lambda: init_sac(jax.random.PRNGKey(0), config.network, d, obs_sizes.get("critic", d), action_size)[1]
        )
        return dataclasses.replace(stats, critic=None)
    return jax.eval_shape(lambda: {g: init_running_stats(d) for g, d in obs_sizes.items()})


def _write_dir_atomically(final: pathlib.Path, files: Mapping[str, Any]) -> None:
    """Writes `files` ({name: callable(path)}) into a temp dir next to `final`, then renames it."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        for name, write in files.items():
            write(tmp / name)
        for name in files:
            with open(tmp / name, "rb") as f:
                os.fsync(f.fileno())
        if final.exists():  # overwrite: move the old one aside first (rename cannot replace a non-empty dir)
            trash = final.parent / f".{final.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(final, trash)
            os.replace(tmp, final)
            shutil.rmtree(trash)
        else:
            os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def save_checkpoint(
    path: str | os.PathLike,
    config: PPOConfig | FlashSACConfig,
    train_state: Any,
    *,
    obs_sizes: Mapping[str, int],
    action_size: int,
    metadata: Mapping[str, Any] | None = None,
    include_env_state: bool = True,
    include_replay: bool = False,
) -> pathlib.Path:
    """Writes `train_state` (a `wbm.rl.ppo.TrainState` or `wbm.rl.flashsac.FlashSACState`) to `path`, atomically.

    `metadata` must be JSON-serializable (task name, joint names, action scales...).
    `include_env_state=False` leaves the env batch out of `train_state.safetensors`
    (an MJX batch of thousands of envs is hundreds of MB); resuming from such a
    checkpoint restarts the envs from fresh resets, so it is not bit-exact. A FlashSAC state's
    replay buffer is left out unless `include_replay` (large; exact-resume tests use it).
    """
    path = pathlib.Path(path)
    flash = isinstance(config, FlashSACConfig)
    if flash and not include_replay:
        train_state = dataclasses.replace(train_state, buffer=None)
    ts = jax.device_get(train_state)
    iteration = int(ts.iteration)
    metadata = dict(metadata or {})
    try:
        json.dumps(metadata)
    except TypeError as err:
        raise CheckpointError(f"save_checkpoint({path}): metadata is not JSON-serializable: {err}") from err
    params, normalizer = ts.params, ts.normalizer
    if flash:  # the policy is the actor: the critics (4x its size at the recipe's widths) live in the train state
        params, normalizer = dataclasses.replace(params, critic=None), dataclasses.replace(normalizer, critic=None)
    policy_tensors = {**flatten_tree(params, "params"), **flatten_tree(normalizer, "normalizer")}
    state_tensors = flatten_tree(ts if include_env_state else dataclasses.replace(ts, envs=None), "")
    algo = "flashsac" if flash else "ppo"
    header = {
        "format": FORMAT,
        "version": VERSION,
        "algo": algo,
        CONFIG_KEYS[algo]: learner_config_to_dict(config),
        "obs_sizes": {k: int(v) for k, v in obs_sizes.items()},
        "action_size": int(action_size),
        "iteration": iteration,
        "env_steps": iteration * config.num_envs * config.num_steps,
        "lr": float(ts.lr),
        "curriculum": {k: np.asarray(v).tolist() for k, v in flatten_tree(ts.curriculum, "").items()},
        "normalizer": {} if flash else {
            group: {"count": float(s.count), "mean": np.asarray(s.mean).tolist(), "var": np.asarray(s.var).tolist()}
            for group, s in ts.normalizer.items()
        },
        "metadata": metadata,
        "env_state": bool(include_env_state),
        "replay": bool(flash and include_replay),
        "files": {"policy": POLICY_FILE, "train_state": STATE_FILE},
    }

    def write_json(p):
        p.write_text(json.dumps(header, indent=2) + "\n")

    st_meta = {"format": FORMAT, "version": str(VERSION)}
    _write_dir_atomically(
        path,
        {
            CONFIG_FILE: write_json,
            POLICY_FILE: lambda p: save_file(policy_tensors, str(p), metadata=st_meta),
            STATE_FILE: lambda p: save_file(state_tensors, str(p), metadata=st_meta),
        },
    )
    return path


def checkpoint_dirs(root: str | os.PathLike) -> list[tuple[int, pathlib.Path]]:
    """Complete checkpoints under `root` as `(iteration, path)`, oldest first."""
    root = pathlib.Path(root)
    if not root.is_dir():
        return []
    found = []
    for child in root.iterdir():
        match = _DIR_RE.match(child.name)
        if match and (child / CONFIG_FILE).is_file():
            found.append((int(match.group(1)), child))
    return sorted(found)


def latest_checkpoint(root: str | os.PathLike) -> pathlib.Path | None:
    found = checkpoint_dirs(root)
    return found[-1][1] if found else None


def prune_checkpoints(root: str | os.PathLike, keep: int) -> None:
    """Delete all but the newest `keep` checkpoints under `root` (`keep <= 0` keeps all)."""
    if keep <= 0:
        return
    for _, path in checkpoint_dirs(root)[:-keep]:
        shutil.rmtree(path, ignore_errors=True)


def resolve_checkpoint(path: str | os.PathLike) -> pathlib.Path:
    """A checkpoint directory itself, or the latest one under a checkpoint root or a run folder.

    A run folder (tracker and residual training) keeps its checkpoint root in `RUN_CHECKPOINTS`.
    """
    path = pathlib.Path(path)
    if (path / CONFIG_FILE).is_file():
        return path
    if (path / RUN_CHECKPOINTS).is_dir():
        path = path / RUN_CHECKPOINTS
    latest = latest_checkpoint(path)
    if latest is None:
        raise CheckpointError(f"{path}: neither a checkpoint (no {CONFIG_FILE}) nor a directory of iter_* checkpoints")
    return latest


def read_header(path: str | os.PathLike) -> dict[str, Any]:
    """The parsed, validated `config.json` of a checkpoint directory."""
    file = pathlib.Path(path) / CONFIG_FILE
    try:
        header = json.loads(file.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{file}: not found") from None
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{file}: not valid JSON ({err})") from err
    if header.get("format") != FORMAT:
        raise CheckpointError(f"{file}: this is {describe_format(str(header.get('format')))}, not {describe_format(FORMAT)}")
    if header.get("version") != VERSION:
        raise CheckpointError(f"{file}: version is {header.get('version')!r}; this code reads version {VERSION}")
    for field in (CONFIG_KEYS[header_algo(header, str(file))], "obs_sizes", "action_size", "iteration", "env_steps"):
        if field not in header:
            raise CheckpointError(f"{file}: field {field!r} is missing")
    return header


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Loads the policy part of a checkpoint (a directory, or a root: its latest checkpoint)."""
    path = resolve_checkpoint(path)
    header = read_header(path)
    config = header_config(header, str(path / CONFIG_FILE))
    obs_sizes = {str(k): int(v) for k, v in header["obs_sizes"].items()}
    action_size = int(header["action_size"])
    tensors = read_policy_tensors(path, header)
    source = str(path / POLICY_FILE)
    params_template = _params_template(config, obs_sizes, action_size)
    normalizer_template = _normalizer_template(obs_sizes, config, action_size)
    if header.get(ACTOR_ONLY_KEY) and isinstance(config, PPOConfig):  # a policy copy without the value function
        params_template = dataclasses.replace(params_template, critic=None)
        normalizer_template = {g: s for g, s in normalizer_template.items() if g != "critic"}
    params = unflatten_tree(params_template, tensors, "params", source)
    normalizer = unflatten_tree(normalizer_template, tensors, "normalizer", source)
    return Checkpoint(
        path=path,
        config=config,
        obs_sizes=obs_sizes,
        action_size=action_size,
        iteration=int(header["iteration"]),
        env_steps=int(header["env_steps"]),
        params=params,
        normalizer=normalizer,
        metadata=dict(header.get("metadata", {})),
    )


def policy_fingerprint(ckpt: Checkpoint) -> str:
    """The sha256 of what acts in `ckpt`: its params and normalizer as loaded (float32), without a PPO value
    function, by tensor name. A policy copy of the same weights (`write_policy_copy`, float32, with or without
    the critic) has the same fingerprint; a float16 copy or a retrained policy another."""
    h = hashlib.sha256()
    for prefix, tree in (("params", ckpt.params), ("normalizer", ckpt.normalizer)):
        for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
            name = "/".join((prefix, tree_path_name(path)))
            if name.startswith(("params/critic/", "normalizer/critic/")):
                continue
            value = np.ascontiguousarray(np.asarray(leaf))
            h.update(f"{name}:{value.dtype}:{value.shape};".encode())
            h.update(value.tobytes())
    return h.hexdigest()


def read_policy_tensors(path: str | os.PathLike, header: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The tensors of a checkpoint's policy file, `params/...` widened to float32 when stored as float16."""
    file = pathlib.Path(path) / POLICY_FILE
    weights = header.get("policy_weights", "float32")
    if weights not in POLICY_WEIGHTS:
        raise CheckpointError(f"{pathlib.Path(path) / CONFIG_FILE}: policy_weights is {weights!r}; expected one of {list(POLICY_WEIGHTS)}")
    try:
        tensors = load_file(str(file))
    except FileNotFoundError:
        raise CheckpointError(f"{file}: not found") from None
    except SafetensorError as err:
        raise CheckpointError(f"{file}: not a readable safetensors file ({err})") from err
    if weights == "float16":
        for name, value in tensors.items():
            if name.startswith("params/"):
                if value.dtype != np.float16:
                    raise CheckpointError(f"{file}: tensor {name!r} is {value.dtype}; its config.json says float16 weights")
                tensors[name] = value.astype(np.float32)
    return tensors


def write_policy_copy(
    source: str | os.PathLike, dest: str | os.PathLike, weights: str = "float16"
) -> pathlib.Path:
    """A policy-only copy of checkpoint `source` at `dest` (config.json + policy.safetensors), written atomically.

    What `wbm eval`, `wbm view` and `wbm export onnx` read, without the training state (which a shipped
    policy does not resume). `weights="float16"` stores the actor's `params/...` tensors as float16:
    half the file (the FlashSAC G1 actor: 4.9 -> 2.5 MB), each weight rounded to 11 significant bits
    (weights under 6e-5 in magnitude to fewer). The normalizer / BatchNorm statistics stay float32 (observation variances span more than
    float16's range). A PPO checkpoint's value function (`params/critic`, `normalizer/critic`; the tracker's:
    1.6 of its 2.8 MB) is left out, the header saying so (`"actor_only"`); a FlashSAC policy file holds the
    actor alone already. The header keeps everything else, `"files"` naming the policy alone.
    """
    if weights not in POLICY_WEIGHTS:
        raise CheckpointError(f"write_policy_copy: weights {weights!r}; expected one of {list(POLICY_WEIGHTS)}")
    source = resolve_checkpoint(source)
    header = read_header(source)
    tensors = read_policy_tensors(source, header)
    if weights == "float16":
        for name, value in tensors.items():
            if name.startswith("params/"):
                if not np.issubdtype(value.dtype, np.floating):
                    raise CheckpointError(f"{source / POLICY_FILE}: tensor {name!r} is {value.dtype}, not a float")
                big = np.abs(value).max(initial=0.0)
                if big > np.finfo(np.float16).max:
                    raise CheckpointError(f"{source / POLICY_FILE}: tensor {name!r} reaches {big:.3g}, beyond float16")
                tensors[name] = value.astype(np.float16)
    header = {**header, "policy_weights": weights, "files": {"policy": POLICY_FILE}, "copied_from": str(source)}
    if header_algo(header, str(source / CONFIG_FILE)) == "ppo":
        tensors = {k: v for k, v in tensors.items() if not k.startswith(("params/critic/", "normalizer/critic/"))}
        header[ACTOR_ONLY_KEY] = True

    def write_json(p):
        p.write_text(json.dumps(header, indent=2) + "\n")

    st_meta = {"format": FORMAT, "version": str(VERSION)}
    dest = pathlib.Path(dest)
    _write_dir_atomically(
        dest, {CONFIG_FILE: write_json, POLICY_FILE: lambda p: save_file(tensors, str(p), metadata=st_meta)}
    )
    return dest


def read_train_state_tensors(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every tensor of a checkpoint's train state by name: its state file's, plus those it leaves to the policy
    file (`omit_policy_tensors_from_state`), which must be there with the same name."""
    path = pathlib.Path(path)
    file = path / STATE_FILE
    if not file.is_file():
        raise CheckpointError(f"{file}: not found (a policy-only checkpoint cannot be resumed)")
    header = read_header(path)
    tensors = load_file(str(file))
    in_policy = header.get("files", {}).get(STATE_IN_POLICY_KEY, [])
    if in_policy:
        policy = read_policy_tensors(path, header)
        missing = [name for name in in_policy if name not in policy]
        if missing:
            raise CheckpointError(
                f"{path / POLICY_FILE}: lacks {len(missing)} tensor(s) that {path / CONFIG_FILE} says the train state "
                f"keeps there ({STATE_IN_POLICY_KEY}), e.g. {missing[0]!r}"
            )
        tensors.update({name: policy[name] for name in in_policy})
    return tensors


def omit_policy_tensors_from_state(path: str | os.PathLike) -> list[str]:
    """Rewrites checkpoint `path`'s train state without the tensors its float32 policy file holds bit for bit
    (a PPO state's params and normalizer: 2.8 MB of the tracker's 8.3 MB), naming them in config.json so that
    `load_train_state` reads them from the policy file. For a state kept in the repository, which every GPU call
    carries whole under 64 MiB. Returns the names left out (none when the policy stores float16 weights or
    differs). Both files are replaced atomically, the header first: a crash between the two leaves a state file
    that still holds the tensors, which then load from either file alike."""
    path = pathlib.Path(path)
    header = read_header(path)
    if header.get("policy_weights", "float32") != "float32":
        return []
    state = load_file(str(path / STATE_FILE))
    policy = load_file(str(path / POLICY_FILE))
    same = sorted(
        name for name, value in state.items()
        if name in policy and policy[name].dtype == value.dtype and policy[name].shape == value.shape
        and np.array_equal(policy[name], value)
    )
    if not same:
        return []
    files = dict(header.get("files", {}))
    files[STATE_IN_POLICY_KEY] = sorted({*files.get(STATE_IN_POLICY_KEY, []), *same})
    header["files"] = files
    atomic_write_text(path / CONFIG_FILE, json.dumps(header, indent=2) + "\n")
    kept = {name: value for name, value in state.items() if name not in same}
    with atomic_path(path / STATE_FILE) as tmp:
        save_file(kept, str(tmp), metadata={"format": FORMAT, "version": str(VERSION)})
    return same


def load_train_state(path: str | os.PathLike, template: Any, defaults: Mapping[str, float] | None = None) -> Any:
    """The full TrainState of a checkpoint, filled into `template` (e.g. `jax.eval_shape` of the init).

    A checkpoint saved with `include_env_state=False` returns the state with `envs=None`
    (the caller supplies fresh envs). `defaults`: values of tensors that older checkpoints lack
    (`unflatten_tree`; e.g. `{"curriculum/progress_anchor": 0.0}`), on top of the state class's own
    (`FILLED_ON_LOAD`, e.g. FlashSAC's lr anchor). Tensors the state leaves to the policy file are read from
    there (`read_train_state_tensors`).
    """
    path = pathlib.Path(path)
    tensors = read_train_state_tensors(path)
    header = read_header(path)
    if not header.get("env_state", True):
        template = dataclasses.replace(template, envs=None)
    if hasattr(template, "buffer") and not header.get("replay", False):
        template = dataclasses.replace(template, buffer=None)
    defaults = {**getattr(template, "FILLED_ON_LOAD", {}), **(defaults or {})}
    return unflatten_tree(template, tensors, "", str(path / STATE_FILE), defaults)


def mean_action(config: PPOConfig | FlashSACConfig, params: Any, normalizer: Any, obs: Obs) -> jax.Array:
    """Deterministic action for `obs` `(..., D)` or a dict with a "policy" group.

    PPO: the Gaussian mean. FlashSAC: `action_scale x tanh(mean)` (eval-mode BatchNorm).
    """
    if isinstance(config, FlashSACConfig):
        from wbm.rl.flashsac import deterministic_action

        return deterministic_action(config, params, normalizer, obs)
    x = obs_groups(obs)["policy"]
    if config.normalize_obs:
        x = normalize(normalizer["policy"], x, config.obs_clip)
    return actor_mean(params, x, config.network.activation)


class Policy:
    """A loaded policy: `policy(obs) -> action`, deterministic, normalization applied, jitted.

    `obs` is the policy observation `(D,)` or `(N, D)` (or a dict of obs groups
    with a "policy" entry); the result is `(A,)` or `(N, A)`.
    """

    def __init__(self, checkpoint: Checkpoint):
        self.checkpoint = checkpoint
        self.obs_size = checkpoint.obs_sizes["policy"]
        self.action_size = checkpoint.action_size
        self.metadata = checkpoint.metadata
        self._params = jax.device_put(checkpoint.params)
        self._normalizer = jax.device_put(checkpoint.normalizer)
        config = checkpoint.config
        self._act = jax.jit(lambda p, n, o: mean_action(config, p, n, o))

    def __call__(self, obs: Obs) -> jax.Array:
        x = obs_groups(obs)["policy"]
        if x.shape[-1] != self.obs_size:
            raise ValueError(
                f"policy from {self.checkpoint.path}: obs has size {x.shape[-1]}; expected {self.obs_size}"
            )
        return self._act(self._params, self._normalizer, obs)


def load_policy(path: str | os.PathLike) -> Policy:
    """`fn(obs) -> action` from a checkpoint directory (or the latest under a run's checkpoint root)."""
    return Policy(load_checkpoint(path))
