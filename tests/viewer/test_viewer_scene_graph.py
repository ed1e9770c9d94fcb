"""Scene graphs of demos, motions, plans, rollouts and hand references, without a browser."""

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from viewer_files import (BOX_HALF, box_demo, g1_rollout, sharpa_rollout, wave_motion, write_demo, write_motion, write_plan,
                          write_rollout)
from wbm.viewer import scene_graph as sg
from wbm.viewer.robot_geoms import robot_geoms, viewer_model


def _rot(quat_wxyz) -> Rotation:
    q = np.asarray(quat_wxyz, dtype=np.float64)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def _expected_geom_poses(motion, frame, root_pos=None, root_quat=None):
    """World pose of every drawn G1 geom from the mesh-free model's FK (wbm.motion.kinematics)
    composed with the geom's pose in its body (viewer model): `(G, 3)`, `(G, 3, 3)`."""
    import dataclasses

    from wbm.motion.kinematics import body_poses

    if root_pos is not None:
        motion = dataclasses.replace(motion, root_pos=root_pos, root_quat=root_quat)
    rg = robot_geoms("g1_dex3")
    model = viewer_model("g1_dex3")
    bpos, bquat = body_poses(motion, rg.body_names)  # (T, G, 3), (T, G, 4)
    R_body = _rot(bquat[frame]).as_matrix()
    gpos = model.geom_pos[rg.geom_ids]
    R_geom = _rot(model.geom_quat[rg.geom_ids]).as_matrix()
    return bpos[frame] + np.einsum("gij,gj->gi", R_body, gpos), R_body @ R_geom


def test_demo_nodes_and_contact_geometry(tmp_path):
    demo = box_demo(8)
    path = write_demo(tmp_path / "box.npz", 8)
    graph = sg.build_scene_graph([path], spacing=2.0)
    (layer,) = graph.layers
    roles = [m.role for m in layer.meshes]
    assert roles.count("object") == 1 and roles.count("table") == 5 and "robot" not in roles
    obj = next(m for m in layer.meshes if m.role == "object")
    np.testing.assert_allclose(obj.pos_w, demo.object_pos[:, 0], atol=1e-6)
    assert obj.geometry.shape == "box" and obj.geometry.size == BOX_HALF
    top = next(m for m in layer.meshes if m.name.endswith("table/top"))
    assert top.pos_w[0, 2] + top.geometry.size[2] == pytest.approx(0.75)  # table top at the demo's height
    (skel,) = layer.skeletons
    assert skel.points_w.shape == (8, 42, 3) and skel.bones.shape == (2 * 23, 2)
    assert set(map(tuple, skel.bones[:23])) == set(sg.MANO_BONES)
    (contacts,) = layer.contacts
    assert contacts.role == "human" and contacts.rgb == sg.HUMAN_RGB and contacts.mask.shape == (8, 4)
    # Slots (hand, part, slot) flattened: left slots 0, 1 on the +y face, right slot 2 on -y.
    for t in (2, 7):
        R = _rot(demo.object_quat[t, 0])
        for n, face in ((0, 1.0), (1, 1.0), (2, -1.0)):
            assert contacts.mask[t, n]
            local = R.inv().apply(contacts.pos_w[t, n] - demo.object_pos[t, 0])
            assert local[1] == pytest.approx(face * BOX_HALF[1], abs=1e-5)  # on the face
            np.testing.assert_allclose(contacts.normal_w[t, n], R.apply([0.0, -face, 0.0]), atol=1e-5)  # into the box
        assert not contacts.mask[t, 3]
    assert not contacts.mask[:2].any()
    np.testing.assert_array_equal(layer.metrics["contacts left"], [0, 0] + [2] * 6)
    np.testing.assert_array_equal(layer.metrics["contacts right"], [0, 0] + [1] * 6)
    assert layer.frames[0].pos_w.shape == (8, 2, 3)


