"""Training of the inpainting model: stage 1 the tokenizer, stage 2 the root and pose modules.

`train_inpaint(motions_dir, out_dir, cfg, device)` runs both stages, resuming
from `out_dir` when it holds a training state. It reports through a callback
(`progress_fn(stage, step, total, metrics)`); the CLI turns that into a
progress bar, a CSV log and PNG loss curves (`CsvLog`, `plot_losses`).

Data: the clips of a motion library (`wbm.motion.loaders.load_motion_library`)
at the model's fps, training split only (`held_out=False`); clips shorter than
one chunk are padded by holding their last frame. A sample is a window of L
tokens (4L frames) at a random start with its 4 context frames before it (the
first frame repeated when the window starts the clip: generation seeds chunk 0
with a standing pose, and every library clip starts standing).

Files in `out_dir`:
    config.json, model.safetensors        the model (`wbm.inpaint.model`), every `checkpoint_every` steps
    train_state.json, train_state.safetensors   stage, steps, elapsed time, optimizer moments, RNG
    log.csv, losses.png                   written by the CLI's callback
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import time
from typing import Any, Callable

import numpy as np
import torch
from torch.nn import functional as F

from wbm.fileio import atomic_path, atomic_write_json, atomic_write_text
from wbm.inpaint.config import CONTEXT_FRAMES, FRAMES_PER_TOKEN, TrainConfig, config_to_dict, train_config_from_dict
from wbm.inpaint.features import (
    FEATURE_DIM,
    FEATURE_GROUPS,
    FOOT_KEY_INDEX,
    WRIST_KEY_INDEX,
    ClipArrays,
    FeatureStats,
    compute_stats,
    feature_slice,
    frame_of,
    motion_to_arrays,
    root_in_frame,
    wrist_conditions,
)
from wbm.inpaint.fk import TorchFK
from wbm.inpaint.geometry import rot6d_to_matrix
from wbm.inpaint.model import InpaintModel, load_inpaint_model, save_inpaint_model
from wbm.inpaint.pose import sample_token_mask
from wbm.motion.loaders import load_motion_library

STATE_JSON = "train_state.json"
STATE_TENSORS = "train_state.safetensors"
ProgressFn = Callable[[str, int, int, dict[str, float]], None]

# Reconstruction weights per feature group (normalized units).
_RECON_WEIGHTS = {"root_vel_h": 1.0, "yaw_rate": 0.5, "root_height": 1.0, "root_tilt": 1.0, "joint_pos": 2.0,
                  "joint_vel": 0.5, "body_pos_h": 1.0, "wrist_rot_h": 1.0, "foot_contact": 0.25}


# ---------------------------------------------------------------------------
# Data


def pad_motion_hold(motion, min_frames: int):
    """`motion` with its last frame repeated up to `min_frames` frames (unchanged when long enough)."""
    n = motion.num_frames
    if n >= min_frames:
        return motion
    idx = np.minimum(np.arange(min_frames), n - 1)
    hand = None if motion.hand_joint_pos is None else motion.hand_joint_pos[idx]
    return dataclasses.replace(
        motion, root_pos=motion.root_pos[idx], root_quat=motion.root_quat[idx], joint_pos=motion.joint_pos[idx], hand_joint_pos=hand
    )


def clips_from_library(motions_dir: str | os.PathLike, fps: float, held_out_fraction: float, held_out: bool = False,
                       min_frames: int = 64) -> list[ClipArrays]:
    """Feature arrays of the train (or held-out) clips of the library in `motions_dir`."""
    library = load_motion_library(motions_dir, fps=fps, held_out_fraction=held_out_fraction).subset(held_out)
    if len(library) == 0:
        raise ValueError(f"{motions_dir}: no {'held-out' if held_out else 'training'} clips (held_out_fraction={held_out_fraction})")
    fk = TorchFK()
    out = []
    for name, motion in zip(library.names, library.clips):
        arr = motion_to_arrays(pad_motion_hold(motion, min_frames), fk, fps)
        out.append(dataclasses.replace(arr, name=name))
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class TrainingData:
    """Clips concatenated along time (float32 tensors on the training device).

    Attributes:
        feats: (N, F) normalized features.
        root_w: (N, 4) root x, y, z, psi.
        wrist_pos_w: (N, 2, 3), wrist_rot_w: (N, 2, 3, 3).
        clip_start: (C,) first row of each clip; clip_len: (C,) its frames.
    """

    feats: torch.Tensor
    root_w: torch.Tensor
    wrist_pos_w: torch.Tensor
    wrist_rot_w: torch.Tensor
    clip_start: torch.Tensor
    clip_len: torch.Tensor


def normalize(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    return (x - mean) / std


def denormalize(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    return x * std + mean


def build_training_data(clips: list[ClipArrays], stats: FeatureStats, device="cpu") -> TrainingData:
    lens = [cl.num_frames for cl in clips]
    cat = lambda key: torch.as_tensor(np.concatenate([getattr(cl, key) for cl in clips]), dtype=torch.float32)  # noqa: E731
    feats = normalize(cat("features"), stats.feat_mean, stats.feat_std)
    return TrainingData(
        feats=feats.to(device),
        root_w=cat("root_w").to(device),
        wrist_pos_w=cat("wrist_pos_w").to(device),
        wrist_rot_w=cat("wrist_rot_w").to(device),
        clip_start=torch.as_tensor(np.concatenate([[0], np.cumsum(lens)[:-1]]), dtype=torch.long, device=device),
        clip_len=torch.as_tensor(lens, dtype=torch.long, device=device),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Batch:
    """A batch of windows (normalized unless said otherwise).

    ctx (B, 4, F + 5): context features + context root trajectory in the chunk frame.
    feats (B, 4L, F); cond_h (B, 4L, 2, 9) heading-frame wrist conditions;
    cond_c (B, 4L, 2, 9) chunk-frame wrist conditions; root_c (B, 4L, 5) chunk-frame root.
    """

    ctx: torch.Tensor
    feats: torch.Tensor
    cond_h: torch.Tensor
    cond_c: torch.Tensor
    root_c: torch.Tensor


def sample_batch(data: TrainingData, stats: FeatureStats, batch: int, num_tokens: int, gen: torch.Generator,
                 root_noise_m: float = 0.0) -> Batch:
    """Random windows of `num_tokens` tokens with their context (see the module docstring)."""
    dev = data.feats.device
    T = FRAMES_PER_TOKEN * num_tokens
    clip_len, clip_start = data.clip_len.cpu(), data.clip_start.cpu()  # indices are drawn on the CPU generator
    room = (clip_len - T + 1).clamp(min=1).float()
    clip = torch.multinomial(room, batch, replacement=True, generator=gen)  # (B,) ~ number of windows
    start = (torch.rand(batch, generator=gen) * room[clip]).long()  # (B,)
    base, last = clip_start[clip], clip_len[clip] - 1
    ctx_local = (start[:, None] - CONTEXT_FRAMES + torch.arange(CONTEXT_FRAMES)).clamp(min=0)
    win_local = torch.minimum(start[:, None] + torch.arange(T), last[:, None])
    ctx_idx, win_idx = (base[:, None] + ctx_local).to(dev), (base[:, None] + win_local).to(dev)  # (B, 4), (B, T)

    frame = frame_of(data.root_w[ctx_idx[:, -1]])  # (B, 3): chunk frame = last context frame's heading frame
    ctx_root = normalize(root_in_frame(data.root_w[ctx_idx], frame), stats.root_mean, stats.root_std)
    ctx = torch.cat([data.feats[ctx_idx], ctx_root], -1)
    root_w = data.root_w[win_idx]  # (B, T, 4)
    pos, rot = data.wrist_pos_w[win_idx], data.wrist_rot_w[win_idx]
    noisy = root_w
    if root_noise_m > 0:  # the pose module sees root-relative wrists made with an imperfect root at inference
        noise = torch.randn(batch, 1, 4, generator=gen).to(dev) * torch.tensor([root_noise_m, root_noise_m, 0.0, 2 * root_noise_m], device=dev)
        noisy = root_w + noise
    cond_h = normalize(wrist_conditions(pos, rot, frame_of(noisy)), stats.cond_mean, stats.cond_std)
    cond_c = normalize(wrist_conditions(pos, rot, frame[:, None]), stats.chunk_cond_mean, stats.chunk_cond_std)
    root_c = normalize(root_in_frame(root_w, frame), stats.root_mean, stats.root_std)
    return Batch(ctx=ctx, feats=data.feats[win_idx], cond_h=cond_h, cond_c=cond_c, root_c=root_c)


def sample_known(batch: int, frames: int, cfg: TrainConfig, gen: torch.Generator, device="cpu") -> torch.Tensor:
    """Training masks of the wrist conditions `(B, T, 2)` bool (True = observed):
    all known, none known, or each (wrist, frame) dropped with probability `rho_drop`,
    with a whole wrist dropped with probability `wrist_drop`."""
    mode = torch.rand(batch, generator=gen)
    partial = torch.rand(batch, frames, 2, generator=gen) >= cfg.rho_drop
    known = torch.where((mode < cfg.cond_keep_all)[:, None, None], torch.ones_like(partial), partial)
    known &= ~(mode >= 1.0 - cfg.cond_drop_all)[:, None, None]
    drop_wrist = torch.rand(batch, generator=gen) < cfg.wrist_drop
    side = torch.randint(0, 2, (batch,), generator=gen)
    wrist_mask = torch.ones(batch, 1, 2, dtype=torch.bool)
    wrist_mask[drop_wrist, 0, side[drop_wrist]] = False
    return (known & wrist_mask).to(device)


# ---------------------------------------------------------------------------
# Losses


def _recon_weights(device) -> torch.Tensor:
    w = torch.empty(FEATURE_DIM)
    for name, _ in FEATURE_GROUPS:
        w[feature_slice(name)] = _RECON_WEIGHTS[name]
    return w.to(device)


def end_effector_loss(model: InpaintModel, recon_n: torch.Tensor, target_n: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Wrist + foot position error (m, mean L2) and wrist orientation error (Frobenius)
    of the decoded pose through the torch FK, in the heading frame. (B, T, F) normalized inputs."""
    stats = model.stats
    with torch.autocast(device_type=recon_n.device.type, enabled=False):
        recon = denormalize(recon_n.float(), stats.feat_mean, stats.feat_std)
        target = denormalize(target_n.float(), stats.feat_mean, stats.feat_std)
        height = recon[..., feature_slice("root_height")]
        root_pos = torch.cat([torch.zeros_like(height), torch.zeros_like(height), height], -1)
        root_rot = rot6d_to_matrix(recon[..., feature_slice("root_tilt")])
        body_pos, body_rot = model.fk(root_pos, root_rot, recon[..., feature_slice("joint_pos")])
        tree = model.fk.tree
        from robots.g1_dex3 import constants as c

        ee = [tree.index(b) for b in c.WRIST_BODIES + c.FOOT_BODIES]
        key = list(WRIST_KEY_INDEX + FOOT_KEY_INDEX)
        target_pos = target[..., feature_slice("body_pos_h")].reshape(*target.shape[:-1], -1, 3)[..., key, :]
        pos_err = (body_pos[..., ee, :] - target_pos).norm(dim=-1).mean()
        target_rot = rot6d_to_matrix(target[..., feature_slice("wrist_rot_h")].reshape(*target.shape[:-1], 2, 6))
        wrists = [tree.index(b) for b in c.WRIST_BODIES]
        rot_err = (body_rot[..., wrists, :, :] - target_rot).flatten(-2).norm(dim=-1).mean()
    return pos_err, rot_err


