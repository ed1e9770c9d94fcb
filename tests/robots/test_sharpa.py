"""Sharpa Wave hands and the bimanual configuration: model vs facts, control, contacts, URDF.

Everything runs in MuJoCo C except one `mjx.put_model` (a jitted MJX step of this model
costs ~35 s to compile on the 2-core CPU, so no MJX stepping here).
"""

from __future__ import annotations

import copy
import json

import mujoco
import numpy as np
import pytest

from robots import collision
from robots.sharpa import constants as c
from robots.sharpa import model as sm
from robots.sharpa import wrist_control as wc
from robots.sharpa.kinematics import FACTS_PATH, SharpaFactsError, load_kinematics, parse_kinematics

FACTS = json.loads(FACTS_PATH.read_text())
KIN = load_kinematics()


@pytest.fixture(scope="module")
def hands() -> dict[str, mujoco.MjModel]:
    return {side: sm.build_hand_spec(side).compile() for side in c.SIDES}


@pytest.fixture(scope="module")
def bimanual() -> mujoco.MjModel:
    return sm.build_bimanual_spec().compile()


def _joint_ids(model, names):
    return np.array([model.joint(n).id for n in names])


def _fk_sites(model, data, names):
    mujoco.mj_kinematics(model, data)
    return np.stack([data.site_xpos[model.site(n).id] for n in names])


# ---------------------------------------------------------------------------------------
# The compiled models match the facts file.