def test_motion_robot_poses_match_forward_kinematics(tmp_path):
    motion = wave_motion(12)
    path = write_motion(tmp_path / "wave.npz", 12)
    graph = sg.build_scene_graph([path, path], spacing=2.0)
    first, second = graph.layers
    robot = [m for m in first.meshes if m.role == "robot"]
    assert len(robot) == len(robot_geoms("g1_dex3").geoms) == 49  # every visual mesh of the URDF
    assert all(m.geometry.shape == "mesh" for m in robot)
    for frame in (0, 6, 11):
        pos, R = _expected_geom_poses(motion, frame)
        got_pos = np.stack([m.pos_w[frame] for m in robot])
        got_R = _rot(np.stack([m.quat_w[frame] for m in robot])).as_matrix()
        np.testing.assert_allclose(got_pos, pos, atol=1e-5)
        np.testing.assert_allclose(got_R, R, atol=1e-5)
    # The arm moves; the second copy stands 2 m along +y.
    hand = next(i for i, m in enumerate(robot) if "right_hand_palm" in m.name)
    assert np.linalg.norm(robot[hand].pos_w[6] - robot[hand].pos_w[0]) > 0.2
    for a, b in zip(robot, [m for m in second.meshes if m.role == "robot"]):
        np.testing.assert_allclose(b.pos_w - a.pos_w, np.broadcast_to([0.0, 2.0, 0.0], a.pos_w.shape), atol=1e-9)
    lo, hi = graph.bounds()
    assert hi[1] - lo[1] > 2.0 and hi[2] > 1.0


def test_plan_in_the_demo_world(tmp_path):
    demo_path = write_demo(tmp_path / "box.npz", 8)
    plan = write_plan(tmp_path / "box.plan.npz", str(demo_path), 8, yaw=math.pi / 2)
    (layer,) = sg.build_scene_graph([tmp_path / "box.plan.npz"]).layers
    assert layer.kind == "plan"
    # Robot frame -> world by hand: a 90 deg yaw takes (x, y) to (-y, x), then + (0.1, -0.2, 0).
    m = plan.motion
    root_w = np.stack([0.1 - m.root_pos[:, 1], -0.2 + m.root_pos[:, 0], m.root_pos[:, 2]], axis=1)
    root_q = np.tile([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], (8, 1))
    robot = [t for t in layer.meshes if t.role == "robot"]
    pos, R = _expected_geom_poses(m, 5, root_w, root_q)
    np.testing.assert_allclose(np.stack([t.pos_w[5] for t in robot]), pos, atol=1e-5)
    targets = next(f for f in layer.frames if f.role == "wrist_target")
    tp = plan.target_pos
    np.testing.assert_allclose(targets.pos_w[..., 0], 0.1 - tp[..., 1], atol=1e-5)
    np.testing.assert_allclose(targets.pos_w[..., 1], -0.2 + tp[..., 0], atol=1e-5)
    wrists = next(f for f in layer.frames if f.role == "wrist")
    assert wrists.pos_w.shape == (8, 2, 3)
    np.testing.assert_allclose(layer.metrics["wrist pos err left (mm)"], 1e3 * plan.wrist_pos_err[:, 0], rtol=1e-5)
    np.testing.assert_array_equal(layer.metrics["unreachable"], np.arange(8) == 3)
    assert [t.role for t in layer.meshes].count("object") == 1 and layer.skeletons  # the demo was found
    # Without its demo the plan still shows, and says why the objects are missing.
    write_plan(tmp_path / "lost.plan.npz", str(tmp_path / "gone.npz"), 8)
    (lost,) = sg.build_scene_graph([tmp_path / "lost.plan.npz"]).layers
    assert "not found" in lost.info["demo"] and not [t for t in lost.meshes if t.role == "object"]


