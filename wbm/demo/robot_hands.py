"""The robot hands as MuJoCo models and collision capsules (both quality checks and retargeting use them).

* `hands_model(robot, joint_names)`: the two-hand model of `robots/` (Sharpa: the bimanual model; Dex3: both
  hands cut from the G1 at the wrist yaw links, on free joints welded to mocap targets), indexed for a
  hand reference's joints.
* `hand_capsules_at`: one hand's collision geoms in one pose as capsules (boxes split into parallel ones).
* `deepest_penetration`: how deep capsules sink into object parts, and the surface normal there.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from robots.collision import ROBOT_BIT
from robots.g1_dex3 import model as g1_model
from wbm.geometry.distance import part_surface_query
from wbm.math import quat_rotate, transform_point_inv

SIDES = ("left", "right")
SEGMENT_SAMPLES = 9  # points per capsule axis for the capsule-vs-part distance


@dataclasses.dataclass(frozen=True)
class HandsModel:
    """A compiled two-hand MuJoCo model and its index tables.

    Attributes:
      model: the `mujoco.MjModel`.
      robot: "sharpa" or "dex3".
      wrist_qpos: per side, the free joint's qpos address (7 values).
      wrist_dof: per side, the free joint's dof address (6 values).
      joint_qpos: `(2, J)` qpos addresses of the finger joints (ref order).
      joint_dof: `(2, J)` dof addresses.
      joint_range: `(2, J, 2)` joint limits.
      finger_act: `(2, J)` actuator ids of the finger servos.
      geoms: per side, the collision geom ids.
      control_dt: seconds per control step; substeps: physics steps per control step.
    """

    model: object
    robot: str
    wrist_qpos: tuple[int, int]
    wrist_dof: tuple[int, int]
    joint_qpos: np.ndarray
    joint_dof: np.ndarray
    joint_range: np.ndarray
    finger_act: np.ndarray
    geoms: tuple[np.ndarray, np.ndarray]
    control_dt: float
    substeps: int


def _dex3_hands_spec():
    """Both Dex3 hands cut from the G1 model at the wrist yaw links, on free joints.

    The wrist yaw joint (and its servo) is removed; each hand base gets a free
    joint, a mocap target and a weld (stiff but soft: solref 0.02 s, ratio 1)
    that stands in for the G1 arm holding the wrist; the hand's weight is
    compensated like the Sharpa hands' (the arm carries it).
    """
    import mujoco

    spec = mujoco.MjSpec()
    spec.modelname = "dex3_hands"
    for side in SIDES:
        g1 = g1_model.build_spec("mjx")
        for attr in ("timestep", "iterations", "ls_iterations", "integrator", "cone", "solver"):
            setattr(spec.option, attr, getattr(g1.option, attr))
        for key in list(g1.keys):
            g1.delete(key)
        prefix = f"{side[0]}:"  # attach needs a prefix; it is stripped again below
        body = spec.worldbody.add_frame().attach_body(g1.body(f"{side}_wrist_yaw_link"), prefix, "")
        spec.delete(spec.actuator(f"{prefix}{side}_wrist_yaw_joint"))
        spec.delete(spec.joint(f"{prefix}{side}_wrist_yaw_joint"))
        body.pos, body.quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # the free joint carries the pose
        body.add_freejoint(name=f"{side}_wrist_freejoint")
    for group in (spec.bodies, spec.joints, spec.geoms, spec.sites, spec.actuators):
        for el in group:
            if el.name[:2] in ("l:", "r:"):
                el.name = el.name[2:]
    for act in spec.actuators:
        if act.target[:2] in ("l:", "r:"):
            act.target = act.target[2:]
    for b in spec.bodies:
        b.gravcomp = 1.0
    for side in SIDES:
        target = spec.worldbody.add_body(name=f"{side}_wrist_target", mocap=True)
        weld = spec.add_equality(name=f"{side}_wrist_weld", type=mujoco.mjtEq.mjEQ_WELD)
        weld.name1 = f"{side}_wrist_yaw_link"
        weld.name2 = target.name
        weld.objtype = mujoco.mjtObj.mjOBJ_BODY
        weld.solref = [0.02, 1.0]
        # anchor (3), relative pose (pos 3, quat 4), torque scale, unused: the two frames coincide
        weld.data = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    return spec


def hands_model(robot: str, joint_names: tuple[tuple[str, ...], tuple[str, ...]]) -> HandsModel:
    """The robot's two-hand MuJoCo model (`robots/`), indexed for the joints of a `HandRef`."""
    import mujoco

    if robot == "sharpa":
        from robots.sharpa import constants as sc
        from robots.sharpa.model import build_bimanual_spec

        model = build_bimanual_spec("mjx").compile()
        free = [sc.WRIST_JOINTS[s] for s in SIDES]
        roots = [sc.WRIST_BODIES[s] for s in SIDES]
        control_dt, substeps = 1.0 / sc.CONTROL_HZ, sc.PHYSICS_SUBSTEPS
    elif robot == "dex3":
        model = _dex3_hands_spec().compile()
        free = [f"{s}_wrist_freejoint" for s in SIDES]
        roots = [f"{s}_wrist_yaw_link" for s in SIDES]
        substeps = 4  # 50 Hz control on the G1's 5 ms physics step (the tracker's rate)
        control_dt = substeps * model.opt.timestep
    else:
        raise ValueError(f"unknown robot '{robot}'")

    def jid(name):
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if i < 0:
            raise KeyError(f"{robot} hands model has no joint '{name}'")
        return i

    def aid(name):
        for i in range(model.nu):
            if int(model.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT) and model.actuator_trnid[i, 0] == jid(name):
                return i
        raise KeyError(f"{robot} hands model has no servo on joint '{name}'")

    jids = np.array([[jid(n) for n in names] for names in joint_names])
    root_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, r) for r in roots]
    geoms = []
    for root in root_ids:
        sel = []
        for g in range(model.ngeom):
            b = model.geom_bodyid[g]
            while b > 0 and b != root:
                b = model.body_parentid[b]
            if b == root and model.geom_contype[g] & ROBOT_BIT:
                sel.append(g)
        geoms.append(np.array(sel, dtype=np.int64))
    return HandsModel(
        model=model,
        robot=robot,
        wrist_qpos=tuple(int(model.jnt_qposadr[jid(f)]) for f in free),
        wrist_dof=tuple(int(model.jnt_dofadr[jid(f)]) for f in free),
        joint_qpos=model.jnt_qposadr[jids],
        joint_dof=model.jnt_dofadr[jids],
        joint_range=model.jnt_range[jids],
        finger_act=np.array([[aid(n) for n in names] for names in joint_names]),
        geoms=(geoms[0], geoms[1]),
        control_dt=float(control_dt),
        substeps=int(substeps),
    )