@pytest.mark.parametrize("side", c.SIDES)
def test_hand_joints_match_facts(hands, side):
    m = hands[side]
    facts_hand = FACTS[side]
    names = facts_hand["summary"]["joint_names_in_tree_order"]
    assert len(names) == 22 == c.NUM_HAND_JOINTS
    assert tuple(names) == c.JOINT_NAMES[side] == tuple(m.joint(i).name for i in range(m.njnt))
    assert np.all(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    facts_joints = {b["joint"]["name"]: (b["joint"], b["name"]) for b in facts_hand["bodies"] if b["joint"]}
    for name in names:
        fj, body = facts_joints[name]
        jid = m.joint(name).id
        np.testing.assert_allclose(m.jnt_range[jid], fj["range"], rtol=0, atol=1e-12)  # radians, not degrees
        np.testing.assert_allclose(m.jnt_axis[jid], fj["axis"], atol=1e-12)
        assert m.body(m.jnt_bodyid[jid]).name == body
        assert m.jnt_limited[jid] == 1
        jc = FACTS["joint_classes"][fj["class"]]  # post-PR#303 values, both hands
        dof = m.jnt_dofadr[jid]
        assert m.dof_armature[dof] == pytest.approx(jc["armature"])
        assert m.dof_damping[dof] == pytest.approx(jc["damping"])
        assert m.dof_frictionloss[dof] == pytest.approx(jc["frictionloss"])
        np.testing.assert_allclose(m.jnt_actfrcrange[jid], jc["actuatorfrcrange"])
    # The open pose is inside (or on the edge of) every range.
    lo, hi = m.jnt_range.T
    q_open = np.asarray(c.DEFAULT_OPEN_JOINT_POS[side])
    assert np.all(q_open >= lo) and np.all(q_open <= hi)


@pytest.mark.parametrize("side", c.SIDES)
def test_finger_actuators_match_facts(hands, side):
    m = hands[side]
    assert m.nu == 22
    for a in FACTS["actuators"][side]:
        aid = m.actuator(a["name"]).id
        assert m.joint(m.actuator_trnid[aid, 0]).name == a["joint"]
        assert m.actuator_gainprm[aid, 0] == pytest.approx(a["kp"])
        assert m.actuator_biasprm[aid, 1] == pytest.approx(-a["kp"])
        assert m.actuator_biasprm[aid, 2] < 0.0  # dampratio 0.9 compiled into a damping gain
        np.testing.assert_allclose(m.actuator_ctrlrange[aid], a["ctrlrange"])
        assert m.actuator_ctrllimited[aid] == 1


def test_bimanual_layout(bimanual):
    m = bimanual
    assert (m.nq, m.nv, m.nu) == (58, 56, 56)
    hinge = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    assert hinge.sum() == 44 and (m.jnt_type == mujoco.mjtJoint.mjJNT_FREE).sum() == 2
    expected_ctrl = sum((c.WRIST_ACTUATORS[s] for s in c.SIDES), ()) + sum((c.FINGER_ACTUATORS[s] for s in c.SIDES), ())
    assert tuple(m.actuator(i).name for i in range(m.nu)) == expected_ctrl
    for side in c.SIDES:
        assert sm.wrist_qpos_slice(m, side).stop - sm.wrist_qpos_slice(m, side).start == 7
        for name in c.FINGERTIP_SITES[side] + (c.WRIST_SITES[side],):
            assert m.site(name).id >= 0
        wrist = sm.actuator_ids(m, c.WRIST_ACTUATORS[side])
        np.testing.assert_array_equal(m.actuator_trntype[wrist], mujoco.mjtTrn.mjTRN_JOINTINPARENT)
        np.testing.assert_allclose(m.actuator_gear[wrist], np.eye(6))
        np.testing.assert_allclose(np.abs(m.actuator_ctrlrange[wrist]), 45.0)
    assert m.opt.timestep == pytest.approx(0.01)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert m.opt.impratio == pytest.approx(20.0)


@pytest.mark.parametrize("side", c.SIDES)
def test_masses_match_facts_and_inertia_matches_mass_matrix(bimanual, side):
    m = bimanual
    root = m.body(c.WRIST_BODIES[side]).id
    subtree = [b for b in range(m.nbody) if b and m.body_rootid[b] == root]
    assert len(subtree) == 23
    assert m.body_mass[subtree].sum() == pytest.approx(FACTS[side]["summary"]["total_declared_mass_kg"], abs=1e-9)
    # The composite inertia used by the wrist controller equals the free joint's block of
    # MuJoCo's mass matrix (which adds no armature on the free joint).
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dofs = sm.wrist_dof_slice(m, side)
    inertia = wc.wrist_inertia(m, side)
    assert inertia.mass == pytest.approx(m.body_mass[subtree].sum())
    np.testing.assert_allclose(full[dofs, dofs][3:, 3:], inertia.inertia_b, atol=1e-12)
    np.testing.assert_allclose(full[dofs, dofs][:3, :3], inertia.mass * np.eye(3), atol=1e-12)


def test_right_hand_is_the_left_mirrored(hands):
    """Same q on both hands -> fingertips and collision geoms mirror in y (pos y negated)."""
    rng = np.random.default_rng(1)
    ml, mr = hands["left"], hands["right"]
    dl, dr = mujoco.MjData(ml), mujoco.MjData(mr)
    lo, hi = ml.jnt_range.T
    for _ in range(10):
        q = rng.uniform(lo, hi)
        dl.qpos[:] = q
        dr.qpos[:] = q
        tips_l = _fk_sites(ml, dl, c.FINGERTIP_SITES["left"])
        tips_r = _fk_sites(mr, dr, c.FINGERTIP_SITES["right"])
        np.testing.assert_allclose(tips_r, tips_l * [1.0, -1.0, 1.0], atol=1e-6)
        geoms_l = {ml.geom(i).name[len("left_"):]: dl.geom_xpos[i] for i in range(ml.ngeom)}
        geoms_r = {mr.geom(i).name[len("right_"):]: dr.geom_xpos[i] for i in range(mr.ngeom)}
        assert geoms_l.keys() == geoms_r.keys()
        for k in geoms_l:
            np.testing.assert_allclose(geoms_r[k], geoms_l[k] * [1.0, -1.0, 1.0], atol=1e-6)


# ---------------------------------------------------------------------------------------
# Fingers track joint targets (MuJoCo C, palm welded, gravity on).


@pytest.mark.parametrize("side", c.SIDES)
def test_each_finger_joint_reaches_its_target(hands, side):
    """Each joint alone, targets at 25 % and 75 % of its range: within 0.02 rad after 0.5 s.

    The residual is bounded by the joint's Coulomb friction over its servo gain (0.019 rad
    for the thumb CMC: 0.132 N m / 6.95 N m/rad; 0.014 rad for a PIP). Measured: worst
    0.012 rad (middle PIP) at 0.5 s; every joint stays within 0.02 rad from 0.19 s on.
    """
    m = hands[side]
    d = mujoco.MjData(m)
    names = c.JOINT_NAMES[side]
    qpos_ids, ctrl_ids = sm.joint_qpos_ids(m, names), sm.actuator_ids(m, names)
    lo, hi = m.jnt_range[_joint_ids(m, names)].T
    steps = int(round(0.5 / m.opt.timestep))
    for j in range(len(names)):
        for frac in (0.25, 0.75):
            mujoco.mj_resetDataKeyframe(m, d, m.key("open").id)
            target = lo[j] + frac * (hi[j] - lo[j])
            d.ctrl[ctrl_ids[j]] = target
            for _ in range(steps):
                mujoco.mj_step(m, d)
            err = abs(d.qpos[qpos_ids[j]] - target)
            assert err < 0.02, f"{names[j]}: |q - target| = {err:.4f} rad after 0.5 s (target {target:.3f})"


# ---------------------------------------------------------------------------------------
# Contacts: on the named links, never hand-hand or self.


def _add_box(spec, center, half):
    body = spec.worldbody.add_body(name="box", pos=list(center))
    body.add_geom(
        name="box_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half] * 3,
        contype=collision.OBJECT[0],
        conaffinity=collision.OBJECT[1],
    )


def _hold_wrists(m, d, inertias, gains, targets):
    for side in c.SIDES:
        pos, quat, linvel, angvel = wc.wrist_state(m, d, side)
        d.ctrl[sm.actuator_ids(m, c.WRIST_ACTUATORS[side])] = wc.wrist_wrench_np(
            pos, quat, linvel, angvel, *targets[side], inertias[side], gains
        )


def test_fingertip_contact_on_box_lands_on_named_links(bimanual):
    """Bimanual model, box 6 mm below the left index tip; flexing the index MCP presses the
    tip into it while the wrist controllers hold both palms."""
    d0 = mujoco.MjData(bimanual)
    mujoco.mj_resetDataKeyframe(bimanual, d0, 0)
    tip_w = _fk_sites(bimanual, d0, ["left_index_fingertip"])[0]
    half = 0.02
    spec = sm.build_bimanual_spec()
    _add_box(spec, tip_w - [0.0, 0.0, half + 0.006], half)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    inertias = {s: wc.wrist_inertia(m, s) for s in c.SIDES}
    targets = {s: (np.asarray(c.DEFAULT_WRIST_POS_W[s]), np.asarray(c.DEFAULT_WRIST_QUAT_W[s])) for s in c.SIDES}
    d.ctrl[m.actuator("left_index_MCP_FE").id] = 0.3
    for _ in range(100):
        _hold_wrists(m, d, inertias, wc.wrist_gains(), targets)
        mujoco.mj_step(m, d)
    assert d.ncon >= 1
    box = m.geom("box_geom").id
    links = set(c.CONTACT_LINKS["left"])
    touched = set()
    for i in range(d.ncon):
        con = d.contact[i]
        assert box in (con.geom1, con.geom2), "a contact that does not involve the box"
        other = con.geom2 if con.geom1 == box else con.geom1
        touched.add((m.body(m.geom_bodyid[other]).name, m.geom(other).name))
        force = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, force)
        assert force[0] > 0.1  # a pressing contact (normal force, N)
    assert {b for b, _ in touched} <= links
    assert ("left_index_DP", "left_index_fingertip_collision") in touched


