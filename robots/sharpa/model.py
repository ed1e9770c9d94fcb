"""MuJoCo models of the Sharpa Wave hands, built as `mujoco.MjSpec` from the facts file.

Builders (all return an uncompiled `MjSpec`; call `.compile()`):

* `build_hand_spec(side)`: one hand, palm welded to the world at the origin (fingers
  only: 22 hinge joints, 22 position actuators). For finger tests and retargeting checks.
* `build_bimanual_spec()`: both hands, each palm on a free joint (the 6-DoF floating
  wrist) driven by six wrench motors, plus the 44 finger servos. This is the
  `sharpa_bimanual` robot of `robots.registry`; `wbm/sim/scene.py` adds the floor, table
  and objects to its worldbody.
* `add_hand(spec, side, ...)`: the building block of both, for scenes that assemble
  their own spec.

What comes from the facts file (`robots.sharpa.kinematics`): every body pose, joint
(axis, range, armature, damping, frictionloss, actuator force range), explicit inertial,
capsule fit (size, pose, solref/solimp/friction/condim), site, and the finger servo
gains (kp, dampratio 0.9, ctrlrange = joint range). What is ours (`constants.py`):

* Collision primitives instead of meshes: the palm and the pinky metacarpal (meshes in
  the MJCF) get capsules (`PALM_CAPSULES`) with the meshes' resolved solref; the
  knuckle cylinder fits become spheres of the same radius (MJX has no box-cylinder
  collision). All robot geoms use `robots.collision.ROBOT`: they touch the world and
  objects, never another robot geom through contype/conaffinity, group 3. Hand-hand and
  inter-finger contacts are explicit `<pair>`s that a scene adds on purpose
  (`add_self_collision_pairs`; the Sharpa residual task does by default).
* Inertials of the three bodies the MJCF leaves to mesh-derived inertia: palm and
  pinky metacarpal take their declared mass spread uniformly over our capsules; the
  80 mg thumb MCP link is a small uniform sphere.
* Options of the CHORD release: dt 0.01 s (20 Hz x 5 substeps), implicitfast,
  pyramidal cone, impratio 20 (the MJCF's own are elliptic, impratio 10).
* The wrist site is renamed `<side>_wrist_site` (the MJCF names it `wrist_site` in both
  files, which would clash in one model).

Floating wrist actuation (bimanual). Each palm body has a free joint and six `motor`
actuators on it with `jointinparent` transmission and unit gears, so

    ctrl[<side>_wrist_force_{x,y,z}]  = world-frame force (N) at the wrist origin,
    ctrl[<side>_wrist_torque_{x,y,z}] = world-frame torque (N m),

(a free joint's translational dofs are the origin's world velocity; `jointinparent`
rotates the torque gear into the parent frame, here the world). Why this and not
`xfrc_applied` or 3 slide + 3 hinge joints: the controller's wrench goes into `ctrl`
like every other action, MJX and MuJoCo C apply it identically with no Jacobian per
step, the motors' ctrlrange enforces the release's wrench limit inside the model,
`actuator_force` logs it, and a free joint has no Euler-angle singularity. The wrench
comes from `robots.sharpa.wrist_control` (numpy reference; wbm/sim has the jnp one).
Every hand body has gravity compensation (`HAND_GRAVCOMP`): the arm of a real Sharpa
carries its weight, so the wrist controller needs no gravity term.

Layout of the compiled bimanual model (names are the contract; use the index helpers):
qpos (58) = [left free (7: pos, wxyz), left fingers (22), right free (7), right
fingers (22)]; qvel (56) = [left free (6: world linear, body-frame angular), left
fingers, right free, right fingers]; ctrl (56) = [left wrist (6), right wrist (6),
left fingers (22), right fingers (22)].
"""

from __future__ import annotations

import functools
from typing import Literal, Sequence

import mujoco
import numpy as np

from robots import collision
from robots.sharpa import constants as c
from robots.sharpa.kinematics import (
    Body,
    HandKinematics,
    Inertial,
    SharpaKinematics,
    Side,
    load_kinematics,
)

Variant = Literal["mjx", "viewer"]
VARIANTS: tuple[str, ...] = ("mjx", "viewer")
COLLISION_GEOM_GROUP = 3  # as in the MJCF
SITE_GROUP = 5  # as in the MJCF

_INTEGRATORS = {"implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST, "euler": mujoco.mjtIntegrator.mjINT_EULER}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


# ---------------------------------------------------------------------------------------
# Small frame helpers (numpy; robots/ may not import wbm.math).


def _unit(q: Sequence[float]) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


def _quat_to_mat(q: Sequence[float]) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, _unit(q))
    return mat.reshape(3, 3)