def tokenizer_loss(model: InpaintModel, feats: torch.Tensor, cfg: TrainConfig) -> tuple[torch.Tensor, dict[str, float]]:
    recon, _, commit = model.tokenizer(feats)
    rec = (F.smooth_l1_loss(recon, feats, reduction="none", beta=0.5) * _recon_weights(feats.device)).mean()
    pos_err, rot_err = end_effector_loss(model, recon, feats)
    total = rec + commit + cfg.fk_weight * pos_err + cfg.fk_rot_weight * rot_err
    metrics = {"recon": rec, "commit": commit, "ee_pos_m": pos_err, "wrist_rot": rot_err, "total": total}
    return total, {k: float(v.detach()) for k, v in metrics.items()}


def stage2_loss(model: InpaintModel, b: Batch, cfg: TrainConfig, gen: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
    """Pose module cross-entropy on masked tokens + root trajectory smooth-L1 + duration cross-entropy."""
    dev = b.feats.device
    B, T = b.feats.shape[:2]
    L = T // FRAMES_PER_TOKEN
    with torch.no_grad():
        tokens = model.tokenizer.tokenize(b.feats)  # (B, L, H)
    known = sample_known(B, T, cfg, gen, dev)
    masked = sample_token_mask(B, L, cfg.mask_ratio_mean, gen).to(dev)  # (B, L)
    tokens_in = torch.where(masked[..., None], torch.full_like(tokens, model.pose.mask_id), tokens)
    logits = model.pose(b.ctx, b.cond_h, known, tokens_in)  # (B, L, H, K)
    sel_logits, sel_tokens = logits[masked], tokens[masked]  # (M, H, K), (M, H)
    pose_ce = F.cross_entropy(sel_logits.flatten(0, 1).float(), sel_tokens.flatten())
    pose_acc = (sel_logits.argmax(-1) == sel_tokens).float().mean()

    root_known = sample_known(B, T, cfg, gen, dev)
    root_pred = model.root.trajectory(b.ctx, b.cond_c, root_known)
    root_loss = F.smooth_l1_loss(root_pred.float(), b.root_c, beta=0.5)

    # Duration: a target L_d in [min_tokens, L] tokens, its wrists at frame 4 L_d - 1, time not given.
    lo = model.root.min_tokens
    L_d = torch.randint(lo, L + 1, (B,), generator=gen).to(dev) if L >= lo else torch.full((B,), lo, device=dev)
    frame_idx = (FRAMES_PER_TOKEN * L_d - 1).clamp(max=T - 1)
    target = b.cond_c[torch.arange(B, device=dev), frame_idx]  # (B, 2, 9)
    target_known = torch.ones(B, 2, dtype=torch.bool, device=dev)
    one = torch.rand(B, generator=gen).to(dev) < cfg.wrist_drop
    side = torch.randint(0, 2, (B,), generator=gen).to(dev)
    target_known[one, side[one]] = False
    dur_logits = model.root.duration_logits(b.ctx, target, target_known)
    dur_ce = F.cross_entropy(dur_logits.float(), L_d - lo)
    dur_acc = (dur_logits.argmax(-1) == (L_d - lo)).float().mean()

    total = pose_ce + cfg.root_weight * root_loss + cfg.duration_weight * dur_ce
    metrics = {"pose_ce": pose_ce, "pose_acc": pose_acc, "root_l1": root_loss, "duration_ce": dur_ce,
               "duration_acc": dur_acc, "total": total}
    return total, {k: float(v.detach()) for k, v in metrics.items()}


# ---------------------------------------------------------------------------
# Training state (resume)


def _lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    """Linear warm-up, then cosine decay to 10 % of `cfg.lr`."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    u = min(1.0, (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps))
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * u)))


def _optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list]:
    sd = opt.state_dict()
    tensors = {}
    for pid, state in sd["state"].items():
        for key, value in state.items():
            tensors[f"{prefix}.{pid}.{key}"] = torch.as_tensor(value).detach().cpu().contiguous()
    return tensors, sd["param_groups"]


def _load_optimizer(prefix: str, opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], groups: list) -> None:
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in tensors.items():
        if not name.startswith(prefix + "."):
            continue
        head, pid, key = name.split(".", 2)
        if head == prefix:
            state.setdefault(int(pid), {})[key] = value
    opt.load_state_dict({"state": state, "param_groups": groups})


def save_training_state(out_dir: pathlib.Path, model: InpaintModel, state: dict[str, Any],
                        optimizers: dict[str, torch.optim.Optimizer], gen: torch.Generator) -> None:
    """Model checkpoint + optimizer moments + counters; the JSON is written last and names
    the model's SHA-256, so a crash between the files leaves the previous state readable."""
    from safetensors.torch import save_file

    # The model's info: the progress counters only (a resumed `state` also carries the optimizer's
    # param_groups and the weights' hash of train_state.json, which are not the model's).
    info = {k: v for k, v in state.items() if k not in ("config", "param_groups", "weights_sha256")}
    save_inpaint_model(out_dir, model, info={"training": info})
    # Both RNGs: batches come from `gen`, codebook init and dead-code resets from torch's global one.
    tensors: dict[str, torch.Tensor] = {"rng": gen.get_state(), "torch_rng": torch.get_rng_state()}
    groups = {}
    for name, opt in optimizers.items():
        t, g = _optimizer_tensors(name, opt)
        tensors.update(t)
        groups[name] = g
    with atomic_path(out_dir / STATE_TENSORS, suffix=".safetensors") as tmp:
        save_file(tensors, str(tmp))
    model_sha = json.loads((out_dir / "config.json").read_text())["weights_sha256"]
    atomic_write_json(out_dir / STATE_JSON, {**state, "param_groups": groups, "weights_sha256": model_sha})


def load_training_state(out_dir: pathlib.Path, device) -> tuple[InpaintModel, dict[str, Any], dict[str, torch.Tensor]] | None:
    """(model, state, optimizer tensors) of a previous run in `out_dir`, or None."""
    from safetensors.torch import load_file

    path = out_dir / STATE_JSON
    if not path.is_file():
        return None
    state = json.loads(path.read_text())
    model = load_inpaint_model(out_dir, device)
    cfg_sha = json.loads((out_dir / "config.json").read_text())["weights_sha256"]
    if cfg_sha != state.get("weights_sha256"):
        raise ValueError(f"{path}: names model weights {state.get('weights_sha256', '')[:12]} but {out_dir}/config.json has "
                         f"{cfg_sha[:12]} (interrupted save); delete {out_dir} or pass --no-resume")
    return model, state, load_file(str(out_dir / STATE_TENSORS))


# ---------------------------------------------------------------------------
# The loop


def train_inpaint(
    motions_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    cfg: TrainConfig,
    device: str = "cpu",
    progress_fn: ProgressFn | None = None,
    resume: bool = True,
    clips: list[ClipArrays] | None = None,
) -> InpaintModel:
    """Train (or resume) both stages; returns the trained model (also saved in `out_dir`).

    Stops a stage at its step count or its share of `cfg.max_minutes`; a resumed run
    keeps the elapsed time and the step counters of the previous one.
    """
    out_dir = pathlib.Path(out_dir)
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("train_inpaint: --device cuda but torch sees no CUDA device (torch.cuda.is_available() is False)")
    torch.set_flush_denormal(True)  # tiny root offsets (1e-21 m) in the library square to float32 denormals: 10x slower CPU math
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    progress_fn = progress_fn or (lambda *a: None)
    if clips is None:
        clips = clips_from_library(motions_dir, cfg.model.fps, cfg.held_out_fraction, min_frames=FRAMES_PER_TOKEN * cfg.model.max_tokens)
    out_dir.mkdir(parents=True, exist_ok=True)  # only once the inputs are read: a bad input leaves nothing behind

    previous = load_training_state(out_dir, dev) if resume else None
    if previous is not None:
        model, state, opt_tensors = previous
        if state.get("config") != config_to_dict(cfg):
            old = train_config_from_dict(state["config"])
            if old.model != cfg.model:
                raise ValueError(f"{out_dir}: holds a run with a different model config; use a new --out or --no-resume")
        gen.set_state(opt_tensors["rng"])
        torch.set_rng_state(opt_tensors["torch_rng"])
    else:
        stats = compute_stats(clips, chunk_frames=FRAMES_PER_TOKEN * cfg.model.max_tokens)
        model = InpaintModel(cfg.model, stats).to(dev)
        state = {"stage": "tokenizer", "tokenizer_step": 0, "pose_step": 0, "elapsed_s": 0.0}
        opt_tensors = None
    state["config"] = config_to_dict(cfg)
    state["num_train_clips"] = len(clips)
    data = build_training_data(clips, model.stats.to("cpu"), dev)
    stats = model.stats
    use_amp = dev.type == "cuda"
    budget_s = 60.0 * cfg.max_minutes if cfg.max_minutes > 0 else float("inf")
    t_start = time.monotonic() - float(state["elapsed_s"])

    def elapsed() -> float:
        return time.monotonic() - t_start

    opt_tok = torch.optim.AdamW(model.tokenizer.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    opt_s2 = torch.optim.AdamW(list(model.root.parameters()) + list(model.pose.parameters()), lr=cfg.lr, weight_decay=cfg.weight_decay)
    optimizers = {"tokenizer": opt_tok, "stage2": opt_s2}
    if opt_tensors is not None:
        for name, opt in optimizers.items():
            if name in state.get("param_groups", {}) and any(k.startswith(name + ".") for k in opt_tensors):
                _load_optimizer(name, opt, {k: v.to(dev) if k.split(".")[-1] != "step" else v for k, v in opt_tensors.items()},
                                state["param_groups"][name])

    def checkpoint() -> None:
        state["elapsed_s"] = elapsed()
        save_training_state(out_dir, model, dict(state), optimizers, gen)

    # Stage 1: tokenizer.
    if state["stage"] == "tokenizer":
        model.tokenizer.train()
        stop_at = budget_s * cfg.tokenizer_time_share
        step = state["tokenizer_step"]
        while step < cfg.tokenizer_steps and elapsed() < stop_at:
            for g in opt_tok.param_groups:
                g["lr"] = _lr_at(step, cfg.tokenizer_steps, cfg)
            b = sample_batch(data, stats, cfg.batch_size, cfg.model.max_tokens, gen)
            with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=use_amp):
                loss, metrics = tokenizer_loss(model, b.feats, cfg)
            opt_tok.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.tokenizer.parameters(), 1.0)
            opt_tok.step()
            step += 1
            state["tokenizer_step"] = step
            if step % cfg.log_every == 0 or step == cfg.tokenizer_steps:
                usage = model.tokenizer.quantizer.usage().mean()
                progress_fn("tokenizer", step, cfg.tokenizer_steps, {**metrics, "code_usage": float(usage),
                                                                      "lr": opt_tok.param_groups[0]["lr"], "elapsed_s": elapsed()})
            if step % cfg.checkpoint_every == 0:
                checkpoint()
        state["stage"] = "pose"
        checkpoint()

    # Stage 2: root and pose modules on the frozen tokenizer (a finished run given more steps goes on).
    if state["stage"] == "done" and state["pose_step"] < cfg.pose_steps:
        state["stage"] = "pose"
    model.tokenizer.eval()
    model.tokenizer.requires_grad_(False)
    model.root.train()
    model.pose.train()
    step = state["pose_step"]
    while state["stage"] == "pose" and step < cfg.pose_steps and elapsed() < budget_s:
        for g in opt_s2.param_groups:
            g["lr"] = _lr_at(step, cfg.pose_steps, cfg)
        L = cfg.model.max_tokens
        if torch.rand((), generator=gen) < cfg.short_chunk_prob:
            L = int(torch.randint(cfg.model.min_tokens, cfg.model.max_tokens + 1, (), generator=gen))
        b = sample_batch(data, stats, cfg.batch_size, L, gen, root_noise_m=cfg.root_noise_m)
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=use_amp):
            loss, metrics = stage2_loss(model, b, cfg, gen)
        opt_s2.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(list(model.root.parameters()) + list(model.pose.parameters()), 1.0)
        opt_s2.step()
        step += 1
        state["pose_step"] = step
        if step % cfg.log_every == 0 or step == cfg.pose_steps:
            progress_fn("pose", step, cfg.pose_steps, {**metrics, "lr": opt_s2.param_groups[0]["lr"], "elapsed_s": elapsed()})
        if step % cfg.checkpoint_every == 0:
            checkpoint()
    state["stage"] = "done" if step >= cfg.pose_steps else "pose"
    model.tokenizer.requires_grad_(True)
    checkpoint()
    return model.eval()