def test_contact_links_are_the_bodies_with_collision_geoms(bimanual):
    m = bimanual
    robot_geoms = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    for side in c.SIDES:
        bodies = {m.body(m.geom_bodyid[g]).name for g in robot_geoms if m.body(m.geom_bodyid[g]).name.startswith(side)}
        assert bodies == set(c.CONTACT_LINKS[side])
        assert len(c.CONTACT_LINKS[side]) == len(set(c.CONTACT_LINKS[side]))


def test_collision_filter_has_no_robot_robot_pairs(bimanual):
    m = bimanual
    assert m.npair == 0
    robot = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert len(robot) == 46
    for g in robot:
        assert (m.geom_contype[g], m.geom_conaffinity[g]) == collision.ROBOT
        # MJX (impl="jax") collides spheres and capsules with boxes and cylinders.
        assert int(m.geom_type[g]) in (int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE))
    for i, g1 in enumerate(robot):
        for g2 in robot[i + 1 :]:
            assert not (m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1])
    # ... but they do pair with the world (floor, table) and with objects.
    ct, ca = collision.ROBOT
    for other_ct, other_ca in (collision.WORLD, collision.OBJECT):
        assert (ct & other_ca) or (other_ct & ca)


def test_interpenetrating_hands_produce_no_contacts(bimanual):
    """Both palms at the same pose, every finger fully flexed into the palm: zero contacts."""
    m = bimanual
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[sm.wrist_qpos_slice(m, "right")] = d.qpos[sm.wrist_qpos_slice(m, "left")]
    for side in c.SIDES:
        ids = _joint_ids(m, c.JOINT_NAMES[side])
        d.qpos[m.jnt_qposadr[ids]] = m.jnt_range[ids, 1]
    mujoco.mj_forward(m, d)
    # The geoms really do overlap (so the zero below is the filter's doing).
    left = [g for g in range(m.ngeom) if m.geom(g).name.startswith("left_")]
    right = [g for g in range(m.ngeom) if m.geom(g).name.startswith("right_")]
    overlaps = sum(
        np.linalg.norm(d.geom_xpos[a] - d.geom_xpos[b]) < m.geom_rbound[a] + m.geom_rbound[b] for a in left for b in right
    )
    assert overlaps > 20
    assert d.ncon == 0


