"""Table-top synthetic programs: IK-feasible, placed like a demo, wrists where the demos put them."""

import math
import pathlib

import numpy as np
import pytest

from wbm import math as rot
from wbm.motion.kinematics import stand_target_poses
from wbm.motion.synth import (
    ALL_PROGRAMS,
    PROGRAM_FUNCS,
    PROGRAMS,
    TABLE_PROGRAMS,
    LEFT,
    RIGHT,
    _Track,
    clip_program,
    make_program,
    palm_normal,
    synth_config,
)

DEMOS = pathlib.Path(__file__).resolve().parents[2] / "data" / "demos"


def _track(program, seed):
    rest_pos, rest_quat = stand_target_poses()
    return PROGRAM_FUNCS[program](np.random.default_rng([seed, 7]), rest_pos, rest_quat), rest_pos, rest_quat


def _normals(quat):
    """Palm normals (T, 2, 3) of wrist orientations (T, 2, 4)."""
    return np.stack([np.stack([palm_normal(q[k], k) for k in (LEFT, RIGHT)]) for q in quat])


def test_table_clips_are_numbered_after_the_standing_ones():
    cfg = synth_config()
    assert [clip_program(i, cfg) for i in range(cfg.num_clips)] == [PROGRAMS[i % len(PROGRAMS)] for i in range(cfg.num_clips)]
    tail = [clip_program(cfg.num_clips + i, cfg) for i in range(len(TABLE_PROGRAMS) + 1)]
    assert tail == list(TABLE_PROGRAMS) + [TABLE_PROGRAMS[0]]
    with pytest.raises(IndexError):
        clip_program(cfg.num_clips + cfg.num_table_clips + cfg.num_coverage_clips, cfg)
    assert set(ALL_PROGRAMS) == set(PROGRAM_FUNCS)


def test_arc_segments_rotate_rigidly_about_their_pivot():
    # One wrist turned 90 deg about z around a pivot 0.2 m away: the rendered path keeps its
    # distance to the pivot (a chord would come within 0.2 cos 45 = 0.141 m of it).
    pos0 = np.array([[0.2, 0.0, 1.0], [0.0, -0.2, 1.0]])
    quat0 = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    tr = _Track([0.0], [pos0], [quat0], [np.zeros(14)])
    tr.add_arc(1.0, [LEFT], [0.0, 0.0, 1.0], [0.0, 0.0, math.pi / 2])
    pos, quat, _ = tr.render(30.0)
    np.testing.assert_allclose(np.linalg.norm(pos[:, LEFT] - [0.0, 0.0, 1.0], axis=-1), 0.2, atol=1e-12)
    np.testing.assert_allclose(pos[-1, LEFT], [0.0, 0.2, 1.0], atol=1e-12)
    np.testing.assert_allclose(pos[:, RIGHT], np.tile(pos0[RIGHT], (len(pos), 1)), atol=0)
    # The orientation turns with the position: fingers (x) stay radial.
    radial = (pos[:, LEFT] - [0.0, 0.0, 1.0]) / 0.2
    np.testing.assert_allclose(rot.quat_rotate(quat[:, LEFT], np.array([1.0, 0, 0])), radial, atol=1e-12)
    # The same track in another frame renders to the transformed path.
    turn = rot.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.7)
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(rot.quat_wxyz_to_xyzw(turn))
    moved = tr.transformed(r, np.array([1.0, -2.0, 0.5]))
    pos_m, _, _ = moved.render(30.0)
    np.testing.assert_allclose(pos_m, r.apply(pos.reshape(-1, 3)).reshape(pos.shape) + [1.0, -2.0, 0.5], atol=1e-12)