def test_rollout_episodes_side_by_side(tmp_path):
    r = g1_rollout(episodes=2, num_frames=5)
    path = write_rollout(tmp_path / "roll.npz", r)
    graph = sg.build_scene_graph([path], spacing=1.5)
    assert [layer.label for layer in graph.layers] == ["roll.npz · episode 0", "roll.npz · episode 1"]
    e0, e1 = graph.layers
    np.testing.assert_allclose(e1.offset_w, [0.0, 1.5, 0.0])
    for e, layer in enumerate(graph.layers):
        roles = [t.role for t in layer.meshes]
        assert roles.count("robot") == 49 and roles.count("robot_ref") == 49
        assert roles.count("object") == 1 and roles.count("object_ref") == 1 and roles.count("table") == 5
        ref = next(t for t in layer.meshes if t.role == "object_ref")
        assert ref.opacity == sg.REF_OPACITY < 1.0
        np.testing.assert_allclose(ref.pos_w, r.ref_object_pos[e, :, 0] + layer.offset_w, atol=1e-6)
        np.testing.assert_allclose(layer.metrics["cws_reward"], r.metrics["cws_reward"][e], atol=1e-6)
        (c,) = layer.contacts
        assert c.role == "robot" and c.rgb == sg.ROBOT_RGB and c.mask.shape == (5, 6)
        assert c.mask.sum() == 3 * 2
        np.testing.assert_allclose(c.pos_w[2, 0], r.contact_pos_w[e, 2, 0, 0, 0] + layer.offset_w, atol=1e-6)
    # Episode 1's pelvis is 1 cm higher than episode 0's (besides the 1.5 m offset).
    p0 = next(t for t in e0.meshes if t.role == "robot").pos_w
    p1 = next(t for t in e1.meshes if t.role == "robot").pos_w
    np.testing.assert_allclose(p1 - p0, np.broadcast_to([0.0, 1.5, 0.01], p0.shape), atol=1e-5)


def test_sharpa_rollout_palms_follow_their_bases(tmp_path):
    from robots.sharpa import constants as sc

    r = sharpa_rollout(episodes=1, num_frames=3)
    T, base_pos, base_quat = r.num_frames, r.base_pos, r.base_quat
    (layer,) = sg.build_scene_graph([write_rollout(tmp_path / "s.npz", r)]).layers
    rg = robot_geoms("sharpa_bimanual")
    assert {g.shape for g in rg.geoms} <= {"capsule", "sphere", "box"}  # collision primitives: no meshes
    model = viewer_model("sharpa_bimanual")
    robot = [t for t in layer.meshes if t.role == "robot"]
    assert len(robot) == len(rg.geoms)
    for g, track in enumerate(robot):
        if rg.body_names[g] != sc.PALM_BODIES["right"]:
            continue
        gid = rg.geom_ids[g]
        for t in range(T):
            R = _rot(base_quat[0, t, 1])
            np.testing.assert_allclose(track.pos_w[t], base_pos[0, t, 1] + R.apply(model.geom_pos[gid]), atol=1e-6)


