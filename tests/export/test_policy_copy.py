"""Policy copies (`wbm export policy`, what data/checkpoints ships): float16 weights that load as the source's
rounded weights, float32 statistics kept exactly, the training state (and a PPO value function) left out, and clear
errors on bad headers."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from tests.export.test_onnx_export import make_checkpoint, make_flashsac_checkpoint, run_onnx
from wbm.commands.export import ExportPolicy
from wbm.export.onnx import check_observations, export_onnx
from wbm.rl.checkpoint import (
    CONFIG_FILE,
    POLICY_FILE,
    STATE_FILE,
    CheckpointError,
    checkpoint_name,
    load_checkpoint,
    load_policy,
    load_train_state,
    write_policy_copy,
)


@pytest.mark.parametrize("make", [make_checkpoint, make_flashsac_checkpoint], ids=["ppo", "flashsac"])
def test_a_float16_copy_loads_the_rounded_weights_and_acts_like_its_source(tmp_path, make):
    source = make(tmp_path / "run" / checkpoint_name(3))
    copy = write_policy_copy(source, tmp_path / "shipped")
    assert sorted(p.name for p in copy.iterdir()) == [CONFIG_FILE, POLICY_FILE]  # no training state
    header = json.loads((copy / CONFIG_FILE).read_text())
    assert header["policy_weights"] == "float16" and header["files"] == {"policy": POLICY_FILE}

    stored, original = load_file(str(copy / POLICY_FILE)), load_file(str(source / POLICY_FILE))
    if make is make_checkpoint:  # PPO: the value function is left out, and the header says so
        assert header["actor_only"] is True and any(k.startswith("params/critic/") for k in original)
        original = {k: v for k, v in original.items() if not k.startswith(("params/critic/", "normalizer/critic/"))}
    assert stored.keys() == original.keys()
    for name, value in stored.items():
        if name.startswith("params/"):
            assert value.dtype == np.float16
        else:  # the normalizer / BatchNorm statistics are copied exactly
            assert value.dtype == original[name].dtype and np.array_equal(value, original[name])

    loaded, before = load_checkpoint(copy), load_checkpoint(source)
    if make is make_checkpoint:
        assert loaded.params.critic is None and "critic" not in loaded.normalizer
        before = dataclasses.replace(before, params=dataclasses.replace(before.params, critic=None))
    assert len(_leaves(loaded.params)) == len(_leaves(before.params))
    for got, want in zip(_leaves(loaded.params), _leaves(before.params)):
        assert got.dtype == np.float32  # widened on load: the policy runs as it was trained
        np.testing.assert_array_equal(got, want.astype(np.float16).astype(np.float32))
    assert loaded.metadata == before.metadata and loaded.iteration == before.iteration

    obs = check_observations(source, 64, seed=1)
    expected, got = np.asarray(load_policy(source)(obs)), np.asarray(load_policy(copy)(obs))
    assert np.abs(expected).max() > 0.5
    assert 0.0 < np.abs(got - expected).max() < 2e-2  # rounded, not equal, and close
    np.testing.assert_allclose(run_onnx(export_onnx(copy, tmp_path / "copy.onnx"), obs), got, atol=1e-5, rtol=0)

    with pytest.raises(CheckpointError, match="policy-only"):
        load_train_state(copy, None)


def test_a_float32_copy_acts_exactly_like_its_source(tmp_path):
    source = make_checkpoint(tmp_path / checkpoint_name(1))
    copy = write_policy_copy(source, tmp_path / "copy", weights="float32")
    obs = check_observations(source, 16, seed=2)
    np.testing.assert_array_equal(np.asarray(load_policy(copy)(obs)), np.asarray(load_policy(source)(obs)))
    assert (source / STATE_FILE).is_file() and not (copy / STATE_FILE).exists()


def test_bad_policy_copies_give_clear_errors(tmp_path):
    source = make_checkpoint(tmp_path / checkpoint_name(1))
    with pytest.raises(CheckpointError, match="weights 'int8'"):
        write_policy_copy(source, tmp_path / "x", weights="int8")
    assert not (tmp_path / "x").exists()  # nothing half-written

    copy = write_policy_copy(source, tmp_path / "copy")
    header = json.loads((copy / CONFIG_FILE).read_text())
    (copy / CONFIG_FILE).write_text(json.dumps({**header, "policy_weights": "bfloat16"}))
    with pytest.raises(CheckpointError, match=r"config.json: policy_weights is 'bfloat16'"):
        load_checkpoint(copy)

    # a header that promises float16 over a float32 file (e.g. a policy file copied over by hand)
    (copy / CONFIG_FILE).write_text(json.dumps(header))
    save_file(load_file(str(source / POLICY_FILE)), str(copy / POLICY_FILE))
    with pytest.raises(CheckpointError, match="is float32; its config.json says float16 weights"):
        load_checkpoint(copy)

    huge = make_checkpoint(tmp_path / "huge" / checkpoint_name(1))
    tensors = load_file(str(huge / POLICY_FILE))
    name = next(k for k in tensors if k.startswith("params/"))
    tensors[name] = np.full_like(tensors[name], 1e6)
    save_file(tensors, str(huge / POLICY_FILE))
    with pytest.raises(CheckpointError, match=f"{name}' reaches 1e\\+06, beyond float16"):
        write_policy_copy(huge, tmp_path / "y")


def test_the_command_writes_the_copy_and_refuses_to_overwrite_its_source(tmp_path, capsys):
    source = make_checkpoint(tmp_path / "run" / "checkpoints" / checkpoint_name(2))
    ExportPolicy(checkpoint=tmp_path / "run", out=tmp_path / "shipped").run()
    printed = capsys.readouterr().out
    assert "float16 weights" in printed and "check: max |copy - source| action = " in printed
    header = json.loads((tmp_path / "shipped" / CONFIG_FILE).read_text())
    assert header["copied_from"] == str(source)  # the run folder resolved to its newest checkpoint
    with pytest.raises(SystemExit, match="is the source checkpoint itself"):
        ExportPolicy(checkpoint=source, out=source).run()


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]