def test_mjx_accepts_bimanual_model(bimanual):
    from mujoco import mjx

    mx = mjx.put_model(bimanual)
    assert mx.nu == 56 and mx.nq == 58


# ---------------------------------------------------------------------------------------
# The wrist controller.


def test_wrist_wrench_hand_computed():
    gains = wc.WristGains(kp=25.0, velocity_time_constant=0.01, force_limit=45.0, torque_limit=45.0)
    inertia = wc.WristInertia(mass=2.0, com_b=np.zeros(3), inertia_b=np.diag([0.01, 0.02, 0.03]))
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    zero = np.zeros(3)
    # At the target and at rest: no wrench.
    np.testing.assert_allclose(wc.wrist_wrench_np(zero, identity, zero, zero, zero, identity, inertia, gains), 0.0, atol=1e-12)
    # 5 mm along x: F = m kp e / tau = 2 * 25 * 0.005 / 0.01 = 25 N.
    w = wc.wrist_wrench_np(zero, identity, zero, zero, np.array([0.005, 0, 0]), identity, inertia, gains)
    np.testing.assert_allclose(w, [25.0, 0, 0, 0, 0, 0], atol=1e-9)
    # A moving target with the hand already moving with it: no wrench.
    v = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(
        wc.wrist_wrench_np(zero, identity, v, zero, zero, identity, inertia, gains, target_linvel_w=v), 0.0, atol=1e-12
    )
    # Target rotated +0.01 rad about z: tau_z = Izz kp theta / tau = 0.03 * 25 * 0.01 / 0.01.
    q_target = np.array([np.cos(0.005), 0.0, 0.0, np.sin(0.005)])
    w = wc.wrist_wrench_np(zero, identity, zero, zero, zero, q_target, inertia, gains)
    np.testing.assert_allclose(w, [0, 0, 0, 0, 0, 0.75], atol=1e-9)
    # Far away: clamped per component; q and -q give the same wrench; batched.
    far = wc.wrist_wrench_np(np.zeros((2, 3)), np.stack([q_target, -q_target]), np.zeros((2, 3)), np.zeros((2, 3)),
                             np.array([[1.0, -1.0, 0.0]] * 2), np.stack([identity, identity]), inertia, gains)
    assert far.shape == (2, 6)
    np.testing.assert_allclose(far[:, :3], [[45.0, -45.0, 0.0]] * 2)
    np.testing.assert_allclose(far[0], far[1], atol=1e-12)


def _wrist_errors(m, d, side, target):
    pos, quat, _, _ = wc.wrist_state(m, d, side)
    rot = wc.quat_to_rotvec(wc.quat_mul(target[1], wc.quat_conj(quat)))
    return np.linalg.norm(target[0] - pos), np.linalg.norm(rot)