@pytest.mark.parametrize("program", TABLE_PROGRAMS)
def test_table_programs_start_standing_then_take_the_demo_ready_pose_facing_the_objects(program):
    for seed in range(3):
        tr, rest_pos, _ = _track(program, seed)
        np.testing.assert_allclose(tr.pos[0], rest_pos, atol=1e-12)
        np.testing.assert_allclose(tr.pos[1], rest_pos, atol=1e-12)  # held still first
        ready_pos, ready_quat = tr.pos[2], tr.quat[2]
        n = np.stack([palm_normal(ready_quat[k], k) for k in (LEFT, RIGHT)])
        fingers = np.stack([rot.quat_rotate(ready_quat[k], np.array([1.0, 0, 0])) for k in (LEFT, RIGHT)])
        idle = [k for k in (LEFT, RIGHT) if np.allclose(ready_pos[k], rest_pos[k])]  # pick_place may keep one at rest
        for k in set((LEFT, RIGHT)) - set(idle):
            assert n[k, 2] < -0.95, "ready pose: palm down"
            assert abs(fingers[k, 2]) < math.sin(math.radians(15)), "ready pose: forearm level"
            assert 0.88 < ready_pos[k, 2] < 1.12, "ready pose: 20-30 cm above a 0.70-0.80 m table"
        assert ready_pos[LEFT, 1] > ready_pos[RIGHT, 1]
        if not idle:
            # `robot_frame_from_demo` puts the robot's x axis through the ready wrists' midpoint.
            assert abs(ready_pos[:, 1].mean()) < 1e-9
            assert -0.12 < ready_pos[:, 0].mean() < 0.2


@pytest.mark.parametrize("program", TABLE_PROGRAMS)
def test_table_programs_grasp_at_table_height_in_front(program):
    seen_both_facing = False
    for seed in range(4):
        prog = make_program(program, np.random.default_rng([seed, 11]))
        n = _normals(prog.target_quat)  # (T, 2, 3)
        p = prog.target_pos
        # Some frame holds a wrist low in front with its palm sideways (a side grasp),
        # or palm down on a lid.
        low = (p[..., 2] < 0.95) & (p[..., 0] > 0.12) & (p[..., 0] < 0.45) & (np.abs(n[..., 2]) < 0.3)
        if program == "table_lid":
            low |= (p[..., 2] < 1.02) & (p[..., 0] > 0.05) & (n[..., 2] < -0.95)
        assert low.any(), f"{program} seed {seed}: no grasp-like wrist pose at table height"
        facing = np.sum(n[:, LEFT] * n[:, RIGHT], -1) < -0.9
        gap = np.linalg.norm(p[:, LEFT] - p[:, RIGHT], axis=-1)
        if program == "table_lift":
            assert facing.any(), "bimanual hold: palms face each other"
            assert 0.17 < gap[facing].min() and gap[facing].max() < 0.45  # a 16-30 cm box plus the palms
        seen_both_facing |= bool(facing.any())
    if program in ("table_lift", "table_handover"):
        assert seen_both_facing


def test_table_pour_and_lid_move_on_arcs_about_the_object():
    for seed in range(3):
        tr, _, _ = _track("table_pour", seed)
        arcs = [a for a in tr.arcs if a is not None]
        assert len(arcs) == 2 and len(arcs[0][2]) == 1
        np.testing.assert_allclose(arcs[0][1], -arcs[1][1], atol=1e-12)  # tilt, then back
        angle = np.linalg.norm(arcs[0][1])
        assert 1.0 - 1e-9 <= angle <= 1.7 + 1e-9
        assert 0.88 < arcs[0][0][2] < 1.1  # the pitcher is tilted 20-28 cm above the table
        assert abs(arcs[0][1][2]) < 1e-9 * angle  # about a horizontal axis
        tr, _, _ = _track("table_lid", seed)
        arcs = [(i, a) for i, a in enumerate(tr.arcs) if a is not None]
        assert len(arcs) == 2
        (i_open, (hinge, opening, sides)), _ = arcs
        k = sides[0]
        # Opened: fingers point down (the wrist pitched by the lid angle), the wrist above where it grasped.
        fingers = rot.quat_rotate(tr.quat[i_open + 1][k], np.array([1.0, 0, 0]))
        assert fingers[2] < -math.sin(0.8) + 1e-6
        assert tr.pos[i_open + 1][k, 2] > tr.pos[i_open][k, 2] + 0.1
        np.testing.assert_allclose(np.linalg.norm(tr.pos[i_open + 1][k] - hinge), np.linalg.norm(tr.pos[i_open][k] - hinge), atol=1e-12)
        assert abs(opening[2]) < 1e-9 and 0.8 - 1e-9 <= np.linalg.norm(opening) <= 1.35 + 1e-9


