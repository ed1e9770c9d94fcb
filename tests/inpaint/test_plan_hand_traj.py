"""`wbm plan HAND_TRAJ` with the shipped hybrid planner: held-out library clips written as CSV plan to the wrist
error of planning the clip itself, the shipped example plans within 2 cm mean / 5 cm max, one hand with a
gap plans its given frames, and the viewer shows only the given targets."""

from __future__ import annotations

import numpy as np
import pytest
from inpaint_data import SHIPPED

from wbm.cli import main
from wbm.motion.hand_traj import HandTrajectory, hand_traj_from_motion, save_hand_traj_csv, targets_to_plan
from wbm.motion.kinematics import body_poses, stand_target_poses
from wbm.motion.plan import load_plan, plan_wrist_targets
from robots.g1_dex3 import constants as c

REPO = SHIPPED.parents[2]
EXAMPLE = REPO / "data" / "hand_traj" / "pour_wrists.csv"
CLIPS = ("0006_handover", "0023_carry")  # held-out (`wbm.motion.loaders.is_held_out` at 0.1), 188 and 178 frames


def test_held_out_clips_written_as_csv_plan_like_the_clip(shipped_planner, tmp_path):
    from wbm.inpaint.evaluate import evaluation_windows
    from wbm.motion.loaders import is_held_out, load_motion_any

    for name in CLIPS:
        assert is_held_out(name, 0.1)
        clip = load_motion_any(REPO / "data" / "motions" / f"{name}.npz")
        (w,) = evaluation_windows([name], [clip], window_frames=clip.num_frames)  # as `wbm eval plan`
        m = shipped_planner.plan_batch(w.target_pos[None], w.target_quat[None], None, w.hand_joint_pos[None])[0]
        err_clip = np.linalg.norm(body_poses(m, c.WRIST_BODIES)[0] - w.target_pos, axis=-1)
        csv = tmp_path / f"{name}.csv"
        save_hand_traj_csv(csv, hand_traj_from_motion(clip))
        targets, rp, rq, settings = targets_to_plan(csv, "hand_traj", fps=shipped_planner.fps)
        plan = plan_wrist_targets(targets, rp, rq, "inpaint", shipped_planner, source_path=str(csv), settings=settings)
        # placed from the hands, the robot stands where the clip's pelvis starts: the same targets
        assert plan.motion.num_frames == clip.num_frames and plan.target_known is None
        np.testing.assert_allclose(plan.target_pos, w.target_pos, atol=2e-5)
        assert plan.wrist_pos_err.mean() <= 0.02 and plan.wrist_pos_err.max() <= 0.05
        assert abs(plan.wrist_pos_err.mean() - err_clip.mean()) < 1e-3, (name, plan.wrist_pos_err.mean(), err_clip.mean())
        np.testing.assert_allclose(plan.motion.hand_joint_pos, clip.hand_joint_pos, atol=1e-5)


def test_wbm_plan_of_a_g1_clip_plans_its_wrists_in_its_own_frame(tmp_path, capsys):
    from wbm.inpaint.evaluate import evaluation_windows
    from wbm.motion.loaders import load_motion_any

    name = CLIPS[1]
    clip = load_motion_any(REPO / "data" / "motions" / f"{name}.npz")
    (w,) = evaluation_windows([name], [clip], window_frames=clip.num_frames)
    out = tmp_path / "clip.plan.npz"
    main(["plan", str(REPO / "data" / "motions" / f"{name}.npz"), "--out", str(out), "--checkpoint", str(SHIPPED)])
    plan = load_plan(out)
    assert plan.planner_settings["input"] == "motion" and "pelvis" in plan.planner_settings["placement"]
    np.testing.assert_allclose(plan.world_from_robot_pos, w.world_from_robot_pos, atol=1e-9)
    np.testing.assert_allclose(plan.target_pos, w.target_pos, atol=1e-5)
    assert plan.wrist_pos_err.mean() <= 0.02 and plan.wrist_pos_err.max() <= 0.05
    assert "0 unreachable frames" in capsys.readouterr().out