def test_hand_references_are_rooted_at_their_wrists(tmp_path):
    from wbm.demo.retarget import HandRef, ref_path, save_hand_ref

    demo = box_demo(8)
    demo_path = write_demo(tmp_path / "box.npz", 8)
    T = 8
    for robot, J, F, base_bodies in (
        ("sharpa", 22, 5, ("left_hand_C_MC", "right_hand_C_MC")),
        ("dex3", 7, 3, ("left_wrist_yaw_link", "right_wrist_yaw_link")),
    ):
        from wbm.demo.retarget import ROBOTS

        hands = ROBOTS[robot]()
        wrist_quat = np.tile(_rot_quat_wxyz(Rotation.from_euler("xyz", [0.4, -0.3, 1.0])), (T, 2, 1))
        ref = HandRef(
            robot=robot,
            fps=30.0,
            joint_names=(hands.joint_names["left"], hands.joint_names["right"]),
            wrist_pos=demo.wrist_pos,
            wrist_quat=wrist_quat,
            joint_pos=np.zeros((T, 2, J)),
            fingertip_pos=np.zeros((T, 2, F, 3)),
            fingertip_target=np.full((T, 2, F, 3), 0.002),
            wrist_target_pos=demo.wrist_pos,
            wrist_target_quat=wrist_quat,
            iterations=np.ones((T, 2), dtype=np.int32),
            wrist_push=np.zeros((T, 2, 3)),
            scale=1.0,
            canon_in_base=np.tile(np.eye(3), (2, 1, 1)),
            demo=str(demo_path),
        )
        save_hand_ref(ref, ref_path(demo_path, robot))
        model_name, _ = sg.HAND_REF_MODELS[robot]
        model = viewer_model(model_name)
        rg = robot_geoms(model_name)
        tracks = sg.hand_ref_tracks("/x", ref, np.zeros(3))
        # A geom on the base body sits at wrist pose * (its pose in the body); the Dex3
        # base frame is the body, the Sharpa wrist site is at the palm origin.
        on_base = [(g, t) for g, t in zip([int(t.name.split("/")[-1].split("_")[0]) for t in tracks], tracks) if rg.body_names[g] == base_bodies[1]]
        assert on_base
        R = _rot(wrist_quat[4, 1])
        for g, t in on_base:
            gid = rg.geom_ids[g]
            np.testing.assert_allclose(t.pos_w[4], demo.wrist_pos[4, 1] + R.apply(model.geom_pos[gid]), atol=1e-5)
            np.testing.assert_allclose(_rot(t.quat_w[4]).as_matrix(), (R * _rot(model.geom_quat[gid])).as_matrix(), atol=1e-5)
        if robot == "dex3":  # only the G1's hand subtrees: wrist_yaw, palm and 7 phalanx links per side
            links = {"wrist_yaw_link", "hand_palm_link"} | {f"hand_{f}_link" for f in ("thumb_0", "thumb_1", "thumb_2", "middle_0", "middle_1", "index_0", "index_1")}
            drawn = sorted(t.name.split("/")[-1].split("_", 1)[1] for t in tracks)
            assert drawn == sorted(f"{side}_{link}" for side in ("left", "right") for link in links)
    # Found beside the demo: one more layer each (dex3, then sharpa), spaced along y; or none.
    graph = sg.build_scene_graph([demo_path], spacing=1.0)
    assert [layer.kind for layer in graph.layers] == ["demo", "hand_ref", "hand_ref"]
    np.testing.assert_allclose([layer.offset_w[1] for layer in graph.layers], [0.0, 1.0, 2.0])
    ref_layer = graph.layers[2]
    assert [t.role for t in ref_layer.meshes].count("object") == 1 and ref_layer.skeletons
    np.testing.assert_allclose(ref_layer.metrics["fingertip err left (mm)"], 1e3 * 0.002 * math.sqrt(3), rtol=1e-4)
    assert len(sg.build_scene_graph([demo_path], hand_refs=False).layers) == 1


def _rot_quat_wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()
    return np.array([q[3], q[0], q[1], q[2]])


def test_timeline_maps_layers_by_time(tmp_path):
    slow = write_motion(tmp_path / "a.npz", num_frames=60, fps=30.0)  # 1.967 s
    fast = write_motion(tmp_path / "b.npz", num_frames=26, fps=50.0)  # 0.5 s
    graph = sg.build_scene_graph([slow, fast])
    assert graph.fps == 50.0
    assert graph.num_frames == round(59 / 30 * 50) + 1 == 99
    assert graph.layer_frames(0) == [0, 0]
    assert graph.layer_frames(50) == [30, 25]  # t = 1 s: frame 30 of the 30 fps layer; the 0.5 s layer holds its last
    assert graph.layer_frames(98) == [59, 25]


def test_unreadable_files_name_file_and_field(tmp_path):
    np.savez(tmp_path / "nofmt.npz", x=np.zeros(3))
    with pytest.raises(sg.ViewerInputError, match=r"nofmt.npz: an npz whose field 'format' is missing, not a file wbm view shows"):
        sg.build_scene_graph([tmp_path / "nofmt.npz"])
    np.savez(tmp_path / "other.npz", format=np.asarray("wbm.checkpoint"))
    with pytest.raises(sg.ViewerInputError, match=r"other.npz: this is a file whose field 'format' is 'wbm.checkpoint', not a file wbm view shows"):
        sg.build_scene_graph([tmp_path / "other.npz"])
    np.savez(tmp_path / "objects.npz", format=np.array([{"a": 1}], dtype=object))
    with pytest.raises(sg.ViewerInputError, match="object array") as e:
        sg.build_scene_graph([tmp_path / "objects.npz"])
    assert "pickle" not in str(e.value)
    with pytest.raises(sg.ViewerInputError, match="no such file"):
        sg.build_scene_graph([tmp_path / "missing.npz"])
    with pytest.raises(sg.ViewerInputError, match="no files given"):
        sg.build_scene_graph([])