@pytest.mark.parametrize("program", TABLE_PROGRAMS)
def test_the_ik_accepts_table_programs(wbik, program):
    # The library keeps only clips tracked within 1 cm / 5 deg; the first draw should pass.
    prog = make_program(program, np.random.default_rng([0, 280 + TABLE_PROGRAMS.index(program), 0]))
    res = wbik.plan(prog.target_pos, prog.target_quat, prog.fps, hand_joint_pos=prog.hand_joint_pos)
    rep = res.report
    assert not rep.qp_failed.any()
    assert rep.pos_err.max() < 0.01 and rep.rot_err.max() < math.radians(5)
    assert rep.com_margin.min() > 0.0  # COM inside the support polygon


@pytest.mark.skipif(not (DEMOS / "box_lift.npz").is_file(), reason="needs the shipped demos")
def test_table_programs_cover_the_shipped_demos_wrist_poses():
    # Per hand, nearest neighbour over 10 draws of each table program of every demo frame's
    # robot-frame G1 wrist target (as `wbm plan` builds it from the Dex3 wrists), in a
    # pose distance: position (m) + 0.1 m x the chordal distance of the finger and palm axes.
    # Measured: means 1.2-5.0 cm, maxima 2.4-10.7 cm; the 280 standing clips (44k frames) leave
    # the bowl, mug and lid demos 6.7-17.3 cm away on average for one hand, 14-23 cm at worst.
    from wbm.demo.format import load_demo
    from wbm.demo.retarget import load_dex3_hand_reference
    from wbm.motion.plan import robot_frame_from_demo, world_to_robot

    def embed(p, q):  # (N, 3), (N, 4) -> (N, 9)
        return np.concatenate([p, 0.1 * rot.quat_rotate(q, np.array([1.0, 0, 0])), 0.1 * rot.quat_rotate(q, np.array([0, 1.0, 0]))], -1)

    progs = [make_program(name, np.random.default_rng([0, 280 + k + 5 * i, 0])) for k, name in enumerate(TABLE_PROGRAMS) for i in range(10)]
    P = np.concatenate([g.target_pos for g in progs])
    Q = np.concatenate([g.target_quat for g in progs])
    library = [embed(P[:, k], Q[:, k]) for k in (LEFT, RIGHT)]
    assert all(np.isfinite(x).all() for x in library)

    def nearest(lib, x):  # brute force (|x - l|^2 expanded) in row chunks; scipy's cKDTree segfaulted in CI
        lib_sq = (lib**2).sum(1)
        rows = [np.maximum((c**2).sum(1)[:, None] + lib_sq[None] - 2.0 * c @ lib.T, 0.0).min(1) for c in np.array_split(x, -(-len(x) // 512))]
        return np.sqrt(np.concatenate(rows))

    for name in ("box_lift", "bowl_handover", "mug_pick_place", "pour", "lid_open_close"):
        demo = load_demo(DEMOS / f"{name}.npz")
        _, (g1_pos_w, g1_quat_w) = load_dex3_hand_reference(DEMOS / f"{name}.dex3_ref.npz", demo.num_frames)
        robot_pos, robot_quat = robot_frame_from_demo(demo.wrist_pos, demo.object_pos)
        tp, tq = world_to_robot(g1_pos_w, g1_quat_w, robot_pos, robot_quat)
        for k in (LEFT, RIGHT):
            d = nearest(library[k], embed(np.asarray(tp[:, k]), np.asarray(tq[:, k])))
            assert d.mean() < 0.06 and d.max() < 0.12, f"{name} hand {k}: mean {d.mean():.3f}, max {d.max():.3f}"
