"""`wbm export onnx` and `wbm export policy` (only stdlib/tyro at import; jax and onnx inside `run`)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

import tyro

CHECK_TOLERANCE = 1e-4  # max |ONNX - JAX| action difference accepted by --check (float32 rounding is ~1e-6)
EXPORT_DIR = pathlib.Path("runs/export")


def default_onnx_path(checkpoint: pathlib.Path) -> pathlib.Path:
    """`runs/export/tracker.onnx` for data/checkpoints/tracker; `runs/export/<run>_iter_00000100.onnx` for
    `<run>/checkpoints/iter_00000100` (iter names alone would collide between runs)."""
    name = checkpoint.name
    if name.startswith("iter_"):
        run = checkpoint.parent.parent if checkpoint.parent.name == "checkpoints" else checkpoint.parent
        name = f"{run.name}_{name}"
    return EXPORT_DIR / f"{name}.onnx"


@dataclasses.dataclass(frozen=True)
class ExportOnnx:
    """Export a policy's deterministic mean action (obs normalizer + actor MLP) to an ONNX file (opset 17).

    The graph maps `obs` float32 [batch, obs_size] to `action` float32 [batch, action_size], the raw
    action; its metadata carries the checkpoint's metadata (joint names, action scales, default pose,
    residual action layout) so that a deployment can turn actions into commands.
    """

    checkpoint: tyro.conf.Positional[pathlib.Path]
    """A checkpoint folder (iter_* or shipped, e.g. data/checkpoints/tracker), a folder of iter_* checkpoints,
    or a run folder with checkpoints/ (its newest)."""
    out: pathlib.Path | None = None
    """Output .onnx file; default: `runs/export/<name>.onnx`, the name of the checkpoint folder (a run's
    `iter_*` checkpoint: `<run>_<iter>`), so that exporting a shipped checkpoint leaves data/ as shipped."""
    check: bool = True
    """Run the exported file with onnxruntime on 64 random observations and compare with the JAX policy
    (fails above 1e-4 max abs difference)."""
    check_count: int = 64
    """Observations of the check."""
    seed: int = 0
    """Seed of the check's observations."""

    def run(self) -> None:
        from wbm.export.onnx import ExportError, check_observations, compare_with_jax, export_onnx, resolve_source
        from wbm.fileio import check_output_file
        from wbm.rl.checkpoint import CheckpointError

        if self.check_count < 1:
            raise SystemExit(f"wbm export onnx: --check-count {self.check_count}, expected >= 1")
        try:
            source = resolve_source(self.checkpoint)
            out = check_output_file(self.out or default_onnx_path(source), (".onnx",))
            out = export_onnx(source, out)
        except (CheckpointError, ExportError) as err:
            raise SystemExit(f"wbm export onnx: {err}") from None
        print(f"wrote {out} (from {source})")
        if not self.check:
            return
        try:
            obs = check_observations(source, self.check_count, self.seed)
            diff = compare_with_jax(out, source, obs)
        except (CheckpointError, ExportError) as err:
            raise SystemExit(f"wbm export onnx --check: {err}") from None
        print(f"check: max |onnxruntime - jax| = {diff:.3g} over {len(obs)} observations (tolerance {CHECK_TOLERANCE:g})")
        if not diff <= CHECK_TOLERANCE:  # also catches NaN
            raise SystemExit(
                f"wbm export onnx --check: {out} disagrees with the JAX policy of {source}: "
                f"max abs diff {diff:.3g} > {CHECK_TOLERANCE:g}"
            )


@dataclasses.dataclass(frozen=True)
class ExportPolicy:
    """Write a policy-only copy of a checkpoint: what a shipped policy is (data/checkpoints/...).

    The copy holds config.json and policy.safetensors (no optimizer, no replay: it evaluates, views and
    exports to ONNX, but does not resume); by default its weights are stored as float16, half the file,
    widened to float32 on load. Judge the copy with `wbm eval` (a rounded weight may change a rollout);
    `--check` prints how far its deterministic actions move on random observations.
    """

    checkpoint: tyro.conf.Positional[pathlib.Path]
    """A checkpoint folder, a folder of iter_* checkpoints, or a run folder with checkpoints/ (its newest)."""
    out: pathlib.Path
    """The folder to write (replaced atomically if it exists)."""
    weights: Literal["float16", "float32"] = "float16"
    """How the actor's weights are stored (the normalizer statistics stay float32)."""
    check: bool = True
    """Compare the copy's deterministic actions with the source's on 64 random observations and print the
    largest difference (fails only on a non-finite action)."""

    def run(self) -> None:
        import numpy as np

        from wbm.export.onnx import check_observations, resolve_source
        from wbm.fileio import check_output_folder
        from wbm.rl.checkpoint import CheckpointError, load_policy, write_policy_copy

        try:
            source = resolve_source(self.checkpoint)
            check_output_folder(self.out)
            if self.out.resolve() == source.resolve():
                raise CheckpointError(f"{self.out}: is the source checkpoint itself; choose another --out")
            out = write_policy_copy(source, self.out, self.weights)
        except CheckpointError as err:
            raise SystemExit(f"wbm export policy: {err}") from None
        size = (out / "policy.safetensors").stat().st_size
        print(f"wrote {out} ({self.weights} weights, policy file {size / 1e6:.2f} MB; from {source})")
        if not self.check:
            return
        obs = check_observations(source, 64, 0)
        expected, got = np.asarray(load_policy(source)(obs)), np.asarray(load_policy(out)(obs))
        if not np.isfinite(got).all():
            raise SystemExit(f"wbm export policy --check: {out} gives non-finite actions")
        print(f"check: max |copy - source| action = {np.abs(got - expected).max():.3g} over {len(obs)} observations")