def open_hand_body_poses(hand: HandKinematics) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose of every body in the palm frame with all joints at 0: name -> (pos (3,), rot (3, 3)).

    Hinges rotate about their axis through `joint.pos`, so at q = 0 a body sits at its
    `pos`/`quat` relative to its parent.
    """
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {hand.root.name: (np.zeros(3), np.eye(3))}
    for body in hand.bodies[1:]:
        p_parent, r_parent = poses[body.parent]
        poses[body.name] = (p_parent + r_parent @ np.asarray(body.pos), r_parent @ _quat_to_mat(body.quat))
    return poses


def _mirror_y(points: Sequence[float]) -> np.ndarray:
    """Mirror palm-frame points (flat xyz triples) in y: left hand -> right hand."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3) * np.array([1.0, -1.0, 1.0])
    return pts.reshape(-1)


# ---------------------------------------------------------------------------------------
# Our collision primitives and the inertials the facts leave open.


def palm_capsules(side: Side, kin: SharpaKinematics | None = None) -> tuple[tuple[str, str, float, np.ndarray], ...]:
    """`PALM_CAPSULES` of `side` in their owning body's frame: (geom name, body name, radius, fromto (6,))."""
    hand = (kin or load_kinematics()).hand(side)
    poses = open_hand_body_poses(hand)
    out = []
    for geom_suffix, body_suffix, radius, fromto_left_palm in c.PALM_CAPSULES:
        body_name = f"{side}_{body_suffix}"
        fromto_palm = np.asarray(fromto_left_palm, dtype=float) if side == "left" else _mirror_y(fromto_left_palm)
        pos, rot = poses[body_name]
        ends_b = (fromto_palm.reshape(2, 3) - pos) @ rot  # rot^T (p - pos), row-wise
        out.append((f"{side}_{geom_suffix}", body_name, float(radius), ends_b.reshape(-1)))
    return tuple(out)


def _capsule_volume(radius: float, fromto: np.ndarray) -> float:
    length = float(np.linalg.norm(fromto[3:] - fromto[:3]))
    return np.pi * radius**2 * length + 4.0 / 3.0 * np.pi * radius**3


def _inertial_of_capsules(capsules: Sequence[tuple[float, np.ndarray]], mass: float) -> Inertial:
    """Mass, COM and principal inertia of uniform-density capsules holding `mass` in total.

    MuJoCo does the integration (compiling a throwaway body made of just these geoms).
    """
    density = mass / sum(_capsule_volume(r, ft) for r, ft in capsules)
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="b")
    body.add_freejoint()
    for radius, fromto in capsules:
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[radius, 0, 0], fromto=fromto, density=density)
    m = spec.compile()
    return Inertial(
        pos=tuple(float(v) for v in m.body_ipos[1]),
        quat=tuple(float(v) for v in m.body_iquat[1]),
        mass=float(m.body_mass[1]),
        diaginertia=tuple(float(v) for v in m.body_inertia[1]),
    )


@functools.lru_cache(maxsize=2)
def _filled_inertials_cached(side: Side) -> dict[str, Inertial]:
    return _filled_inertials(side, load_kinematics())


def body_inertials(side: Side, kin: SharpaKinematics | None = None) -> dict[str, Inertial]:
    """The inertial of every body of `side`: the facts' explicit ones, ours for the rest.

    Shared by the MuJoCo builder and the URDF writer so that both models weigh the same.
    """
    if kin is None:
        return dict(_filled_inertials_cached(side))
    return _filled_inertials(side, kin)


def _filled_inertials(side: Side, kin: SharpaKinematics) -> dict[str, Inertial]:
    hand = kin.hand(side)
    capsules_by_body: dict[str, list[tuple[float, np.ndarray]]] = {}
    for _, body_name, radius, fromto in palm_capsules(side, kin):
        capsules_by_body.setdefault(body_name, []).append((radius, fromto))
    out: dict[str, Inertial] = {}
    for body in hand.bodies:
        if body.inertial is not None:
            out[body.name] = body.inertial
        elif body.name in capsules_by_body:
            out[body.name] = _inertial_of_capsules(capsules_by_body[body.name], body.declared_mass)
        elif not body.primitives and not body.has_mesh_collision:
            # Geometry-less link (the thumb MCP link): a small uniform sphere at its origin.
            moment = 0.4 * body.declared_mass * c.THUMB_MCP_VL_INERTIA_RADIUS**2
            out[body.name] = Inertial((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), body.declared_mass, (moment, moment, moment))
        else:
            raise ValueError(
                f"{side} body {body.name!r} has no inertial in the facts file and no palm capsule in "
                "robots/sharpa/constants.py PALM_CAPSULES to derive one from"
            )
    return out


