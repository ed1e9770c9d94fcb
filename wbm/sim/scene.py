"""Scene assembly: a robot, the floor, an optional table and objects, as one MjSpec.

Names (so that contacts and poses can be read per object part):

* part body and its collision geom: `"<object>/<part>"` (`part_body_name`);
* an object's free joint: `"<object>/root"`; a hinge: `"<object>/<hinge>"`;
* the world: geom `"floor"`; the table: static body and top geom `"table"`.

Objects are free bodies (their first part) with hinge-attached child parts, as
`wbm.geometry.spec.ObjectSpec` describes them; parts carry the collision bits
`robots.collision.OBJECT`, the floor and table `WORLD`, so robots touch the
world and objects but never themselves.

Both variants have the same bodies, joints, actuators and collision geoms; the
viewer variant adds the robot's visual meshes, table legs, textures and a
skybox. MJX (impl="jax") has no collision function for a cylinder against a
box or a mesh, and the table, palm and torso are boxes: every cylinder part
therefore collides through a convex 20-gon prism inscribed in it (a mesh), in
both variants, so that MuJoCo C replays what MJX trained on. Spheres, capsules
and boxes stay native.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import mujoco
import numpy as np

from robots import collision, registry
from wbm.errors import WbmError
from wbm.geometry.distance import hull_vertices
from wbm.geometry.spec import ObjectSpec, PartSpec

Variant = Literal["mjx", "viewer"]
VARIANTS: tuple[str, ...] = ("mjx", "viewer")

FLOOR_GEOM = "floor"
TABLE_GEOM = "table"
TABLE_BODY = "table"
CYLINDER_SEGMENTS = 20  # prism sides of a meshed cylinder (faces 1.2 % inside the true radius; MJX warns above 20)
OBJECT_GEOM_GROUP = 0


class SceneError(WbmError, ValueError):
    """A scene description is malformed (names the field and the expectation)."""


TABLE_COLLISIONS = ("box", "plane")


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """A table: a static box whose top face is at `height`.

    The top is a slab of `thickness` (legs are visual only), so legs and feet
    can go under it. `collision` says what objects collide with:

    * "box": the slab itself. MJX (impl="jax") collides a box object with it
      through `box_box`, which always returns 4 contacts: when the object
      tilts onto one corner or edge, MJX repeats that one point 4 times
      (MuJoCo C returns it once), so the table pushes and holds the object's
      corner 4x as hard as in C (measured on box_lift: the corner lift of the
      first GPU run's cws policy, `docs/results.md`); and an object pressed
      deeper into the slab than its thickness is pushed out the far side
      (MJX threw box_lift's box at 258 rad/s; MuJoCo C did not).
    * "plane": an infinite plane at the top face (`plane_convex` in MJX, up to 4
      distinct vertices, as MuJoCo C's plane-box). The table then has no edge:
      what collides with it (objects; robot geoms that are not excluded)
      cannot go below the top anywhere. The viewer variant still draws the slab.
    """

    center_xy: tuple[float, float] = (0.55, 0.0)  # m, world frame
    height: float = 0.72  # m, top face
    half_size_xy: tuple[float, float] = (0.3, 0.5)  # m
    thickness: float = 0.04  # m
    friction: float = 1.0
    collision: str = "box"
    """"box" or "plane" (see the class docstring)."""


@dataclasses.dataclass(frozen=True)
class SceneSpec:
    """What a scene holds.

    Attributes:
      robot: a name of `robots.registry` ("g1_dex3", "sharpa_bimanual"), or None
        for objects alone.
      objects: the objects, in demo order (their parts are the demo's K parts).
      table: a table, or None.
      object_poses: per object, the initial root-part pose `(x, y, z, qw, qx, qy, qz)`
        (world frame); empty = each object rests at the table centre (or on the
        floor 0.5 m ahead of the origin), spread along y. Used for qpos0 and
        the scene's keyframes.
    """

    robot: str | None = "g1_dex3"
    objects: tuple[ObjectSpec, ...] = ()
    table: TableSpec | None = None
    object_poses: tuple[tuple[float, ...], ...] = ()


def part_body_name(obj: ObjectSpec | str, part: PartSpec | str) -> str:
    """Body (and collision geom) name of an object part: `"<object>/<part>"`."""
    obj_name = obj if isinstance(obj, str) else obj.name
    part_name = part if isinstance(part, str) else part.name
    return f"{obj_name}/{part_name}"


def object_free_joint_name(obj: ObjectSpec | str) -> str:
    return f"{obj if isinstance(obj, str) else obj.name}/root"


def object_hinge_joint_name(obj: ObjectSpec | str, hinge_name: str) -> str:
    return f"{obj if isinstance(obj, str) else obj.name}/{hinge_name}"


def _rest_height(part: PartSpec) -> float:
    """Height of the part frame above its support when resting upright (m)."""
    s = part.size
    if part.shape == "box":
        return s[2]
    if part.shape == "sphere":
        return s[0]
    if part.shape == "cylinder":
        return s[1]
    return s[0] + s[1]  # capsule standing on its end


def default_object_poses(spec: SceneSpec) -> tuple[tuple[float, ...], ...]:
    """Root-part poses used when `spec.object_poses` is empty: (O,) of 7-tuples."""
    n = len(spec.objects)
    if spec.table is not None:
        x, y = spec.table.center_xy
        z0 = spec.table.height
    else:
        x, y, z0 = 0.5, 0.0, 0.0
    spacing = 0.25
    poses = []
    for i, obj in enumerate(spec.objects):
        dy = (i - (n - 1) / 2.0) * spacing
        poses.append((x, y + dy, z0 + _rest_height(obj.root) + 0.001, 1.0, 0.0, 0.0, 0.0))
    return tuple(poses)


def _validate(spec: SceneSpec) -> None:
    names = [o.name for o in spec.objects]
    if len(set(names)) != len(names):
        raise SceneError(f"SceneSpec.objects: object names {names} are not unique")
    for i, obj in enumerate(spec.objects):
        if "/" in obj.name:
            raise SceneError(f"SceneSpec.objects[{i}]: object name {obj.name!r} must not contain '/'")
        obj.validate(where=f"SceneSpec.objects[{i}]")
    if spec.object_poses and len(spec.object_poses) != len(spec.objects):
        raise SceneError(
            f"SceneSpec.object_poses has {len(spec.object_poses)} poses, expected one per object ({len(spec.objects)}) or none"
        )
    for i, pose in enumerate(spec.object_poses):
        if len(pose) != 7:
            raise SceneError(f"SceneSpec.object_poses[{i}] has {len(pose)} numbers, expected 7 (x, y, z, qw, qx, qy, qz)")
    if spec.table is not None and not (spec.table.height > spec.table.thickness > 0.0):
        raise SceneError(f"SceneSpec.table: expected height > thickness > 0, got {spec.table.height}, {spec.table.thickness}")
    if spec.table is not None and spec.table.collision not in TABLE_COLLISIONS:
        raise SceneError(f"SceneSpec.table.collision is {spec.table.collision!r}, expected one of {TABLE_COLLISIONS}")
    if spec.robot is not None and spec.robot not in registry.robot_names():
        raise SceneError(f"SceneSpec.robot {spec.robot!r} is not one of {registry.robot_names()} (or None)")


def _add_world(spec: mujoco.MjSpec, scene: SceneSpec, variant: Variant) -> None:
    world = spec.worldbody
    light = world.add_light()
    light.name = "sun"
    light.pos = [0.0, 0.0, 4.0]
    light.dir = [0.0, 0.0, -1.0]
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL

    floor = world.add_geom()
    floor.name = FLOOR_GEOM
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [0.0, 0.0, 0.05]  # infinite plane; 0.05 m grid spacing in the viewer
    floor.contype, floor.conaffinity = collision.WORLD
    floor.rgba = [0.55, 0.58, 0.62, 1.0]
    if variant == "viewer":
        tex = spec.add_texture()
        tex.name = "grid"
        tex.type = mujoco.mjtTexture.mjTEXTURE_2D
        tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
        tex.rgb1 = [0.42, 0.45, 0.5]
        tex.rgb2 = [0.5, 0.53, 0.58]
        tex.width = tex.height = 300
        mat = spec.add_material()
        mat.name = "grid"
        mat.texrepeat = [8.0, 8.0]
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
        floor.material = "grid"
        floor.rgba = [1.0, 1.0, 1.0, 1.0]
        sky = spec.add_texture()
        sky.name = "sky"
        sky.type = mujoco.mjtTexture.mjTEXTURE_SKYBOX
        sky.builtin = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
        sky.rgb1 = [0.6, 0.75, 0.9]
        sky.rgb2 = [0.1, 0.1, 0.15]
        sky.width = sky.height = 256

    if scene.table is not None:
        t = scene.table
        # A static body of its own (not world geoms) so that body-level `<exclude>`
        # rules can drop robot-table pairs separately from robot-floor pairs.
        table_body = world.add_body()
        table_body.name = TABLE_BODY
        top = table_body.add_geom()
        top.name = TABLE_GEOM
        slab_size = [t.half_size_xy[0], t.half_size_xy[1], t.thickness / 2.0]
        slab_pos = [t.center_xy[0], t.center_xy[1], t.height - t.thickness / 2.0]
        if t.collision == "plane":
            top.type = mujoco.mjtGeom.mjGEOM_PLANE
            top.size = [t.half_size_xy[0], t.half_size_xy[1], 0.05]  # drawn at the table's extent; collides everywhere
            top.pos = [t.center_xy[0], t.center_xy[1], t.height]
        else:
            top.type = mujoco.mjtGeom.mjGEOM_BOX
            top.size = slab_size
            top.pos = slab_pos
        top.contype, top.conaffinity = collision.WORLD
        top.friction = [t.friction, 0.005, 0.0001]
        top.rgba = [0.55, 0.4, 0.28, 1.0]
        if t.collision == "plane" and variant == "viewer":
            slab = table_body.add_geom()
            slab.name = "table_slab"
            slab.type = mujoco.mjtGeom.mjGEOM_BOX
            slab.size, slab.pos = slab_size, slab_pos
            slab.contype, slab.conaffinity = collision.VISUAL
            slab.group = 2
            slab.rgba = [0.55, 0.4, 0.28, 1.0]
        if variant == "viewer":
            leg_half = (t.height - t.thickness) / 2.0
            for sx in (-1, 1):
                for sy in (-1, 1):
                    leg = table_body.add_geom()
                    leg.name = f"table_leg_{'f' if sx > 0 else 'b'}{'l' if sy > 0 else 'r'}"
                    leg.type = mujoco.mjtGeom.mjGEOM_BOX
                    leg.size = [0.02, 0.02, leg_half]
                    leg.pos = [
                        t.center_xy[0] + sx * (t.half_size_xy[0] - 0.03),
                        t.center_xy[1] + sy * (t.half_size_xy[1] - 0.03),
                        leg_half,
                    ]
                    leg.contype, leg.conaffinity = collision.VISUAL
                    leg.group = 2
                    leg.rgba = [0.45, 0.32, 0.22, 1.0]


def _part_geom(spec: mujoco.MjSpec, body: mujoco.MjsBody, obj: ObjectSpec, part: PartSpec) -> None:
    geom = body.add_geom()
    geom.name = part_body_name(obj, part)
    s = list(part.size)
    if part.shape == "cylinder":
        # Convex prism mesh in the part frame (axis z), see the module docstring.
        mesh = spec.add_mesh()
        mesh.name = f"{geom.name}/prism"
        mesh.uservert = hull_vertices(part, resolution=CYLINDER_SEGMENTS).astype(np.float64).ravel().tolist()
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
    else:
        geom.type = {
            "box": mujoco.mjtGeom.mjGEOM_BOX,
            "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
            "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
        }[part.shape]
        geom.size = s + [0.0] * (3 - len(s))
    geom.mass = part.mass  # uniform density; the body inertia comes from the geom
    geom.contype, geom.conaffinity = collision.OBJECT
    geom.condim = 3
    geom.friction = [part.friction, 0.005, 0.0001]
    geom.priority = 1  # the part's friction wins over the robot's and the world's
    geom.rgba = list(part.rgba)
    geom.group = OBJECT_GEOM_GROUP


def _quat_rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate `v (3,)` by the inverse of unit quaternion `q (4,)` wxyz."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, q / np.linalg.norm(q))
    return mat.reshape(3, 3).T @ v


def _add_object(spec: mujoco.MjSpec, obj: ObjectSpec, pose: tuple[float, ...]) -> None:
    root = spec.worldbody.add_body()
    root.name = part_body_name(obj, obj.root)
    root.pos = list(pose[:3])
    root.quat = list(pose[3:7])
    root.add_freejoint(name=object_free_joint_name(obj))
    _part_geom(spec, root, obj, obj.root)
    bodies = {obj.root.name: root}
    by_child = {h.child: h for h in obj.hinges}
    pending = list(obj.parts[1:])
    while pending:  # parents before children, whatever the part order
        progressed = False
        for part in list(pending):
            hinge = by_child[part.name]
            if hinge.parent not in bodies:
                continue
            body = bodies[hinge.parent].add_body()
            body.name = part_body_name(obj, part)
            body.pos = list(hinge.child_pos_parent)
            body.quat = list(hinge.child_quat_parent)
            # The hinge is given in the parent frame; MuJoCo wants it in the child's.
            q_pc = np.asarray(hinge.child_quat_parent, dtype=np.float64)
            pivot_c = _quat_rotate_inv(q_pc, np.asarray(hinge.pos_parent) - np.asarray(hinge.child_pos_parent))
            axis_c = _quat_rotate_inv(q_pc, np.asarray(hinge.axis_parent, dtype=np.float64))
            joint = body.add_joint()
            joint.name = object_hinge_joint_name(obj, hinge.name)
            joint.type = mujoco.mjtJoint.mjJNT_HINGE
            joint.pos = pivot_c.tolist()
            joint.axis = (axis_c / np.linalg.norm(axis_c)).tolist()
            joint.range = list(hinge.range)
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.damping = [hinge.damping, 0.0, 0.0]
            _part_geom(spec, body, obj, part)
            bodies[part.name] = body
            pending.remove(part)
            progressed = True
        if not progressed:
            raise SceneError(f"object {obj.name!r}: parts {[p.name for p in pending]} hang from no reachable parent")


def build_scene(scene: SceneSpec, variant: Variant = "mjx") -> mujoco.MjSpec:
    """The scene as an `MjSpec`: robot (with its options, actuators and keyframes), world, objects.

    Robot keyframes are kept, extended with each object's initial pose (and
    hinge angles 0, clipped into the hinge range).
    """
    if variant not in VARIANTS:
        raise SceneError(f"scene variant {variant!r} is not one of {VARIANTS}")
    _validate(scene)
    if scene.robot is not None:
        spec = registry.spec_builder(scene.robot)(variant)
    else:
        spec = mujoco.MjSpec()
        spec.modelname = "objects"
    keys = [(k.name, np.array(k.qpos), np.array(k.qvel), np.array(k.ctrl), np.array(k.act)) for k in spec.keys]
    for k in list(spec.keys):
        spec.delete(k)

    _add_world(spec, scene, variant)
    poses = scene.object_poses or default_object_poses(scene)
    object_qpos: list[float] = []
    for obj, pose in zip(scene.objects, poses):
        _add_object(spec, obj, pose)
        object_qpos += list(pose[:3]) + list(np.asarray(pose[3:7]) / np.linalg.norm(pose[3:7]))
        object_qpos += [float(np.clip(0.0, h.range[0], h.range[1])) for h in _hinges_in_body_order(obj)]
    n_obj_dof = sum(6 + len(o.hinges) for o in scene.objects)
    for name, qpos, qvel, ctrl, act in keys:
        key = spec.add_key()
        key.name = name
        key.qpos = qpos.tolist() + object_qpos
        key.qvel = (qvel.tolist() + [0.0] * n_obj_dof) if qvel.size else []
        key.ctrl = ctrl.tolist()
        key.act = act.tolist()
    if not keys and scene.objects:
        key = spec.add_key()
        key.name = "init"
        key.qpos = object_qpos
    return spec


def _hinges_in_body_order(obj: ObjectSpec):
    """The object's hinges in the order MuJoCo lays out their qpos (depth-first over parts)."""
    children: dict[str, list] = {}
    for h in obj.hinges:
        children.setdefault(h.parent, []).append(h)
    order = []

    def visit(part_name: str) -> None:
        for h in children.get(part_name, []):
            order.append(h)
            visit(h.child)

    # _add_object adds the children of a part in `obj.parts` order, which is the
    # order MuJoCo's depth-first tree walk then sees them in.
    rank = {p.name: i for i, p in enumerate(obj.parts)}
    for hs in children.values():
        hs.sort(key=lambda h: rank[h.child])
    visit(obj.root.name)
    return order


def compile_scene(scene: SceneSpec, variant: Variant = "mjx") -> mujoco.MjModel:
    """`build_scene(scene, variant).compile()`."""
    return build_scene(scene, variant).compile()


# ---------------------------------------------------------------------------
# Inspection
# ---------------------------------------------------------------------------


def object_body_ids(model: mujoco.MjModel, scene: SceneSpec) -> np.ndarray:
    """Body ids of every object part, (K,) in flat part order (the demo's K parts)."""
    return np.array([model.body(part_body_name(o, p)).id for o in scene.objects for p in o.parts], dtype=np.int64)


def robot_body_ids(model: mujoco.MjModel, scene: SceneSpec) -> np.ndarray:
    """Ids of the robot's bodies: every body but the world, the table and the object parts."""
    objects = set(object_body_ids(model, scene).tolist())
    table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, TABLE_BODY)
    if table >= 0:
        objects.add(table)
    return np.array([b for b in range(1, model.nbody) if b not in objects], dtype=np.int64)


def candidate_collision_pairs(model: mujoco.MjModel) -> list[tuple[int, int]]:
    """Geom pairs the collision filter lets through (what MJX checks every step).

    The same rules as MuJoCo's and MJX's static filter: geoms with nonzero
    contype or conaffinity; bodies not welded together; parent-child bodies
    skipped unless one is the world (`filterparent`); `<exclude>`d body pairs
    skipped; plane-plane skipped; `contype & conaffinity` matching either way;
    plus explicit `<pair>`s. Returns sorted `(geom1, geom2)` with geom1 < geom2.
    """
    pairs: set[tuple[int, int]] = set()
    for i in range(model.npair):
        g1, g2 = int(model.pair_geom1[i]), int(model.pair_geom2[i])
        pairs.add((min(g1, g2), max(g1, g2)))
    active = (model.geom_contype | model.geom_conaffinity) != 0
    excluded = set(int(s) for s in model.exclude_signature)
    filterparent = not (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    weld = model.body_weldid
    parent = model.body_parentid
    geoms_of = [
        [g for g in range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b]) if active[g]]
        for b in range(model.nbody)
    ]
    plane = mujoco.mjtGeom.mjGEOM_PLANE
    for b1 in range(model.nbody):
        if not geoms_of[b1]:
            continue
        for b2 in range(b1, model.nbody):
            if not geoms_of[b2] or ((b1 << 16) + b2) in excluded:
                continue
            w1, w2 = weld[b1], weld[b2]
            if w1 == w2:
                continue
            if filterparent and w1 != 0 and w2 != 0 and (w1 == weld[parent[w2]] or w2 == weld[parent[w1]]):
                continue
            for g1 in geoms_of[b1]:
                for g2 in geoms_of[b2]:
                    if model.geom_type[g1] == plane and model.geom_type[g2] == plane:
                        continue
                    if (model.geom_contype[g1] & model.geom_conaffinity[g2]) or (
                        model.geom_contype[g2] & model.geom_conaffinity[g1]
                    ):
                        pairs.add((min(g1, g2), max(g1, g2)))
    return sorted(pairs)


def exclude_body_pairs(mspec: mujoco.MjSpec, rules: tuple[tuple[str, str], ...]) -> int:
    """Add `<exclude>` pairs for every body matching regex A against every body matching B.

    The world body is named "world" (floor); the table is body `TABLE_BODY`.
    MJX evaluates every candidate pair every step, so tasks drop pairs that
    cannot matter (e.g. hands vs floor). Returns the number of pairs added.
    """
    import re

    names = [b.name for b in mspec.bodies]
    added = 0
    seen: set[tuple[str, str]] = set()
    for rule_a, rule_b in rules:
        ra, rb = re.compile(rule_a), re.compile(rule_b)
        for a in names:
            for b in names:
                key = (min(a, b), max(a, b))
                if a != b and ra.search(a) and rb.search(b) and key not in seen:
                    seen.add(key)
                    ex = mspec.add_exclude()
                    ex.bodyname1, ex.bodyname2 = a, b
                    added += 1
    return added
