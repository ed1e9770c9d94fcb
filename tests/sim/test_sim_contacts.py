"""Contact readout: expected points/normals in the part frame, static MJX gather == generic path,
the wrench support built from the readout == the one built by hand, the Warp path."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from robots.sharpa import constants as sc
from robots.sharpa import model as sm
from robots.sharpa import wrist_control as wc
from sim_scenes import BOX_HALF, finger_box_spec, squeeze_ctrl
from xla_effort import FAST_COMPILE
from wbm.geometry.spec import ObjectSpec, PartSpec
from wbm.math import quat_from_axis_angle
from wbm.rewards.wrench import primitive_wrenches, sample_basis, support
from wbm.sim import contacts as ct
from wbm.sim.scene import SceneSpec, compile_scene, part_body_name

TOY_HANDS = (("left_finger", "left_knuckle"), ("right_finger", "right_knuckle"))


def _squeezed_spheres(yaw=0.5, steps=600):
    model = finger_box_spec(yaw=yaw, finger_kp=500.0).compile()
    data = mujoco.MjData(model)
    data.ctrl[:] = squeeze_ctrl()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return model, data


def test_sphere_squeeze_points_and_normals_in_the_part_frame():
    model, data = _squeezed_spheres()
    layout = ct.build_contact_layout(model, TOY_HANDS, ("box",))
    r = ct.read_contacts_mjdata(layout, model, data)
    assert r.points_p.shape == (2, 1, 2, 3) and r.mask.shape == (2, 1, 2)
    np.testing.assert_array_equal(np.asarray(r.mask), [[[True, False]], [[True, False]]])  # knuckles never touch
    for h, sign in ((0, -1.0), (1, 1.0)):  # left finger at -x of the box, right at +x
        pen = -float(r.dist[h, 0, 0])
        assert 1e-4 < pen < 5e-3
        # MuJoCo's point is midway between the surfaces: half the penetration inside the face.
        np.testing.assert_allclose(np.asarray(r.points_p[h, 0, 0]), [sign * (BOX_HALF[0] - pen / 2), 0.0, 0.0], atol=2e-5)
        np.testing.assert_allclose(np.asarray(r.normals_p[h, 0, 0]), [-sign, 0.0, 0.0], atol=1e-5)  # into the box
        assert float(r.force[h, 0, 0]) > 0.5  # N: the 500 N/m servo presses ~1.6 N
    assert np.all(np.asarray(r.points_p[:, 0, 1]) == 0.0)  # masked slots are zeroed
    # Back to the world: MuJoCo's own contact positions and normals (robot -> object).
    bid = layout.part_body_id
    p_w, n_w = ct.contacts_to_world(r, data.xpos[bid], data.xquat[bid])
    order = {int(data.contact.geom[i][0]): i for i in range(data.ncon)}  # robot geom first here
    for h, tip in enumerate(("left_tip", "right_tip")):
        i = order[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, tip)]
        np.testing.assert_allclose(np.asarray(p_w[h, 0, 0]), data.contact.pos[i], atol=1e-6)
        np.testing.assert_allclose(np.asarray(n_w[h, 0, 0]), data.contact.frame[i][:3], atol=1e-6)


def _sharpa_pinch(press=0.002, steps=60):
    """A box pinched between the two index fingertips of the bimanual Sharpa (MuJoCo C, no gravity)."""
    half = (0.02, 0.006, 0.006)
    box = ObjectSpec("box", (PartSpec("body", "box", half, 0.05),))
    model = compile_scene(SceneSpec(robot="sharpa_bimanual", objects=(box,), object_poses=((0.3, 0.0, 0.3, 1, 0, 0, 0),)))
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    tip = 0.2004  # m, index fingertip ahead of the wrist along the hand's +z (open hand)
    quat = {
        "left": np.asarray(quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.pi / 2)),  # fingers -> +x
        "right": np.asarray(quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), -np.pi / 2)),  # fingers -> -x
    }
    start = {"left": [0.3 - half[0] - 0.01 - tip, 0.0303, 0.301], "right": [0.3 + half[0] + 0.01 + tip, -0.0303, 0.299]}
    target = {
        "left": np.array([0.3 - half[0] + press - tip, 0.0303, 0.301]),
        "right": np.array([0.3 + half[0] - press + tip, -0.0303, 0.299]),
    }
    for s in sc.SIDES:
        data.qpos[sm.wrist_qpos_slice(model, s)] = np.r_[start[s], quat[s]]
    mujoco.mj_forward(model, data)
    gains = wc.wrist_gains()
    inertia = {s: wc.wrist_inertia(model, s) for s in sc.SIDES}
    act = {s: sm.actuator_ids(model, sc.WRIST_ACTUATORS[s]) for s in sc.SIDES}
    for _ in range(steps):
        for s in sc.SIDES:
            p, q, v, w = wc.wrist_state(model, data, s)
            data.ctrl[act[s]] = wc.wrist_wrench_np(p, q, v, w, target[s], quat[s], inertia[s], gains)
        mujoco.mj_step(model, data)
    return model, data, box, half


def test_sharpa_fingertip_pinch_readout():
    model, data, box, half = _sharpa_pinch()
    part = part_body_name(box, box.root)
    layout = ct.build_contact_layout(model, (sc.CONTACT_LINKS["left"], sc.CONTACT_LINKS["right"]), (part,))
    r = ct.read_contacts_mjdata(layout, model, data)
    links = sc.CONTACT_LINKS["left"]
    dp = links.index("left_index_DP")
    assert r.mask.shape == (2, 1, len(links))
    np.testing.assert_array_equal(np.nonzero(np.asarray(r.mask))[2], [dp, dp])  # only the two index tips touch
    bid = layout.part_body_id[0]
    rot = data.xmat[bid].reshape(3, 3)
    for h, side, sign in ((0, "left", -1.0), (1, "right", 1.0)):
        pen = -float(r.dist[h, 0, dp])
        # The fingertip capsule's end cap: the contact lies on the face, over the cap's centre.
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_index_fingertip_collision")
        axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
        ends = data.geom_xpos[g] + np.outer([1.0, -1.0], axis * model.geom_size[g, 1])
        end = ends[np.argmin(np.linalg.norm(ends - data.xpos[bid], axis=1))]
        end_p = rot.T @ (end - data.xpos[bid])
        expected = np.array([sign * (half[0] - pen / 2), end_p[1], end_p[2]])
        np.testing.assert_allclose(np.asarray(r.points_p[h, 0, dp]), expected, atol=1e-4)
        np.testing.assert_allclose(np.asarray(r.normals_p[h, 0, dp]), [-sign, 0.0, 0.0], atol=1e-4)
        assert 1e-5 < pen < 3e-3 and float(r.force[h, 0, dp]) > 0.5


def _hand_support(basis, points, normals, mu, num_edges, rc):
    """Support of the wrench hull of point contacts, from scratch in numpy."""
    cols = []
    for p, n in zip(points, normals):
        n = n / np.linalg.norm(n)
        s = 1.0 if n[2] >= 0 else -1.0  # Duff et al. 2017 tangents, as the reward kernel documents
        a = -1.0 / (s + n[2])
        b = n[0] * n[1] * a
        t1 = np.array([1.0 + s * n[0] ** 2 * a, s * b, -s * n[0]])
        t2 = np.array([b, s + n[1] ** 2 * a, -n[1]])
        for e in range(num_edges):
            th = 2 * np.pi * e / num_edges
            f = (n + mu * (np.cos(th) * t1 + np.sin(th) * t2)) / np.sqrt(1 + mu * mu)
            cols.append(np.r_[f, np.cross(p, f) / rc])
        cols.append(np.r_[n, np.cross(p, n) / rc])
    w = np.asarray(cols)  # (M, 6)
    return np.maximum(0.0, (basis @ w.T).max(axis=1)) if len(cols) else np.zeros(basis.shape[0])


def test_wrench_support_from_readout_matches_hand_built():
    model, data, box, half = _sharpa_pinch()
    part = part_body_name(box, box.root)
    layout = ct.build_contact_layout(model, (sc.CONTACT_LINKS["left"], sc.CONTACT_LINKS["right"]), (part,))
    r = ct.read_contacts_mjdata(layout, model, data)
    rc = box.root.bounding_radius()
    mu, num_edges = 0.1, 8
    basis = np.asarray(sample_basis(jax.random.PRNGKey(0), 512, rc), np.float64)  # (512, 6)
    w, wm = primitive_wrenches(r.points_p, r.normals_p, r.mask, mu, num_edges, rc)  # (2, 1, 22*9, 6)
    sigma = np.asarray(support(basis, w, wm))  # (2, 1, 512)
    # By hand: straight from MuJoCo's contact list, world -> part frame, no readout involved.
    bid = layout.part_body_id[0]
    rot, org = data.xmat[bid].reshape(3, 3), data.xpos[bid]
    box_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, part)
    for h, side in enumerate(sc.SIDES):
        hand_bodies = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in sc.CONTACT_LINKS[side]}
        pts, nrm = [], []
        for i in range(data.ncon):
            c = data.contact[i]
            g0, g1 = int(c.geom[0]), int(c.geom[1])
            if g1 == box_geom and model.geom_bodyid[g0] in hand_bodies:
                n_w = c.frame[:3]
            elif g0 == box_geom and model.geom_bodyid[g1] in hand_bodies:
                n_w = -c.frame[:3]
            else:
                continue
            pts.append(rot.T @ (c.pos - org))
            nrm.append(rot.T @ n_w)
        assert len(pts) == 1  # one fingertip contact per hand in this pinch
        expected = _hand_support(basis, pts, nrm, mu, num_edges, rc)
        np.testing.assert_allclose(sigma[h, 0], expected, atol=2e-5)
        assert np.sum(expected > 1e-3) > 100  # a non-trivial support


def test_per_link_selection_sign_and_threshold():
    model, _ = _squeezed_spheres()
    layout1 = ct.build_contact_layout(model, TOY_HANDS, ("box",), per_link=1)
    layout2 = ct.build_contact_layout(model, TOY_HANDS, ("box",), per_link=2)
    g = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)
    tip_l, tip_r, box = g("left_tip"), g("right_tip"), g("box")
    # Three left-tip contacts (one listed box-first, so its normal must flip), one too far away,
    # one right-tip contact.
    geom = np.array([[tip_l, box], [box, tip_l], [tip_l, box], [tip_l, box], [tip_r, box]])
    dist = np.array([-0.001, -0.003, -0.002, 0.004, -0.0005], np.float32)
    pos = np.arange(15, dtype=np.float32).reshape(5, 3) * 0.01
    normal = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (5, 1))
    part_pos, part_quat = np.zeros((1, 1, 3), np.float32), np.array([[[1.0, 0, 0, 0]]], np.float32)
    args = dict(geom=geom, dist=dist, pos_w=pos, normal_w=normal, force=-dist * 100, active=np.ones(5, bool),
                part_pos_w=part_pos, part_quat_w=part_quat)
    r1 = jax.jit(functools.partial(ct.read_contacts_generic, layout1))(**args)  # jit: one compile, not op by op
    np.testing.assert_array_equal(np.asarray(r1.mask[0]), [[[True, False]], [[True, False]]])
    np.testing.assert_allclose(np.asarray(r1.points_p[0, 0, 0, 0]), pos[1])  # the deepest left contact
    np.testing.assert_allclose(np.asarray(r1.normals_p[0, 0, 0, 0]), [-1.0, 0.0, 0.0])  # box-first: flipped
    r2 = jax.jit(functools.partial(ct.read_contacts_generic, layout2))(**args)  # C = 2 links x 2
    np.testing.assert_array_equal(np.asarray(r2.mask[0, 0, 0]), [True, True, False, False])
    np.testing.assert_allclose(np.asarray(r2.dist[0, 0, 0, :2]), [-0.003, -0.002])  # deepest first
    np.testing.assert_allclose(np.asarray(r2.force[0, 1, 0, 0]), 0.05, rtol=1e-6)
    # A contact listed for world 1 goes to world 1 only.
    r3 = jax.jit(functools.partial(ct.read_contacts_generic, layout1))(
        **{**args, "part_pos_w": np.zeros((2, 1, 3), np.float32), "part_quat_w": np.tile(part_quat, (2, 1, 1))},
        world=np.array([0, 0, 0, 0, 1]),
    )
    np.testing.assert_array_equal(np.asarray(r3.mask[:, 1, 0, 0]), [False, True])


def test_layout_errors_name_the_field():
    model, _ = _squeezed_spheres(steps=1)
    with pytest.raises(KeyError, match="no_such_link"):
        ct.build_contact_layout(model, (("no_such_link",),), ("box",))
    with pytest.raises(ValueError, match="same count"):
        ct.build_contact_layout(model, (("left_finger",), ("right_finger", "right_knuckle")), ("box",))
    with pytest.raises(ValueError, match="no collision geom"):
        ct.build_contact_layout(model, (("left_finger",),), ("left_knuckle",))


def _mixed_types_model():
    """Sphere, capsule and box robot geoms with mixed condims against a box, a sphere part and the floor."""
    spec = finger_box_spec(floor=True)
    world = spec.worldbody
    extra = world.add_body()
    extra.name = "paddle"
    extra.pos = [0.0, 0.2, 0.3]
    j = extra.add_joint()
    j.type = mujoco.mjtJoint.mjJNT_SLIDE
    j.axis = [0, 0, 1]
    for i, (t, size, condim) in enumerate(
        ((mujoco.mjtGeom.mjGEOM_CAPSULE, [0.01, 0.02, 0], 1), (mujoco.mjtGeom.mjGEOM_BOX, [0.01, 0.01, 0.01], 4))
    ):
        geom = extra.add_geom()
        geom.type, geom.size, geom.condim = t, size, condim
        geom.priority = 2  # its condim wins over the partner's (else the max is used)
        geom.pos = [0.03 * i, 0, 0]
        geom.contype, geom.conaffinity = 4, 3  # robot bits
    ball = world.add_body()
    ball.name = "ball"
    ball.pos = [0.1, 0.0, 0.1]
    ball.add_freejoint()
    bg = ball.add_geom()
    bg.type, bg.size, bg.condim = mujoco.mjtGeom.mjGEOM_SPHERE, [0.02, 0, 0], 6
    bg.contype, bg.conaffinity = 2, 7
    return spec.compile()


@pytest.mark.slow
def test_replayed_layout_matches_the_buffer_mjx_fills():
    # Sphere/capsule/box vs box/sphere/plane, condims 1, 3, 4, 6: the replay must reproduce
    # MJX's grouping by function, per-pair repetition and condim ordering.
    model = _mixed_types_model()
    replay = ct.mjx_contact_geoms(model)
    m = mjx.put_model(model)
    d = jax.jit(lambda m, d: mjx.collision(m, mjx.kinematics(m, d)), compiler_options=FAST_COMPILE)(m, mjx.make_data(m))
    np.testing.assert_array_equal(np.asarray(d._impl.contact.geom), replay)
    assert len({int(x) for x in np.asarray(d._impl.contact.dim)}) == 4


@pytest.mark.slow
def test_mjx_static_gather_equals_generic_path_and_mujoco_c(toy_run, toy_result):
    _, _, traj, _ = toy_result
    env = toy_run.env
    layout = env.contact_layout
    t = 3
    d = jax.tree_util.tree_map(lambda x: x[t, 0], traj.data)  # one env's mjx.Data, squeezing
    np.testing.assert_array_equal(np.asarray(d._impl.contact.geom), ct.mjx_contact_geoms(env.mj_model))
    static = jax.jit(functools.partial(ct.read_contacts_mjx, layout))(d)
    c = d._impl.contact
    forces = ct._normal_force_per_slot(d._impl.efc_force, np.asarray(c.efc_address), np.asarray(c.dim), layout.cone)
    generic = jax.jit(functools.partial(ct.read_contacts_generic, layout))(
        c.geom, c.dist, c.pos, c.frame[:, 0], forces, jnp.ones(c.dist.shape, bool),
        d.xpos[layout.part_body_id][None], d.xquat[layout.part_body_id][None],
    )
    for name in ("points_p", "normals_p", "mask", "dist", "force"):
        np.testing.assert_allclose(np.asarray(getattr(static, name)), np.asarray(getattr(generic, name))[0], atol=1e-7)
    assert int(np.sum(np.asarray(static.mask))) == 2
    # MuJoCo C at the same state (its forward re-collides at the integrated qpos: small offsets).
    model = env.mj_model
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = np.asarray(d.qpos), np.asarray(d.qvel), np.asarray(d.ctrl)
    mujoco.mj_forward(model, data)
    cref = ct.read_contacts_mjdata(layout, model, data)
    np.testing.assert_array_equal(np.asarray(cref.mask), np.asarray(static.mask))
    np.testing.assert_allclose(np.asarray(cref.points_p), np.asarray(static.points_p), atol=2e-4)
    np.testing.assert_allclose(np.asarray(cref.normals_p), np.asarray(static.normals_p), atol=1e-4)


def test_warp_readout_scatters_a_shared_buffer_to_worlds():
    # Two worlds' contact lists in one shuffled buffer with world ids and unused tail slots,
    # read under vmap through the custom batching rule, equal per-world readouts.
    layout = None
    worlds = []
    for yaw, steps in ((0.5, 600), (-0.3, 400)):
        model, data = _squeezed_spheres(yaw=yaw, steps=steps)
        layout = layout or ct.build_contact_layout(model, TOY_HANDS, ("box",))
        worlds.append((model, data))
    rows, part_pos, part_quat, expected = [], [], [], []
    for w, (model, data) in enumerate(worlds):
        for i in range(data.ncon):
            c = data.contact[i]
            rows.append((c.geom.copy(), c.dist, c.pos.copy(), c.frame[:3].copy(), w))
        part_pos.append(data.xpos[layout.part_body_id])
        part_quat.append(data.xquat[layout.part_body_id])
        expected.append(ct.read_contacts_mjdata(layout, model, data))
    order = np.random.default_rng(0).permutation(len(rows))
    rows = [rows[i] for i in order] + [(np.array([0, 0]), -1.0, np.zeros(3), np.array([1.0, 0, 0]), 0)] * 3
    geom = np.asarray([r[0] for r in rows], np.int32)
    dist = np.asarray([r[1] for r in rows], np.float32)
    pos = np.asarray([r[2] for r in rows], np.float32)
    normal = np.asarray([r[3] for r in rows], np.float32)
    world = np.asarray([r[4] for r in rows], np.int32)
    nacon = np.array([len(rows) - 3], np.int32)  # the 3 tail slots are unused (and would match world 0)
    fn = ct._warp_readout_fn(layout)
    batched = jax.jit(jax.vmap(fn, in_axes=(None, None, None, None, None, None, 0, 0)))(
        geom, dist, pos, normal, world, nacon, np.asarray(part_pos, np.float32), np.asarray(part_quat, np.float32)
    )
    for w in range(2):
        for name in ("points_p", "normals_p", "mask", "dist"):
            np.testing.assert_allclose(
                np.asarray(getattr(batched, name))[w], np.asarray(getattr(expected[w], name)), atol=1e-6
            )
    single = jax.jit(fn)(geom, dist, pos, normal, world, nacon, np.asarray(part_pos[0], np.float32),
                np.asarray(part_quat[0], np.float32))
    np.testing.assert_allclose(np.asarray(single.points_p), np.asarray(expected[0].points_p), atol=1e-6)


def test_scene_contact_layout_uses_robot_links_and_demo_part_order():
    from robots.g1_dex3 import constants as gc

    a = ObjectSpec("a", (PartSpec("p", "box", (0.03, 0.03, 0.03), 0.2),))
    b = ObjectSpec("b", (PartSpec("q", "sphere", (0.03,), 0.2),))
    scene = SceneSpec(robot="g1_dex3", objects=(a, b))
    model = compile_scene(scene)
    layout = ct.scene_contact_layout(model, scene)
    assert layout.hand_links == tuple(tuple(h) for h in gc.HAND_CONTACT_LINKS)
    assert layout.part_bodies == ("a/p", "b/q") and layout.shape == (2, 2, 7)
    assert layout.slots is not None and np.all(layout.slots.max(axis=-1) >= 0)  # every link can touch every part