# ---------------------------------------------------------------------------------------
# Building.


def configure_sim_options(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Set the CHORD release's physics options on `spec` (dt, integrator, cone, impratio)."""
    spec.option.timestep = c.PHYSICS_DT
    spec.option.integrator = _INTEGRATORS[c.INTEGRATOR]
    spec.option.cone = _CONES[c.CONE]
    spec.option.impratio = c.IMPRATIO
    return spec


def _add_body_geoms(mjs_body: mujoco.MjsBody, body: Body, capsules: Sequence[tuple[str, str, float, np.ndarray]]) -> None:
    contype, conaffinity = collision.ROBOT
    common = dict(contype=contype, conaffinity=conaffinity, group=COLLISION_GEOM_GROUP)
    for prim in body.primitives:
        contact = dict(solref=prim.solref, solimp=prim.solimp, friction=prim.friction, condim=prim.condim)
        if prim.type == "capsule":
            geom_type, size = mujoco.mjtGeom.mjGEOM_CAPSULE, [prim.size[0], prim.size[1], 0.0]
        else:  # cylinder fit -> sphere of the same radius (MJX: no box-cylinder collision)
            geom_type, size = mujoco.mjtGeom.mjGEOM_SPHERE, [prim.size[0], 0.0, 0.0]
        mjs_body.add_geom(name=prim.name, type=geom_type, size=size, pos=prim.pos, quat=prim.quat, **contact, **common)
    for geom_name, body_name, radius, fromto in capsules:
        if body_name != body.name:
            continue
        if body.mesh_collision_solref is None:
            raise ValueError(f"palm capsule {geom_name!r} sits on {body_name!r}, which has no collision mesh to replace")
        mjs_body.add_geom(
            name=geom_name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[radius, 0.0, 0.0],
            fromto=fromto,
            solref=body.mesh_collision_solref,
            **common,
        )


def add_hand(
    spec: mujoco.MjSpec,
    side: Side,
    *,
    parent: mujoco.MjsBody | None = None,
    pos: Sequence[float] = (0.0, 0.0, 0.0),
    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    floating: bool = False,
    gravcomp: float = 0.0,
    kin: SharpaKinematics | None = None,
) -> mujoco.MjsBody:
    """Add the bodies, joints, geoms and sites of one hand under `parent` (default: world).

    `pos`/`quat` (wxyz) place the palm in the parent frame (for a floating hand: its
    initial pose). `floating=True` gives the palm a free joint `WRIST_JOINTS[side]`.
    Actuators are added separately (`add_finger_actuators`, `add_wrist_actuators`) so
    that the caller controls their order. Returns the palm body.
    """
    if spec.compiler.degree:
        raise ValueError(
            "add_hand: spec.compiler.degree is True (MjSpec's default), but the Sharpa facts are in radians; "
            "set spec.compiler.degree = False before adding the hand"
        )
    inertials = body_inertials(side, kin)  # before defaulting kin: None uses the cached default
    kin = kin or load_kinematics()
    hand = kin.hand(side)
    capsules = palm_capsules(side, kin)
    created: dict[str, mujoco.MjsBody] = {}
    for body in hand.bodies:
        if body.parent == "world":
            mjs_body = (parent or spec.worldbody).add_body(name=body.name, pos=list(pos), quat=list(quat))
            if floating:
                mjs_body.add_freejoint(name=c.WRIST_JOINTS[side])
        else:
            mjs_body = created[body.parent].add_body(name=body.name, pos=body.pos, quat=body.quat)
        created[body.name] = mjs_body
        inertial = inertials[body.name]
        mjs_body.explicitinertial = True
        mjs_body.mass = inertial.mass
        mjs_body.ipos = inertial.pos
        mjs_body.iquat = inertial.quat
        mjs_body.inertia = inertial.diaginertia
        mjs_body.gravcomp = gravcomp
        if body.joint is not None:
            j, jc = body.joint, kin.joint_classes[body.joint.joint_class]
            mjs_body.add_joint(
                name=j.name,
                type=mujoco.mjtJoint.mjJNT_HINGE,
                pos=j.pos,
                axis=j.axis,
                range=j.range,
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                armature=jc.armature,
                damping=[jc.damping, 0.0, 0.0],
                frictionloss=jc.frictionloss,
                actfrcrange=jc.actuatorfrcrange,
                actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            )
        _add_body_geoms(mjs_body, body, capsules)
        for site in body.sites:
            name = c.WRIST_SITES[side] if site.name == "wrist_site" else site.name
            mjs_body.add_site(name=name, pos=site.pos, quat=site.quat, size=site.size, group=SITE_GROUP)
    return created[hand.root.name]


def add_finger_actuators(spec: mujoco.MjSpec, side: Side, kin: SharpaKinematics | None = None) -> None:
    """The 22 finger position servos of `side` (published kp, dampratio; ctrlrange = joint range).

    No actuator forcerange: as in the MJCF, torque is limited by the joints' actfrcrange.
    """
    for a in (kin or load_kinematics()).hand(side).actuators:
        act = spec.add_actuator(name=a.name, target=a.joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=a.kp, dampratio=a.dampratio)
        act.ctrlrange = a.ctrlrange
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


def add_wrist_actuators(spec: mujoco.MjSpec, side: Side) -> None:
    """Six motors on the free joint of `side`: ctrl = world-frame [force (N), torque (N m)] at the wrist."""
    limits = (c.WRIST_FORCE_LIMIT,) * 3 + (c.WRIST_TORQUE_LIMIT,) * 3
    for i, (name, limit) in enumerate(zip(c.WRIST_ACTUATORS[side], limits)):
        act = spec.add_actuator(name=name, target=c.WRIST_JOINTS[side], trntype=mujoco.mjtTrn.mjTRN_JOINTINPARENT)
        act.set_to_motor()
        gear = np.zeros(6)
        gear[i] = 1.0
        act.gear = gear
        act.ctrlrange = [-limit, limit]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _check_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")


def build_hand_spec(side: Side, variant: Variant = "mjx") -> mujoco.MjSpec:
    """One hand with its palm fixed at the world origin: 22 hinges, 22 finger servos.

    Both variants are identical: the facts file ships no meshes, so the viewer shows the
    collision primitives (`variant` is accepted for the robot registry's signature).
    """
    _check_variant(variant)
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # joint ranges are radians
    spec.modelname = f"sharpa_wave_{side}"
    configure_sim_options(spec)
    add_hand(spec, side)
    add_finger_actuators(spec, side)
    spec.add_key(name="open", qpos=list(c.DEFAULT_OPEN_JOINT_POS[side]), ctrl=list(c.DEFAULT_OPEN_JOINT_POS[side]))
    return spec


def build_left_hand_spec(variant: Variant = "mjx") -> mujoco.MjSpec:
    return build_hand_spec("left", variant)


def build_right_hand_spec(variant: Variant = "mjx") -> mujoco.MjSpec:
    return build_hand_spec("right", variant)


def home_qpos(side_poses: dict[str, tuple[Sequence[float], Sequence[float]]] | None = None) -> np.ndarray:
    """Bimanual qpos (58,): wrists at `side_poses[side] = (pos_w, quat_w)` (default poses), hands open."""
    side_poses = side_poses or {s: (c.DEFAULT_WRIST_POS_W[s], c.DEFAULT_WRIST_QUAT_W[s]) for s in c.SIDES}
    parts = []
    for side in c.SIDES:
        pos_w, quat_w = side_poses[side]
        parts += [np.asarray(pos_w, float), _unit(quat_w), np.asarray(c.DEFAULT_OPEN_JOINT_POS[side], float)]
    return np.concatenate(parts)


def build_bimanual_spec(variant: Variant = "mjx") -> mujoco.MjSpec:
    """Both hands on 6-DoF floating wrists with wrench motors and finger servos (see module docstring).

    The palms start at `DEFAULT_WRIST_POS_W/QUAT_W`; keyframe "home" holds that pose with
    the hands open (wrench 0, finger targets open). Options are the CHORD release's
    (`configure_sim_options`). A scene adds its floor, table and objects to
    `spec.worldbody`; if it builds its own spec instead, it calls `add_hand`,
    `add_wrist_actuators`, `add_finger_actuators` in this order and `configure_sim_options`.
    """
    _check_variant(variant)
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # joint ranges are radians
    spec.modelname = "sharpa_bimanual"
    configure_sim_options(spec)
    for side in c.SIDES:
        add_hand(
            spec,
            side,
            pos=c.DEFAULT_WRIST_POS_W[side],
            quat=c.DEFAULT_WRIST_QUAT_W[side],
            floating=True,
            gravcomp=c.HAND_GRAVCOMP,
        )
    for side in c.SIDES:
        add_wrist_actuators(spec, side)
    for side in c.SIDES:
        add_finger_actuators(spec, side)
    ctrl = np.concatenate([np.zeros(12)] + [np.asarray(c.DEFAULT_OPEN_JOINT_POS[s], float) for s in c.SIDES])
    spec.add_key(name="home", qpos=home_qpos(), ctrl=ctrl)
    return spec


# ---------------------------------------------------------------------------------------
# Index helpers for compiled models (names are the contract, not positions).


def self_collision_pairs(
    hand_hand: bool = True, inter_finger: bool = True, inter_finger_tips: bool = True
) -> tuple[tuple[str, str], ...]:
    """Geom name pairs of the bimanual model that collide with each other (`constants.HAND_HAND_GEOMS`,
    `FINGER_DISTAL_GEOMS`, `INTER_FINGER_PAIRS`): 49 hand-hand + 2 x 20 inter-finger = 89. Without
    `inter_finger_tips` only the neighbouring fingers' phalanges (the first geom of each `FINGER_DISTAL_GEOMS`
    entry) meet: 2 x 5 inter-finger pairs instead of 2 x 20."""
    pairs: list[tuple[str, str]] = []
    if hand_hand:
        left, right = c.HAND_HAND_GEOMS["left"], c.HAND_HAND_GEOMS["right"]
        pairs += [(a, b) for a in left for b in right]
    if inter_finger:
        for side in c.SIDES:
            distal = {f: g if inter_finger_tips else g[:1] for f, g in c.FINGER_DISTAL_GEOMS[side].items()}
            pairs += [(a, b) for f1, f2 in c.INTER_FINGER_PAIRS for a in distal[f1] for b in distal[f2]]
    return tuple(pairs)


def add_self_collision_pairs(
    spec: mujoco.MjSpec, hand_hand: bool = True, inter_finger: bool = True, inter_finger_tips: bool = True
) -> int:
    """Add `self_collision_pairs` as explicit `<pair>`s to a spec holding both hands; returns how many.

    Robot geoms never collide through contype/conaffinity (`robots.collision.ROBOT`), so the pairs
    are the only robot-robot contacts. Each pair mixes its geoms' parameters as MuJoCo does for
    equal `solmix`: the larger friction and condim, the mean solref and solimp.
    """
    n = 0
    for a, b in self_collision_pairs(hand_hand, inter_finger, inter_finger_tips):
        ga, gb = spec.geom(a), spec.geom(b)
        if ga is None or gb is None:
            raise ValueError(f"self-collision pair ({a!r}, {b!r}): geom {a if ga is None else b!r} is not in the spec")
        pair = spec.add_pair()
        pair.name = f"self_{a}__{b}"
        pair.geomname1, pair.geomname2 = a, b
        pair.condim = max(int(ga.condim), int(gb.condim))
        fa = np.maximum(np.asarray(ga.friction), np.asarray(gb.friction))  # (slide, spin, roll)
        pair.friction = [fa[0], fa[0], fa[1], fa[2], fa[2]]
        pair.solref = 0.5 * (np.asarray(ga.solref) + np.asarray(gb.solref))
        pair.solimp = 0.5 * (np.asarray(ga.solimp) + np.asarray(gb.solimp))
        n += 1
    return n


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: Sequence[str], what: str) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(model, obj, n) for n in names], dtype=np.int32)
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        raise KeyError(f"model has no {what} named {missing}")
    return ids


