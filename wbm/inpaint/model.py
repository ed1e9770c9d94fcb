"""The inpainting model (tokenizer + root module + pose module + statistics) and its files.

A checkpoint is a directory:

    config.json          format "wbm.inpaint", version, model config, training summary,
                         the step it was written at, the tensor file's SHA-256
    model.safetensors    tokenizer.*, root.*, pose.*, stats.* tensors (float32 or float16)

Both are written atomically (temp file + `os.replace`); config.json, written
last, names the SHA-256 of the tensor file it belongs to, so a checkpoint torn
between two saves is detected on load. No pickles: safetensors only (should a
`torch.load` ever be needed, it must pass `weights_only=True`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
from typing import Any

import torch
from torch import nn

from wbm.errors import WbmError
from wbm.fileio import atomic_path, atomic_write_json, describe_format
from wbm.inpaint.config import ModelConfig, config_to_dict, model_config_from_dict
from wbm.inpaint.features import FEATURE_DIM, FEATURE_GROUPS, KEY_BODIES, FeatureStats
from wbm.inpaint.fk import TorchFK
from wbm.inpaint.pose import PoseModule
from wbm.inpaint.root import RootModule
from wbm.inpaint.tokenizer import MotionTokenizer

FORMAT = "wbm.inpaint"
VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
DEFAULT_CHECKPOINT = pathlib.Path(__file__).resolve().parents[2] / "data" / "checkpoints" / "inpaint"


class InpaintCheckpointError(WbmError, ValueError):
    """A checkpoint directory that is missing, malformed, or does not match the code."""


class InpaintModel(nn.Module):
    """Tokenizer, root module and pose module with the normalization statistics."""

    def __init__(self, cfg: ModelConfig, stats: FeatureStats):
        super().__init__()
        self.cfg = cfg
        self.tokenizer = MotionTokenizer(FEATURE_DIM, cfg.tokenizer)
        self.root = RootModule(cfg)
        self.pose = PoseModule(cfg)
        for f in dataclasses.fields(FeatureStats):
            self.register_buffer(f"stats_{f.name}", getattr(stats, f.name).detach().clone().float())
        self.fk = TorchFK()

    @property
    def stats(self) -> FeatureStats:
        """The normalization statistics (views of the `stats_*` buffers, on the model's device)."""
        return FeatureStats(**{f.name: getattr(self, f"stats_{f.name}") for f in dataclasses.fields(FeatureStats)})

    def num_parameters(self) -> dict[str, int]:
        count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
        return {"tokenizer": count(self.tokenizer), "root": count(self.root), "pose": count(self.pose), "total": count(self)}

    def tensors(self) -> dict[str, torch.Tensor]:
        """Everything saved: parameters and persistent buffers (`stats_*`, codebooks)."""
        return {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}


def _sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_inpaint_model(
    directory: str | os.PathLike, model: InpaintModel, info: dict[str, Any] | None = None, dtype: torch.dtype = torch.float32
) -> pathlib.Path:
    """Write `model` to `directory` (created) atomically; `info` goes into config.json.

    `dtype=torch.float16` halves the file (floating tensors only; the shipped
    checkpoint is float16 to stay a few MB)."""
    from safetensors.torch import save_file

    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in model.tensors().items()}
    weights = directory / WEIGHTS_FILE
    with atomic_path(weights, suffix=".safetensors") as tmp:
        save_file(tensors, str(tmp), metadata={"format": FORMAT, "version": str(VERSION)})
    config = {
        "format": FORMAT,
        "version": VERSION,
        "model": config_to_dict(model.cfg),
        "features": {"groups": [list(g) for g in FEATURE_GROUPS], "key_bodies": list(KEY_BODIES)},
        "num_parameters": model.num_parameters(),
        "weights_sha256": _sha256(weights),
        "weights_dtype": str(dtype).replace("torch.", ""),
        "info": info or {},
    }
    atomic_write_json(directory / CONFIG_FILE, config)
    return directory


def read_checkpoint_config(directory: str | os.PathLike) -> dict[str, Any]:
    """config.json of a checkpoint, validated (format, version, feature layout)."""
    directory = pathlib.Path(directory)
    path = directory / CONFIG_FILE
    if not path.is_file():
        raise InpaintCheckpointError(
            f"{path}: missing; expected an inpainting checkpoint directory (config.json + {WEIGHTS_FILE}), "
            f"e.g. from `wbm train inpaint --out {directory}`"
        )
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InpaintCheckpointError(f"{path}: not JSON ({exc})") from None
    if config.get("format") != FORMAT:
        raise InpaintCheckpointError(f"{path}: this is {describe_format(str(config.get('format')))}, not {describe_format(FORMAT)}")
    if config.get("version") != VERSION:
        raise InpaintCheckpointError(f"{path}: version is {config.get('version')!r}, expected {VERSION}")
    groups = [tuple(g) for g in config.get("features", {}).get("groups", [])]
    if groups != [tuple(g) for g in FEATURE_GROUPS] or tuple(config["features"].get("key_bodies", ())) != KEY_BODIES:
        raise InpaintCheckpointError(f"{path}: features.groups/key_bodies differ from wbm.inpaint.features (retrain the model)")
    return config


def load_inpaint_model(directory: str | os.PathLike = DEFAULT_CHECKPOINT, device: str | torch.device = "cpu") -> InpaintModel:
    """Read a checkpoint directory (see the module docstring) into an `InpaintModel` in eval mode (float32).

    Raises:
        InpaintCheckpointError: missing files, wrong format/version, a torn write
            (SHA-256 mismatch), or tensors that do not match the config.
    """
    from safetensors.torch import load_file

    directory = pathlib.Path(directory)
    config = read_checkpoint_config(directory)
    weights = directory / WEIGHTS_FILE
    if not weights.is_file():
        raise InpaintCheckpointError(f"{weights}: missing (config.json is there)")
    if _sha256(weights) != config.get("weights_sha256"):
        raise InpaintCheckpointError(f"{weights}: SHA-256 differs from config.json's weights_sha256 (torn or edited checkpoint)")
    try:
        cfg = model_config_from_dict(config["model"])
    except (TypeError, KeyError) as exc:
        raise InpaintCheckpointError(f"{directory / CONFIG_FILE}: model config does not match ModelConfig ({exc})") from None
    tensors = load_file(str(weights))
    try:
        stats = FeatureStats(**{f.name: tensors[f"stats_{f.name}"].float() for f in dataclasses.fields(FeatureStats)})
    except KeyError as exc:
        raise InpaintCheckpointError(f"{weights}: lacks the normalization statistics tensor {exc}") from None
    model = InpaintModel(cfg, stats)
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in tensors.items()}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise InpaintCheckpointError(f"{weights}: tensors do not match the config (missing {missing[:5]}, unexpected {unexpected[:5]})")
    return model.to(device).eval()
