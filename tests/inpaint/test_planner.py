"""The planner: masks, determinism, batching, chunk blending, demos; quality bounds on the shipped model."""

import dataclasses

import numpy as np
import torch
from inpaint_data import MOTIONS, REPO

from robots.g1_dex3 import constants as c
from wbm.inpaint.features import FEATURE_DIM, feature_slice
from wbm.inpaint.geometry import matrix_to_rot6d
from wbm.inpaint.planner import InpaintPlanner, blend_chunks, planner_config
from wbm.motion.format import load_motion, validate_motion
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import body_joint_limits, motion_metrics
from wbm.motion.support import foot_sole_points_w


def _clip_targets(name: str):
    motion = load_motion(MOTIONS / f"{name}.npz")
    pos, quat = body_poses(motion, c.WRIST_BODIES)
    return motion, pos, quat


def _lowest_sole(motion):
    pos, quat = body_poses(motion, c.FOOT_BODIES)
    return foot_sole_points_w(pos, quat)[..., 2].min(axis=(1, 2))  # (T,)


def _assert_valid(motion, limits_tol=1e-6):
    validate_motion(motion)
    lo, hi = body_joint_limits()
    assert np.all(motion.joint_pos >= lo - limits_tol) and np.all(motion.joint_pos <= hi + limits_tol)
    np.testing.assert_allclose(_lowest_sole(motion), 0.0, atol=1e-4)  # feet on the ground (contacts predicted)


# -- structure (tiny model) ---------------------------------------------------


def test_fully_masked_input_still_yields_valid_motion(tiny_run):
    model, _, _ = tiny_run
    _, pos, quat = _clip_targets("0001_lift")
    known = np.zeros(pos.shape[:2], dtype=bool)
    garbage = np.full_like(pos, 1e3)  # unknown targets are ignored whatever their value
    motion = InpaintPlanner(model).plan_batch(garbage[None], quat[None], known[None])[0]
    assert motion.num_frames == pos.shape[0] and motion.hand_joint_pos.shape == (pos.shape[0], 14)
    _assert_valid(motion)


def test_output_is_deterministic_and_batching_matches_single_calls(tiny_run):
    model, _, _ = tiny_run
    _, pos, quat = _clip_targets("0001_lift")
    _, pos2, quat2 = _clip_targets("0000_reach")
    T = min(len(pos), len(pos2))
    planner = InpaintPlanner(model, planner_config(decode_steps=4))
    a = planner.plan_batch(pos[None, :T], quat[None, :T])[0]
    b = planner.plan_batch(pos[None, :T], quat[None, :T])[0]
    np.testing.assert_array_equal(a.joint_pos, b.joint_pos)
    both = planner.plan_batch(np.stack([pos[:T], pos2[:T]]), np.stack([quat[:T], quat2[:T]]))
    np.testing.assert_allclose(both[0].joint_pos, a.joint_pos, atol=1e-4)
    np.testing.assert_allclose(both[0].root_pos, a.root_pos, atol=1e-4)
    # Sampling: the seed fixes the draw.
    s = [InpaintPlanner(model, planner_config(temperature=1.0, seed=k)).plan_batch(pos[None, :T], quat[None, :T])[0] for k in (3, 3, 4)]
    np.testing.assert_array_equal(s[0].joint_pos, s[1].joint_pos)
    assert np.abs(s[0].joint_pos - s[2].joint_pos).max() > 1e-4


def test_iterative_decoding_fills_every_token(tiny_run):
    model, _, _ = tiny_run
    planner = InpaintPlanner(model, planner_config(decode_steps=5))
    N, L = 3, 10
    ctx = torch.randn(N, 4, FEATURE_DIM + 5)
    cond = torch.randn(N, 4 * L, 2, 9)
    known = torch.rand(N, 4 * L, 2) > 0.5
    tokens = planner.decode_tokens(ctx, cond, known, L, None)
    assert tokens.shape == (N, L, model.pose.num_heads)
    assert bool((tokens < model.pose.mask_id).all()) and bool((tokens >= 0).all())
    one = InpaintPlanner(model, planner_config(decode_steps=1)).decode_tokens(ctx, cond, known, L, None)
    full = torch.full((N, L, model.pose.num_heads), model.pose.mask_id)
    torch.testing.assert_close(one, model.pose(ctx, cond, known, full).argmax(-1))  # 1 step = argmax


def test_blend_chunks_crossfades_joints_and_slerps_the_heading():
    N, O = 2, 5
    f_old, f_new = torch.zeros(N, O, FEATURE_DIM), torch.zeros(N, O, FEATURE_DIM)
    tilt = feature_slice("root_tilt")
    f_old[..., tilt] = f_new[..., tilt] = matrix_to_rot6d(torch.eye(3))
    jp = feature_slice("joint_pos")
    f_new[..., jp] = 1.0
    r_old = torch.zeros(N, O, 4)
    r_new = torch.zeros(N, O, 4)
    r_new[..., 3] = 1.0  # heading 1 rad
    r_new[..., 0] = 0.3
    w = torch.arange(1, O + 1) / (O + 1)
    f, r = blend_chunks(f_old, r_old, f_new, r_new, w)
    torch.testing.assert_close(f[..., jp], w[None, :, None].expand(N, O, jp.stop - jp.start))
    torch.testing.assert_close(r[..., 3], w[None].expand(N, O), atol=1e-5, rtol=0)  # slerp about z = linear heading
    torch.testing.assert_close(r[..., 0], 0.3 * w[None].expand(N, O))
    torch.testing.assert_close(f[..., tilt], f_old[..., tilt], atol=1e-5, rtol=0)  # the tilt stays level
    same, _ = blend_chunks(f_new, r_new, f_new, r_new, w)
    torch.testing.assert_close(same, f_new, atol=1e-5, rtol=0)


