"""ONNX export: the exported graph computes the JAX mean action (every activation, normalizer and clip),
for any batch size, carries the checkpoint's metadata, and refuses checkpoints it cannot read."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import subprocess
import sys

import jax
import numpy as np
import onnx
import pytest
from safetensors.numpy import load_file, save_file

from wbm.commands.export import ExportOnnx
from wbm.export.onnx import (
    INPUT,
    OUTPUT,
    build_model,
    check_observations,
    compare_with_jax,
    export_onnx,
    onnx_session,
)
from wbm.rl.checkpoint import POLICY_FILE, CheckpointError, checkpoint_name, load_policy, save_checkpoint
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.networks import ACTIVATIONS
from wbm.rl.normalizer import RunningStats
from wbm.rl.ppo import init_train_state
from wbm.rl.toy import PointMass

TRACKER_META = {
    "tracker": {
        "format": "wbm.tracker",
        "version": 1,
        "joint_names": ["a_joint", "b_joint"],
        "default_joint_pos": [0.1, -0.2],
        "action_scale": [0.25, 0.5],
        "future_steps": [1, 2],
        "ctrl_dt": 0.02,
    },
    "task": "point_mass",
}


def make_checkpoint(path, activation="elu", normalize_obs=True, obs_clip=3.0, seed=0, metadata=None):
    """A real PointMass checkpoint (policy obs 4, critic obs 6, action 2) with O(1) actions and skewed obs stats."""
    config = PPOConfig(
        num_envs=2,
        num_steps=4,
        num_minibatches=2,
        normalize_obs=normalize_obs,
        obs_clip=obs_clip,
        network=NetworkConfig(actor_hidden=(16, 8), critic_hidden=(8,), activation=activation, init_std=0.7),
    )
    env = PointMass()
    ts = init_train_state(config, env, jax.random.PRNGKey(seed))
    rng = np.random.default_rng(seed)
    # The fresh head has gain 0.01 and zero biases: redraw every actor tensor so actions are O(1).
    actor = tuple(
        {"w": rng.normal(0, 1.5 / np.sqrt(layer["w"].shape[0]), layer["w"].shape).astype(np.float32),
         "b": rng.normal(0, 0.5, layer["b"].shape).astype(np.float32)}
        for layer in ts.params.actor
    )
    normalizer = {
        group: RunningStats(
            mean=rng.normal(0, 2.0, s.mean.shape).astype(np.float32),
            var=rng.uniform(1e-3, 9.0, s.var.shape).astype(np.float32),
            count=np.float32(1234.0),
        )
        for group, s in ts.normalizer.items()
    }
    ts = dataclasses.replace(ts, params=dataclasses.replace(ts.params, actor=actor), normalizer=normalizer)
    return save_checkpoint(
        path, config, ts, obs_sizes={"policy": 4, "critic": 6}, action_size=env.action_size,
        metadata=TRACKER_META if metadata is None else metadata, include_env_state=False,
    )


def run_onnx(path, obs):
    (action,) = onnx_session(path).run([OUTPUT], {INPUT: np.asarray(obs, np.float32)})
    return action


@pytest.mark.parametrize("activation", sorted(ACTIVATIONS))
def test_onnx_matches_jax_mean_action_for_every_activation(tmp_path, activation):
    ckpt = make_checkpoint(tmp_path / checkpoint_name(3), activation=activation)
    out = export_onnx(ckpt)
    assert out == ckpt / "policy.onnx"
    obs = check_observations(ckpt, 64, seed=1)
    expected = np.asarray(load_policy(ckpt)(obs))
    got = run_onnx(out, obs)
    assert np.abs(expected).max() > 0.3, "the test policy should give O(1) actions"
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)
    # The observations reach past the clip (else the Clip node would go untested).
    stats = load_policy(ckpt).checkpoint.normalizer["policy"]
    z = (obs - stats.mean) / np.sqrt(stats.var + 1e-4)
    assert (np.abs(z) > 3.0).any() and (np.abs(z) < 3.0).any()


def test_clip_and_normalizer_are_in_the_graph(tmp_path):
    """Clipped obs give the action of the clip value; without normalization the graph is the bare MLP."""
    ckpt = make_checkpoint(tmp_path / "clip", obs_clip=2.0)
    out = export_onnx(ckpt)
    stats = load_policy(ckpt).checkpoint.normalizer["policy"]
    std = np.sqrt(stats.var + 1e-4)
    at_clip = stats.mean + 2.0 * std * np.array([[1, -1, 1, -1]])
    beyond = stats.mean + 50.0 * std * np.array([[1, -1, 1, -1]])
    np.testing.assert_allclose(run_onnx(out, beyond), run_onnx(out, at_clip), atol=1e-6)

    for name, kwargs in {"raw": dict(normalize_obs=False), "noclip": dict(obs_clip=0.0)}.items():
        ckpt = make_checkpoint(tmp_path / name, **kwargs)
        out = export_onnx(ckpt)
        ops = {n.op_type for n in onnx.load(out).graph.node}
        assert ("Clip" in ops) is False
        assert ("Sub" in ops) is (name == "noclip")
        obs = check_observations(ckpt, 64, seed=2)
        np.testing.assert_allclose(run_onnx(out, obs), np.asarray(load_policy(ckpt)(obs)), atol=1e-5, rtol=0)


def test_dynamic_batch_sizes(tmp_path):
    ckpt = make_checkpoint(tmp_path / "ckpt", activation="tanh")
    out = export_onnx(ckpt, tmp_path / "nested" / "p.onnx")
    session = onnx_session(out)
    shape = session.get_inputs()[0].shape
    assert shape[0] == "batch" and shape[1] == 4 and session.get_outputs()[0].shape[1] == 2
    obs = check_observations(ckpt, 7, seed=3)
    full = run_onnx(out, obs)
    assert full.shape == (7, 2)
    one = run_onnx(out, obs[:1])
    assert one.shape == (1, 2)
    np.testing.assert_allclose(one, full[:1], atol=1e-6)
    np.testing.assert_allclose(full, np.asarray(load_policy(ckpt)(obs)), atol=1e-5, rtol=0)


def test_metadata_travels_with_the_model(tmp_path):
    ckpt = make_checkpoint(tmp_path / checkpoint_name(3), activation="silu")
    out = export_onnx(ckpt)
    model = onnx.load(out)
    assert [(o.domain, o.version) for o in model.opset_import] == [("", 17)]
    meta = onnx_session(out).get_modelmeta().custom_metadata_map
    assert meta["format"] == "wbm.export.onnx"
    assert meta["wbm_version"] == __import__("wbm").__version__
    assert meta["checkpoint"] == str(ckpt)
    assert (meta["obs_size"], meta["action_size"], meta["activation"]) == ("4", "2", "silu")
    assert json.loads(meta["actor_hidden"]) == [16, 8]
    assert float(meta["obs_clip"]) == 3.0 and json.loads(meta["normalize_obs"]) is True
    assert json.loads(meta["metadata"]) == TRACKER_META
    assert json.loads(meta["joint_names"]) == ["a_joint", "b_joint"]
    assert json.loads(meta["action_scale"]) == [0.25, 0.5]
    assert json.loads(meta["default_joint_pos"]) == [0.1, -0.2]
    assert "action_scale" in meta["action_meaning"]

    residual = make_checkpoint(tmp_path / "res", metadata={"action_layout": {"wrist": [0, 2]}})
    meta = onnx_session(export_onnx(residual)).get_modelmeta().custom_metadata_map
    assert json.loads(meta["action_layout"]) == {"wrist": [0, 2]} and "joint_names" not in meta


def drop_tensor(ckpt, name):
    tensors = load_file(str(ckpt / POLICY_FILE))
    del tensors[name]
    save_file(tensors, str(ckpt / POLICY_FILE))


@pytest.mark.parametrize("name", ["params/actor/1/w", "params/actor/2/b", "normalizer/policy/var"])
def test_missing_tensor_is_named_and_nothing_is_written(tmp_path, name):
    ckpt = make_checkpoint(tmp_path / "ckpt")
    drop_tensor(ckpt, name)
    with pytest.raises(CheckpointError, match=rf"{POLICY_FILE}: tensor '{name}' is missing"):
        export_onnx(ckpt)
    assert not [p.name for p in ckpt.iterdir() if "onnx" in p.name]


def test_wrong_shape_and_extra_layer_are_refused(tmp_path):
    ckpt = make_checkpoint(tmp_path / "ckpt")
    tensors = load_file(str(ckpt / POLICY_FILE))
    tensors["params/actor/0/w"] = tensors["params/actor/0/w"][:3]
    save_file(tensors, str(ckpt / POLICY_FILE))
    with pytest.raises(CheckpointError, match=r"'params/actor/0/w' is float32\[3, 16\]; expected float32\[4, 16\]"):
        build_model(ckpt)

    ckpt = make_checkpoint(tmp_path / "ckpt2")
    tensors = load_file(str(ckpt / POLICY_FILE))
    tensors["params/actor/3/w"] = np.zeros((2, 2), np.float32)
    save_file(tensors, str(ckpt / POLICY_FILE))
    with pytest.raises(CheckpointError, match=r"'params/actor/3/w' exists but config.json describes 3 actor layers"):
        build_model(ckpt)


def test_critic_tensors_are_not_needed(tmp_path):
    ckpt = make_checkpoint(tmp_path / "ckpt")
    drop_tensor(ckpt, "params/critic/0/w")
    drop_tensor(ckpt, "normalizer/critic/mean")
    build_model(ckpt)


def test_command_resolves_a_run_folder_and_checks(tmp_path, capsys, monkeypatch):
    """The default output is under runs/export/ (named after the run and checkpoint), never in the checkpoint."""
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    make_checkpoint(run / "checkpoints" / checkpoint_name(1), seed=1)
    newest = make_checkpoint(run / "checkpoints" / checkpoint_name(5), seed=5)
    ExportOnnx(checkpoint=run).run()
    printed = capsys.readouterr().out
    onnx = pathlib.Path("runs/export") / f"run_{checkpoint_name(5)}.onnx"
    assert f"wrote {onnx}" in printed and not (newest / "policy.onnx").exists()
    diff = float(printed.split("max |onnxruntime - jax| = ")[1].split()[0])
    assert diff < 1e-5
    obs = check_observations(newest, 64)
    assert compare_with_jax(tmp_path / onnx, newest, obs) == pytest.approx(diff, abs=1e-7)

    ExportOnnx(checkpoint=run / "checkpoints", out=tmp_path / "x.onnx", check=False).run()  # overwrite-safe, no check
    assert "check:" not in capsys.readouterr().out and (tmp_path / "x.onnx").is_file()

    with pytest.raises(SystemExit, match=r"nope: not found"):
        ExportOnnx(checkpoint=tmp_path / "nope").run()


def test_check_fails_on_a_wrong_export(tmp_path, monkeypatch):
    """A graph whose head bias is off by 1e-3 must fail --check (and the file it wrote stays for inspection)."""
    import wbm.export.onnx as export

    monkeypatch.chdir(tmp_path)  # the default output, runs/export/ckpt.onnx

    real = export.build_model

    def off_by_a_little(path):
        model = real(path)
        init = next(t for t in model.graph.initializer if t.name == "actor/2/b")
        value = onnx.numpy_helper.to_array(init) + np.float32(1e-3)
        init.CopyFrom(onnx.numpy_helper.from_array(value, init.name))
        return model

    monkeypatch.setattr(export, "build_model", off_by_a_little)
    ckpt = make_checkpoint(tmp_path / "ckpt")
    with pytest.raises(SystemExit, match=r"disagrees with the JAX policy .* max abs diff 0.001 > 0.0001"):
        ExportOnnx(checkpoint=ckpt).run()


def test_package_imports_without_onnx_or_jax():
    code = (
        "import sys, wbm.export, wbm.commands.export; "
        "bad = [m for m in ('onnx', 'onnxruntime', 'jax') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def make_flashsac_checkpoint(path, seed=0, batch_norm=True):
    """A PointMass FlashSAC checkpoint whose BatchNorm statistics and norm affines are far from the identity
    (with `batch_norm` False the networks ignore them: the export must too)."""
    from wbm.rl.flashsac import init_train_state as sac_init
    from wbm.rl.flashsac_config import FlashSACConfig, FlashSACNetworkConfig

    config = FlashSACConfig(
        num_envs=2, num_steps=1, buffer_capacity=16, learning_starts=8, batch_size=4, precision="fp32", action_scale=2.5,
        network=FlashSACNetworkConfig(actor_width=8, critic_width=8, num_atoms=11, batch_norm=batch_norm),
    )
    ts = sac_init(config, PointMass(), jax.random.PRNGKey(seed))
    rng = np.random.default_rng(seed)

    def skew(tree, scale):
        return jax.tree_util.tree_map(lambda x: (np.asarray(x) + rng.normal(0, scale, x.shape)).astype(np.float32), tree)

    actor = ts.params.actor
    trunk = dataclasses.replace(actor.trunk, in_scale=skew(actor.trunk.in_scale, 0.5), in_bias=skew(actor.trunk.in_bias, 0.5),
                                out_scale=skew(actor.trunk.out_scale, 0.3),
                                blocks=tuple(dict(b, **{k: skew(b[k], 0.3) for k in ("up_scale", "up_bias", "down_scale", "down_bias")})
                                             for b in actor.trunk.blocks))
    head = {"dir": actor.head["dir"], "gain": rng.normal(0, 0.4, actor.head["gain"].shape).astype(np.float32),
            "b": rng.normal(0, 0.3, actor.head["b"].shape).astype(np.float32)}
    stats = ts.normalizer.actor
    new_stats = dataclasses.replace(
        stats,
        inputs={"mean": rng.normal(0, 2.0, 4).astype(np.float32), "var": rng.uniform(0.05, 9.0, 4).astype(np.float32)},
        blocks=tuple({part: {"mean": rng.normal(0, 0.5, s[part]["mean"].shape).astype(np.float32),
                             "var": rng.uniform(0.2, 3.0, s[part]["var"].shape).astype(np.float32)} for part in ("up", "down")}
                     for s in stats.blocks),
    )
    ts = dataclasses.replace(
        ts,
        params=dataclasses.replace(ts.params, actor=dataclasses.replace(actor, trunk=trunk, head=head)),
        normalizer=dataclasses.replace(ts.normalizer, actor=new_stats),
    )
    return save_checkpoint(path, config, ts, obs_sizes={"policy": 4, "critic": 6}, action_size=2, metadata=TRACKER_META,
                           include_env_state=False)


@pytest.mark.parametrize("batch_norm", [True, False])
def test_flashsac_onnx_matches_the_jax_deterministic_actor(tmp_path, batch_norm):
    ckpt = make_flashsac_checkpoint(tmp_path / checkpoint_name(5), batch_norm=batch_norm)
    out = export_onnx(ckpt)
    ops = {n.op_type for n in onnx.load(out).graph.node}
    assert "BatchNormalization" not in ops and {"Tanh", "ReduceMean", "Relu"} <= ops  # BatchNorm folded
    obs = check_observations(ckpt, 64, seed=3)
    expected = np.asarray(load_policy(ckpt)(obs))
    got = run_onnx(out, obs)
    assert np.abs(expected).max() > 0.5 and np.abs(expected).max() <= 2.5
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)
    assert compare_with_jax(out, ckpt, obs) < 1e-5
    meta = onnx.load(out).metadata_props
    props = {p.key: p.value for p in meta}
    assert props["algo"] == "flashsac" and props["tanh_scale"] == "2.5"
    assert json.loads(props["joint_names"]) == ["a_joint", "b_joint"]