# ---------------------------------------------------------------------------
# Logs


class CsvLog:
    """Append-only CSV of (stage, step, metric...) rows; the header grows with new metrics
    (the file is rewritten atomically when it does)."""

    def __init__(self, path: str | os.PathLike):
        self.path = pathlib.Path(path)
        self.rows: list[dict[str, Any]] = []
        if self.path.is_file():
            import csv

            with open(self.path, newline="") as f:
                self.rows = list(csv.DictReader(f))

    def append(self, stage: str, step: int, metrics: dict[str, float]) -> None:
        self.rows.append({"stage": stage, "step": step, **{k: f"{v:.6g}" for k, v in metrics.items()}})
        self._write()

    def _write(self) -> None:
        import csv
        import io

        keys: list[str] = []
        for r in self.rows:
            keys += [k for k in r if k not in keys]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=keys)
        w.writeheader()
        w.writerows(self.rows)

        atomic_write_text(self.path, buf.getvalue())


def loss_figure(rows: list[dict[str, str]]):
    """The matplotlib figure of `plot_losses` from the CSV log's rows (one panel per stage)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("tokenizer", ["recon", "ee_pos_m", "commit"]), ("pose", ["pose_ce", "root_l1", "duration_ce", "pose_acc"])]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (stage, keys) in zip(axes, panels):
        sub = [r for r in rows if r["stage"] == stage]
        for k in keys:
            pts = [(int(r["step"]), float(r[k])) for r in sub if r.get(k) not in (None, "")]
            if pts:  # markers while the points are few: a line through one point draws nothing
                ax.plot(*zip(*pts), label=k, marker="o" if len(pts) < 20 else None, markersize=4)
        ax.set_title(f"stage {'1: tokenizer' if stage == 'tokenizer' else '2: root + pose'}")
        ax.set_xlabel("step")
        ax.set_yscale("log")
        if ax.lines:
            ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_losses(csv_path: str | os.PathLike, png_path: str | os.PathLike) -> bool:
    """Loss curves of both stages from the CSV log (matplotlib Agg).

    Returns False (and writes nothing) when matplotlib is missing, as on the GPU
    machine: the CSV is the record, and this redraws the PNG from it later.
    """
    import csv

    try:
        import matplotlib.pyplot as plt
    except ImportError:
        return False

    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    fig = loss_figure(rows)
    with atomic_path(png_path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return True
