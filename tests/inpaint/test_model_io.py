"""Checkpoint files: round trip, float16 shipping, torn and foreign checkpoints are refused."""

import json

import numpy as np
import pytest
import torch
from inpaint_data import MOTIONS

from wbm.inpaint.model import InpaintCheckpointError, load_inpaint_model, save_inpaint_model
from wbm.inpaint.planner import InpaintPlanner
from wbm.motion.format import load_motion
from wbm.motion.kinematics import body_poses
from robots.g1_dex3 import constants as c


def _targets(n=40):
    pos, quat = body_poses(load_motion(MOTIONS / "0001_lift.npz"), c.WRIST_BODIES)
    return pos[None, :n], quat[None, :n]


def test_save_load_round_trip_gives_the_same_model_and_plans(tiny_run, tmp_path):
    model, run_dir, _ = tiny_run
    save_inpaint_model(tmp_path / "ckpt", model, info={"note": "test"})
    loaded = load_inpaint_model(tmp_path / "ckpt")
    a, b = model.state_dict(), loaded.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    pos, quat = _targets()
    m1 = InpaintPlanner(model).plan_batch(pos, quat)[0]
    m2 = InpaintPlanner(loaded).plan_batch(pos, quat)[0]
    np.testing.assert_array_equal(m1.joint_pos, m2.joint_pos)
    np.testing.assert_array_equal(m1.root_pos, m2.root_pos)
    cfg = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert cfg["format"] == "wbm.inpaint" and cfg["info"] == {"note": "test"}
    assert cfg["num_parameters"]["total"] == sum(p.numel() for p in model.parameters())


def test_float16_checkpoint_is_half_the_size_and_plans_nearly_the_same(tiny_run, tmp_path):
    model, _, _ = tiny_run
    save_inpaint_model(tmp_path / "f32", model)
    save_inpaint_model(tmp_path / "f16", model, dtype=torch.float16)
    s32 = (tmp_path / "f32" / "model.safetensors").stat().st_size
    s16 = (tmp_path / "f16" / "model.safetensors").stat().st_size
    assert s16 < 0.6 * s32
    half = load_inpaint_model(tmp_path / "f16")
    assert next(half.parameters()).dtype == torch.float32  # loaded back to float32
    pos, quat = _targets()
    m1 = InpaintPlanner(model, device="cpu").plan_batch(pos, quat)[0]
    m2 = InpaintPlanner(half).plan_batch(pos, quat)[0]
    assert np.abs(m1.joint_pos - m2.joint_pos).mean() < 0.02  # rounding may flip a few codes, not the motion


def test_bad_checkpoints_are_refused_with_the_reason(tiny_run, tmp_path):
    model, _, _ = tiny_run
    with pytest.raises(InpaintCheckpointError, match="config.json: missing.*wbm train inpaint"):
        load_inpaint_model(tmp_path / "nothing")
    save_inpaint_model(tmp_path / "ckpt", model)
    weights = tmp_path / "ckpt" / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-10] ^= 0xFF  # a torn / edited tensor file
    weights.write_bytes(bytes(data))
    with pytest.raises(InpaintCheckpointError, match="SHA-256"):
        load_inpaint_model(tmp_path / "ckpt")
    save_inpaint_model(tmp_path / "other", model)
    cfg_path = tmp_path / "other" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["format"] = "wbm.rl.checkpoint"
    cfg_path.write_text(json.dumps(cfg))
    with pytest.raises(InpaintCheckpointError, match=r"this is a policy checkpoint \(format wbm.rl.checkpoint\), not an inpainting-planner checkpoint \(format wbm.inpaint\)"):
        load_inpaint_model(tmp_path / "other")