def actuator_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    """Actuator indices (ctrl columns) of `names`, in that order."""
    return _ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, names, "actuator")


def joint_qpos_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    """qpos indices of the hinge joints `names`."""
    return model.jnt_qposadr[_ids(model, mujoco.mjtObj.mjOBJ_JOINT, names, "joint")]


def joint_dof_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    """qvel indices of the hinge joints `names`."""
    return model.jnt_dofadr[_ids(model, mujoco.mjtObj.mjOBJ_JOINT, names, "joint")]


def site_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    return _ids(model, mujoco.mjtObj.mjOBJ_SITE, names, "site")


def body_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    return _ids(model, mujoco.mjtObj.mjOBJ_BODY, names, "body")


def wrist_qpos_slice(model: mujoco.MjModel, side: Side) -> slice:
    """qpos of `side`'s free joint: [pos_w (3), quat_w wxyz (4)]."""
    adr = int(model.jnt_qposadr[_ids(model, mujoco.mjtObj.mjOBJ_JOINT, [c.WRIST_JOINTS[side]], "joint")[0]])
    return slice(adr, adr + 7)


def wrist_dof_slice(model: mujoco.MjModel, side: Side) -> slice:
    """qvel of `side`'s free joint: [linear velocity of the wrist origin, world (3), angular velocity, palm frame (3)]."""
    adr = int(model.jnt_dofadr[_ids(model, mujoco.mjtObj.mjOBJ_JOINT, [c.WRIST_JOINTS[side]], "joint")[0]])
    return slice(adr, adr + 6)