@pytest.fixture(scope="module")
def example_plan(tmp_path_factory):
    """(plan path, what `wbm plan` printed) of the shipped example trajectory."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("example") / "pour.plan.npz"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main(["plan", str(EXAMPLE), "--out", str(out), "--checkpoint", str(SHIPPED)])
    return out, buf.getvalue()


def test_the_shipped_example_plans_and_the_viewer_shows_only_given_targets(example_plan):
    from wbm.motion.hand_traj import load_hand_traj
    from wbm.viewer.scene_graph import build_scene_graph

    out, printed = example_plan
    assert "targets given on 168 (left) / 181 (right) frames" in printed and "0 unreachable frames" in printed
    plan = load_plan(out)
    traj = load_hand_traj(EXAMPLE)
    assert traj.wrist_frame == "mano" and plan.hand_reference == "given" and plan.motion.fps == 30.0
    lost = ~plan.target_known[:, 0]
    t = traj.time[0] + np.arange(plan.motion.num_frames) / 30.0
    # the grid frames between the samples around the 2.0-2.4 s dropout are unknown, the others known
    assert lost.sum() == 13 and t[lost].min() > 1.9 and t[lost].max() < 2.5 and plan.target_known[:, 1].all()
    known = plan.target_known
    assert plan.wrist_pos_err[known].mean() <= 0.02 and plan.wrist_pos_err[known].max() <= 0.05
    assert (plan.wrist_pos_err[~known] == 0).all()
    np.testing.assert_allclose(plan.motion.hand_joint_pos[0], np.nan_to_num(traj.hand_joint_pos[0]), atol=1e-5)

    (layer,) = build_scene_graph([out]).layers
    targets, wrists = layer.frames
    np.testing.assert_array_equal(targets.visible, plan.target_known)
    assert wrists.visible is None and "planned from" in layer.info and "demo" not in layer.info
    (trail,) = layer.skeletons  # every 2nd frame of 181 (at most 120 points a hand), one static frame
    assert trail.points_w.shape == (1, 2 * 91, 3)
    frames = np.r_[np.arange(0, 181, 2)]
    left = [(frames[a], frames[b]) for a, b in trail.bones if a < 91]
    right = [b for b in trail.bones if b[0] >= 91]
    assert len(right) == 90 and 0 < 90 - len(left) <= 8  # the right path whole, the left one cut at the dropout
    assert all(plan.target_known[a:b + 1, 0].all() for a, b in left)


def test_the_browser_viewer_hides_the_untracked_targets(example_plan):
    import socket

    from wbm.viewer.scene_graph import build_scene_graph
    from wbm.viewer.server import ViewerServer

    plan = load_plan(example_plan[0])
    lost = int(np.flatnonzero(~plan.target_known[:, 0])[0])
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    viewer = ViewerServer(build_scene_graph([example_plan[0]]), port=port, mesh_cell=0.01)
    try:
        (targets, wrists) = viewer._frame_nodes  # (pos, quat, scales, handle) of the plan's two frame tracks
        assert targets[2] is not None and wrists[2] is None
        for frame, shown in ((lost, [0.0, 1.0]), (0, [1.0, 1.0])):
            viewer.show_frame(frame)
            np.testing.assert_array_equal(targets[3].batched_scales, shown)
            np.testing.assert_allclose(targets[3].batched_positions, targets[0][frame], atol=1e-6)
    finally:
        viewer.close()


def test_the_offscreen_renderer_skips_the_untracked_targets(example_plan):
    from wbm.viewer.render import OffscreenRenderer
    from wbm.viewer.scene_graph import build_scene_graph

    plan = load_plan(example_plan[0])
    lost = int(np.flatnonzero(~plan.target_known[:, 0])[0])
    with OffscreenRenderer(build_scene_graph([example_plan[0]]), 64, 48, mesh_cell=0.02, shadows=False) as r:
        counts = {}
        for frame in (0, lost):
            r.render(frame)
            counts[frame] = r.scene.ngeom
    assert counts[0] - counts[lost] == 3  # the left target's three axis arrows


@pytest.mark.parametrize("planner", ["ik", "inpaint"])
def test_one_hand_with_a_gap_plans_its_given_frames(tmp_path, planner):
    p0, q0 = stand_target_poses()
    T = 61
    s = np.linspace(0.0, 1.0, T)
    pos = np.full((T, 2, 3), np.nan)
    quat = np.full((T, 2, 4), np.nan)
    pos[:, 0] = p0[0] + s[:, None] * np.array([0.12, 0.05, 0.10])  # the left hand reaches forward and up
    quat[:, 0] = q0[0]
    pos[25:35, 0], quat[25:35, 0] = np.nan, np.nan  # lost for 1/3 s
    path = tmp_path / "left.csv"
    save_hand_traj_csv(path, HandTrajectory(np.arange(T) / 30.0, pos, quat), sides=("left",))
    assert "right_wrist_x" not in path.read_text()
    out = tmp_path / "left.plan.npz"
    main(["plan", str(path), "--planner", planner, "--out", str(out), "--checkpoint", str(SHIPPED), "--robot-frame", "0", "0", "0"])
    plan = load_plan(out)
    known = plan.target_known
    assert not known[:, 1].any() and not known[25:35, 0].any() and known[:25, 0].all() and known[35:, 0].all()
    np.testing.assert_allclose(plan.world_from_robot_pos, 0.0)
    assert plan.wrist_pos_err[known].max() <= 0.02 and not plan.unreachable.any()
    # the unconstrained right hand's stored targets are where the robot put it
    achieved, _ = body_poses(plan.motion, c.WRIST_BODIES)
    np.testing.assert_allclose(plan.target_pos[:, 1], achieved[:, 1], atol=1e-5)