def test_wrist_controller_brings_displaced_wrist_to_target(bimanual):
    """Left wrist displaced 7 cm and 0.4 rad: within 1 mm / 0.01 rad after 0.3 s and stays;
    the right wrist (at its target) does not move. The controller runs every substep."""
    m = bimanual
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    targets = {s: (np.asarray(c.DEFAULT_WRIST_POS_W[s]), np.asarray(c.DEFAULT_WRIST_QUAT_W[s])) for s in c.SIDES}
    sl = sm.wrist_qpos_slice(m, "left")
    d.qpos[sl][:3] += [0.05, -0.04, 0.03]
    axis = np.array([0.0, 0.6, 0.8])
    d.qpos[sl.start + 3 : sl.stop] = wc.quat_mul(np.concatenate([[np.cos(0.2)], np.sin(0.2) * axis]), targets["left"][1])
    assert _wrist_errors(m, d, "left", targets["left"])[1] == pytest.approx(0.4)
    inertias = {s: wc.wrist_inertia(m, s) for s in c.SIDES}
    gains = wc.wrist_gains()
    errors = []
    for _ in range(100):  # 1 s
        _hold_wrists(m, d, inertias, gains, targets)
        mujoco.mj_step(m, d)
        errors.append(_wrist_errors(m, d, "left", targets["left"]))
    errors = np.array(errors)
    assert errors[29:, 0].max() < 1e-3 and errors[29:, 1].max() < 0.01  # from 0.3 s on
    assert errors[-1, 0] < 1e-6
    assert _wrist_errors(m, d, "right", targets["right"])[0] < 1e-6


def test_wrist_controller_tracks_moving_target(bimanual):
    """Target moving at 0.2 m/s and spinning at 1 rad/s, fed forward: error < 1 mm / 0.005 rad."""
    m = bimanual
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    p0, q0 = np.asarray(c.DEFAULT_WRIST_POS_W["left"]), np.asarray(c.DEFAULT_WRIST_QUAT_W["left"])
    vel, omega = np.array([0.2, 0.0, -0.1]), np.array([0.0, 0.0, 1.0])
    inertias = {s: wc.wrist_inertia(m, s) for s in c.SIDES}
    gains = wc.wrist_gains()
    worst = (0.0, 0.0)
    for k in range(100):
        t = k * m.opt.timestep
        target = (p0 + vel * t, wc.quat_mul(np.array([np.cos(t / 2), 0, 0, np.sin(t / 2)]), q0))
        pos, quat, linvel, angvel = wc.wrist_state(m, d, "left")
        d.ctrl[sm.actuator_ids(m, c.WRIST_ACTUATORS["left"])] = wc.wrist_wrench_np(
            pos, quat, linvel, angvel, *target, inertias["left"], gains, target_linvel_w=vel, target_angvel_w=omega
        )
        mujoco.mj_step(m, d)
        if k >= 30:
            t1 = (k + 1) * m.opt.timestep
            target1 = (p0 + vel * t1, wc.quat_mul(np.array([np.cos(t1 / 2), 0, 0, np.sin(t1 / 2)]), q0))
            e = _wrist_errors(m, d, "left", target1)
            worst = (max(worst[0], e[0]), max(worst[1], e[1]))
    assert worst[0] < 1e-3 and worst[1] < 5e-3, worst


@pytest.mark.parametrize("step_m, turn_rad", [(0.3, 0.0), (1.0, 0.0), (0.5, 1.5)])
def test_wrist_controller_settles_after_large_target_steps(bimanual, step_m, turn_rad):
    """A target stepped 30 cm-1 m (and turned 1.5 rad): the wrench saturates, the hand settles
    within 1 mm / 0.01 rad in 2 s and never spins. Clipping each wrench component on its own
    (the controller before the coupled saturation) spun the hand to 11.6 rad/s for a 10 cm step
    and diverged to NaN for 30 cm: the torque kept m c x a for an acceleration the clipped force
    could not give."""
    m = bimanual
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    targets = {s: (np.asarray(c.DEFAULT_WRIST_POS_W[s]), np.asarray(c.DEFAULT_WRIST_QUAT_W[s])) for s in c.SIDES}
    axis = np.array([0.0, 0.6, 0.8])
    turn = np.concatenate([[np.cos(turn_rad / 2)], np.sin(turn_rad / 2) * axis])
    targets["left"] = (targets["left"][0] + step_m * np.array([0.6, 0.0, 0.8]), wc.quat_mul(turn, targets["left"][1]))
    inertias = {s: wc.wrist_inertia(m, s) for s in c.SIDES}
    gains = wc.wrist_gains()
    max_spin = 0.0
    for _ in range(200):  # 2 s
        _hold_wrists(m, d, inertias, gains, targets)
        mujoco.mj_step(m, d)
        max_spin = max(max_spin, float(np.linalg.norm(wc.wrist_state(m, d, "left")[3])))
    assert np.isfinite(d.qpos).all()
    pos_err, rot_err = _wrist_errors(m, d, "left", targets["left"])
    assert pos_err < 1e-3 and rot_err < 0.01, (pos_err, rot_err)
    # Turning 1.5 rad at kp = 25/s starts at ~kp * angle; a step without a turn must not spin at all.
    assert max_spin < (0.5 if turn_rad == 0 else 2 * gains.kp * turn_rad), max_spin