def test_viewer_model_hides_nothing_of_the_g1():
    """Every G1 link with a URDF visual is drawn once (bodies of the drawn meshes = links with meshes)."""
    model = viewer_model("g1_dex3")
    rg = robot_geoms("g1_dex3")
    mesh_bodies = {model.body(int(model.geom_bodyid[g])).name for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH}
    assert set(rg.body_names) == mesh_bodies and len(set(rg.body_names)) == len(rg.body_names)


def test_a_broken_hand_reference_beside_a_demo_is_reported_not_fatal(tmp_path):
    demo_path = write_demo(tmp_path / "box.npz", 8)
    np.savez(tmp_path / "box.sharpa_ref.npz", format=np.asarray("wbm.hand_ref"), version=np.asarray(1))
    (layer,) = sg.build_scene_graph([demo_path]).layers
    (why,) = layer.info["skipped hand references"]
    assert "box.sharpa_ref.npz" in why and "missing" in why
    with pytest.raises(ValueError, match="box.sharpa_ref.npz"):  # asked for by name, it is an error
        sg.build_scene_graph([tmp_path / "box.sharpa_ref.npz"])


def test_a_plans_footsteps_are_drawn_where_they_land_in_the_world(tmp_path):
    """Footprints (role "footstep") at each landing's sole centre, the robot frame moved into the world."""
    import dataclasses

    from wbm.motion.plan import load_plan, save_plan
    from wbm.motion.stepping import SOLE_CENTRE_X, Footstep

    demo_path = write_demo(tmp_path / "box.npz", 8)
    plan = write_plan(tmp_path / "box.plan.npz", str(demo_path), 8, yaw=math.pi / 2)
    steps = [Footstep(0, 0.05, 0.15, (0.0, 0.12, 0.0), (0.3, 0.12, 0.5), 0.05),
             Footstep(1, 0.17, 0.25, (0.0, -0.12, 0.0), (0.6, -0.1, 0.5), 0.05)]
    motion = dataclasses.replace(plan.motion, meta={**plan.motion.meta, "footsteps": [s.to_json() for s in steps]})
    save_plan(tmp_path / "walk.plan.npz", dataclasses.replace(plan, motion=motion))
    assert load_plan(tmp_path / "walk.plan.npz").motion.meta["footsteps"]
    (layer,) = sg.build_scene_graph([tmp_path / "walk.plan.npz"]).layers
    prints = [m for m in layer.meshes if m.role == "footstep"]
    assert len(prints) == 2 and prints[0].rgb != prints[1].rgb
    for m, s in zip(prints, steps):
        x, y, yaw = s.end
        cx, cy = x + SOLE_CENTRE_X * math.cos(yaw), y + SOLE_CENTRE_X * math.sin(yaw)
        # World = (0.1, -0.2, 0) + Rz(90 deg) (cx, cy): (-cy, cx); the footprint turned by 90 deg + yaw.
        np.testing.assert_allclose(m.pos_w[0], [0.1 - cy, -0.2 + cx, sg.FOOTPRINT_HALF[2]], atol=1e-9)
        np.testing.assert_allclose(abs(m.quat_w[0] @ [math.cos((math.pi / 2 + yaw) / 2), 0, 0, math.sin((math.pi / 2 + yaw) / 2)]), 1.0, atol=1e-9)
    # A plan without footsteps draws none.
    (plain,) = sg.build_scene_graph([tmp_path / "box.plan.npz"]).layers
    assert not [m for m in plain.meshes if m.role == "footstep"]