def geom_capsules(model, data, g: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """A collision geom as capsules `(end0_w, end1_w, radius)`; boxes become parallel capsules."""
    import mujoco

    pos = data.geom_xpos[g]
    rot = data.geom_xmat[g].reshape(3, 3)
    size = model.geom_size[g]
    kind = int(model.geom_type[g])
    if kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return [(pos, pos, float(size[0]))]
    if kind in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        axis = rot[:, 2] * size[1]
        return [(pos - axis, pos + axis, float(size[0]))]
    if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
        order = np.argsort(size[:3])  # thin, middle, long axes
        r = float(size[order[0]])
        long_axis = rot[:, order[2]] * max(size[order[2]] - r, 0.0)
        mid = size[order[1]]
        n = max(1, int(np.ceil(mid / r)))
        offsets = np.linspace(-(mid - r), mid - r, n) if n > 1 else np.zeros(1)
        return [(pos + o * rot[:, order[1]] - long_axis, pos + o * rot[:, order[1]] + long_axis, r) for o in offsets]
    raise ValueError(f"geom {g}: type {kind} has no capsule approximation")


def hand_capsules_at(hm: HandsModel, data, h: int, wrist_pos_w, wrist_quat_w, joint_pos) -> tuple[np.ndarray, np.ndarray]:
    """Capsules of hand `h` in one pose: ends `(G, 2, 3)` world and radii `(G,)` (`data` is scratch)."""
    import mujoco

    a = hm.wrist_qpos[h]
    data.qpos[a : a + 3] = wrist_pos_w
    data.qpos[a + 3 : a + 7] = wrist_quat_w
    data.qpos[hm.joint_qpos[h]] = joint_pos
    mujoco.mj_kinematics(hm.model, data)
    caps = [c for g in hm.geoms[h] for c in geom_capsules(hm.model, data, g)]
    return np.array([[c[0], c[1]] for c in caps]), np.array([c[2] for c in caps])


def deepest_penetration(ends_w, radii, parts, part_pos_w, part_quat_w) -> tuple[float, np.ndarray]:
    """Deepest capsule penetration (m) into any part and the outward surface normal there (world).

    Returns `(0, zeros)` when nothing penetrates.
    """
    u = np.linspace(0.0, 1.0, SEGMENT_SAMPLES)[:, None]
    pts = ends_w[:, None, 0] + u * (ends_w[:, None, 1] - ends_w[:, None, 0])  # (G, S, 3)
    best, normal = 0.0, np.zeros(3)
    for k, part in enumerate(parts):
        q = part_surface_query(part, transform_point_inv(part_pos_w[k], part_quat_w[k], pts))
        depth = radii[:, None] - q.distance  # (G, S)
        i = np.unravel_index(int(np.argmax(depth)), depth.shape)
        if depth[i] > best:
            best, normal = float(depth[i]), quat_rotate(part_quat_w[k], q.normal[i])
    return best, normal