def test_wrist_saturation_scales_the_accelerations_together():
    """Hand-computed: 2 kg at a COM 0.1 m along z, target 1 m along x, at rest. Unclamped the law
    asks F_x = m kp e / tau = 5,000 N and T_y = m c_z a_x = 500 N m; the scale s = 45 / 5,000 brings
    both down by the same factor (F_x 45 N, T_y 4.5 N m), where per-component clipping gave T_y 45."""
    gains = wc.WristGains(kp=25.0, velocity_time_constant=0.01, force_limit=45.0, torque_limit=45.0)
    inertia = wc.WristInertia(mass=2.0, com_b=np.array([0.0, 0.0, 0.1]), inertia_b=np.diag([0.03, 0.03, 0.01]))
    identity, zero = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    w = wc.wrist_wrench_np(zero, identity, zero, zero, np.array([1.0, 0.0, 0.0]), identity, inertia, gains)
    np.testing.assert_allclose(w, [45.0, 0.0, 0.0, 0.0, 4.5, 0.0], atol=1e-9)


# ---------------------------------------------------------------------------------------
# URDF / placo.


@pytest.mark.parametrize("side", c.SIDES)
def test_placo_fk_matches_mujoco(hands, side, tmp_path):
    from robots.sharpa.urdf import placo_robot

    robot = placo_robot(side, tmp_path)
    assert (tmp_path / f"sharpa_wave_{side}.urdf").exists()
    assert robot.total_mass() == pytest.approx(FACTS[side]["summary"]["total_declared_mass_kg"], abs=1e-9)
    m = hands[side]
    d = mujoco.MjData(m)
    names = c.JOINT_NAMES[side]
    lo, hi = m.jnt_range[_joint_ids(m, names)].T
    rng = np.random.default_rng(2)
    worst_pos, worst_rot = 0.0, 0.0
    for _ in range(25):
        q = rng.uniform(lo, hi)
        d.qpos[sm.joint_qpos_ids(m, names)] = q
        mujoco.mj_kinematics(m, d)
        for name, value in zip(names, q):
            robot.set_joint(name, float(value))
        robot.update_kinematics()
        for site in c.FINGERTIP_SITES[side]:
            transform = robot.get_T_world_frame(site)
            sid = m.site(site).id
            worst_pos = max(worst_pos, np.linalg.norm(transform[:3, 3] - d.site_xpos[sid]))
            worst_rot = max(worst_rot, np.abs(transform[:3, :3] - d.site_xmat[sid].reshape(3, 3)).max())
    assert worst_pos < 1e-3  # the brief's bound; measured ~1e-11 m
    assert worst_rot < 1e-6


# ---------------------------------------------------------------------------------------
# The facts loader rejects bad input with the field named.


def test_facts_loader_names_the_bad_field():
    bad = copy.deepcopy(FACTS)
    bad["left"]["bodies"][2]["joint"]["axis"] = [0.0, 1.0]
    with pytest.raises(SharpaFactsError, match=r"left\.bodies\[2\]\.joint\.axis"):
        parse_kinematics(bad, "facts.json")
    bad = copy.deepcopy(FACTS)
    del bad["actuators"]["right"][3]["kp"]
    with pytest.raises(SharpaFactsError, match=r"actuators\.right\[3\]\.kp"):
        parse_kinematics(bad, "facts.json")
    bad = copy.deepcopy(FACTS)
    bad["conventions"]["quat"] = "xyzw"
    with pytest.raises(SharpaFactsError, match="conventions.quat"):
        parse_kinematics(bad, "facts.json")
    assert KIN.hand("right").joint_names == c.JOINT_NAMES["right"]


def test_registry_lists_sharpa_bimanual():
    from robots.registry import robot_info, robot_names

    assert "sharpa_bimanual" in robot_names()
    info = robot_info("sharpa_bimanual")
    assert (info.num_joints, info.num_free_joints, info.num_actuators) == (44, 2, 56)
    assert info.num_collision_geoms == 46