def test_inbetween_predicts_a_length_and_reaches_for_the_target(tiny_run):
    model, _, _ = tiny_run
    motion, pos, quat = _clip_targets("0000_reach")
    planner = InpaintPlanner(model)
    out, L = planner.inbetween(motion, pos[60], quat[60])
    assert model.cfg.min_tokens <= L <= model.cfg.max_tokens and out.num_frames == 4 * L
    _assert_valid(out)


def test_plan_from_demo_writes_a_plan_of_the_demo(tiny_run, tmp_path):
    from wbm.demo.format import load_demo
    from wbm.inpaint.planner import plan_from_demo
    from wbm.motion.plan import load_plan, save_plan

    model, _, _ = tiny_run
    demo_path = REPO / "data" / "demos" / "box_lift.npz"
    plan = plan_from_demo(demo_path, InpaintPlanner(model))
    demo = load_demo(demo_path)
    assert plan.planner == "inpaint" and plan.motion.num_frames == demo.num_frames
    assert plan.hand_reference == "dex3_ref"  # box_lift.dex3_ref.npz sits beside the demo
    save_plan(tmp_path / "p.npz", plan)
    back = load_plan(tmp_path / "p.npz")
    np.testing.assert_allclose(back.motion.joint_pos, plan.motion.joint_pos, atol=1e-6)
    assert back.planner_settings["decode_steps"] == 1


# -- quality (shipped checkpoint) ---------------------------------------------

HELD_OUT = ("0006_handover", "0148_lift")  # held out of training (wbm.motion.loaders.is_held_out at 0.1)


def test_held_out_names_are_held_out():
    from wbm.motion.loaders import is_held_out

    assert all(is_held_out(n, 0.1) for n in HELD_OUT)


def _max_foot_tilt_deg(motion) -> float:
    """Largest angle between a foot's z axis and the vertical over the motion (deg)."""
    from wbm import math as rot

    _, quat = body_poses(motion, c.FOOT_BODIES)
    up_z = rot.quat_rotate(quat, np.array([0.0, 0.0, 1.0]))[..., 2]
    return float(np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0))).max())


def test_shipped_model_tracks_fully_known_wrists(shipped_planner):
    """Bounds (held-out clips, every wrist known): mean wrist error < 3 cm with the arm
    refinement, < 8 cm from the model alone; the motion stays valid, with the COM outside
    the support polygon on under 5 % of the frames, and the planted feet level within 0.01 deg.
    (The decoder tilts 0148_lift's planted feet up to 5.0 deg, which lifts a heel or toe past the
    metric's 1 cm contact height: 14 % of its frames were unsupported before the planner levelled
    the feet. Both clips keep both feet planted throughout. Measured with the levelling: tilt
    < 1e-4 deg and no frame outside on both clips.)"""
    raw = InpaintPlanner(shipped_planner.model, planner_config(refine="none"))
    for name in HELD_OUT:
        motion, pos, quat = _clip_targets(name)
        out = shipped_planner.plan_batch(pos[None], quat[None], None, motion.hand_joint_pos[None])[0]
        _assert_valid(out)
        m = motion_metrics(out, pos, quat)
        assert m["wrist_pos_err_mean_m"] < 0.03, (name, m["wrist_pos_err_mean_m"])
        assert m["com_outside_frac"] < 0.05, (name, m["com_outside_frac"])
        assert _max_foot_tilt_deg(out) < 0.01, (name, _max_foot_tilt_deg(out))
        r = motion_metrics(raw.plan_batch(pos[None], quat[None])[0], pos, quat)
        assert r["wrist_pos_err_mean_m"] < 0.08, (name, r["wrist_pos_err_mean_m"])


def test_shipped_model_with_no_wrist_known_stands(shipped_planner):
    motion, pos, quat = _clip_targets("0006_handover")
    out = shipped_planner.plan_batch(pos[None], quat[None], np.zeros((1, len(pos), 2), dtype=bool))[0]
    _assert_valid(out)
    assert motion_metrics(out)["com_outside_frac"] == 0.0


def test_shipped_model_chunks_join_without_a_jump(shipped_planner):
    """Bound: over a 222-frame held-out clip (4 chunks), the largest frame-to-frame joint change at a chunk
    boundary is below 0.1 rad and below 3x the largest change inside the chunks."""
    motion, pos, quat = _clip_targets("0148_lift")
    cfg = shipped_planner.config
    out = InpaintPlanner(shipped_planner.model, dataclasses.replace(cfg, refine="none")).plan_batch(pos[None], quat[None])[0]
    step = np.abs(np.diff(out.joint_pos, axis=0)).max(axis=1)  # (T-1,) largest joint change per frame
    stride = 4 * (cfg.chunk_tokens - cfg.overlap_tokens)
    bounds = set()
    for s in range(stride, len(pos), stride):
        bounds |= {s - 1, s, s + 4 * cfg.overlap_tokens - 1, s + 4 * cfg.overlap_tokens}  # overlap ends
    bounds = sorted(b for b in bounds if b < len(step))
    inside = np.delete(step, bounds)
    assert step[bounds].max() < 0.1 and step[bounds].max() < 3.0 * inside.max(), (step[bounds].max(), inside.max())
