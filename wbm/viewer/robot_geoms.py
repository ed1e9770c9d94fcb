"""The robots as drawable geoms: meshes in their geom frame, and their world poses per frame.

One MuJoCo model per robot (`viewer_model`: the scene of `wbm.sim.scene` with
the robot alone, viewer variant) gives both the geometry and the kinematics:
set qpos, `mj_kinematics`, read `geom_xpos` / `geom_xmat`. The G1 is drawn
with the URDF's visual meshes (example-robot-data); a robot without visual
geoms (the Sharpa hands) with its collision primitives. The same model is the
offscreen renderer's (`render.py`), so mesh ids agree.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from wbm.math import matrix_to_quat
from wbm.sim.scene import SceneSpec, build_scene
from wbm.viewer.meshes import primitive_mesh

_MJ_SHAPES = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
}


@dataclasses.dataclass(frozen=True, eq=False)
class Geometry:
    """A shape in its own frame.

    Attributes:
      key: unique name of the shape (instances of one key share it in the browser).
      vertices: `(V, 3)` float32, the shape's frame.
      faces: `(F, 3)` int32.
      shape: "mesh", "box", "sphere", "capsule", "cylinder" or "cone".
      size: MuJoCo size of a primitive; () for meshes.
      mj_mesh: `(robot, mesh id)` in `viewer_model(robot)` for MuJoCo meshes, else None.
    """

    key: str
    vertices: np.ndarray
    faces: np.ndarray
    shape: str
    size: tuple[float, ...] = ()
    mj_mesh: tuple[str, int] | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class RobotGeoms:
    """The drawn geoms of one robot model.

    Attributes:
      robot: the `robots.registry` name.
      geom_ids: `(G,)` geom ids in `viewer_model(robot)`.
      geoms: the G geometries (same order).
      rgba: `(G, 4)` display colours (opaque).
      body_names: the G parent body names.
    """

    robot: str
    geom_ids: np.ndarray
    geoms: tuple[Geometry, ...]
    rgba: np.ndarray
    body_names: tuple[str, ...]


@functools.lru_cache(maxsize=4)
def viewer_model(robot: str | None) -> mujoco.MjModel:
    """The robot alone on the floor (`build_scene(SceneSpec(robot), "viewer")`), cached."""
    return build_scene(SceneSpec(robot=robot), "viewer").compile()


def _robot_body_mask(model: mujoco.MjModel) -> np.ndarray:
    """`(ngeom,)` True for geoms on a robot body (not the world)."""
    return model.geom_bodyid != 0


@functools.lru_cache(maxsize=4)
def robot_geoms(robot: str) -> RobotGeoms:
    """Visual geoms (contype = conaffinity = 0, meshes) of `robot`, or its collision
    geoms when it has no visual ones."""
    model = viewer_model(robot)
    on_robot = _robot_body_mask(model)
    visual = on_robot & (model.geom_contype == 0) & (model.geom_conaffinity == 0)
    chosen = np.flatnonzero(visual if visual.any() else on_robot)
    ids, geoms, rgba, bodies = [], [], [], []
    for g in chosen:
        gtype = int(model.geom_type[g])
        if gtype == int(mujoco.mjtGeom.mjGEOM_MESH):
            mesh_id = int(model.geom_dataid[g])
            v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
            f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
            geom = Geometry(
                key=f"{robot}/mesh/{model.mesh(mesh_id).name or mesh_id}",
                vertices=np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float32),
                faces=np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int32),
                shape="mesh",
                mj_mesh=(robot, mesh_id),
            )
        elif gtype in _MJ_SHAPES:
            shape = _MJ_SHAPES[gtype]
            n = {"box": 3, "sphere": 1, "capsule": 2, "cylinder": 2}[shape]
            size = tuple(float(s) for s in model.geom_size[g][:n])
            verts, faces = primitive_mesh(shape, size)
            geom = Geometry(key=f"{shape}/" + ",".join(f"{s:.5f}" for s in size), vertices=verts, faces=faces, shape=shape, size=size)
        else:
            continue  # planes, hfields, ellipsoids: none on our robots
        ids.append(int(g))
        geoms.append(geom)
        color = np.array(model.geom_rgba[g], dtype=np.float64)
        if model.geom_matid[g] >= 0 and np.allclose(color, 0.5):  # MuJoCo's default rgba: the material has the colour
            color = np.array(model.mat_rgba[model.geom_matid[g]], dtype=np.float64)
        color[3] = 1.0
        rgba.append(color)
        bodies.append(model.body(int(model.geom_bodyid[g])).name)
    return RobotGeoms(robot, np.asarray(ids, dtype=np.int64), tuple(geoms), np.asarray(rgba), tuple(bodies))


def robot_qpos(
    robot: str,
    base_names: tuple[str, ...],
    base_pos: np.ndarray,
    base_quat: np.ndarray,
    joint_names: tuple[str, ...],
    joint_pos: np.ndarray,
    where: str,
) -> np.ndarray:
    """qpos `(T, nq)` of `viewer_model(robot)` from named bases and joints.

    Args:
      base_names: B bodies carrying a free joint (the G1's "pelvis"; the Sharpa palms).
      base_pos, base_quat: `(T, B, 3)`, `(T, B, 4)` world, wxyz.
      joint_names: J hinge joint names; `joint_pos (T, J)` rad.
      where: file name for errors.
    Joints not named keep the model's `qpos0`.
    """
    model = viewer_model(robot)
    T = joint_pos.shape[0]
    qpos = np.tile(model.qpos0, (T, 1))
    for b, name in enumerate(base_names):
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0 or model.body_jntnum[bid] < 1 or model.jnt_type[model.body_jntadr[bid]] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"{where}: base_names[{b}] = {name!r} is not a free-floating body of robot {robot!r}")
        adr = model.jnt_qposadr[model.body_jntadr[bid]]
        qpos[:, adr : adr + 3] = base_pos[:, b]
        qpos[:, adr + 3 : adr + 7] = base_quat[:, b] / np.linalg.norm(base_quat[:, b], axis=-1, keepdims=True)
    for j, name in enumerate(joint_names):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"{where}: joint_names[{j}] = {name!r} is not a joint of robot {robot!r}")
        qpos[:, model.jnt_qposadr[jid]] = joint_pos[:, j]
    return qpos


def geom_poses(robot: str, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the drawn geoms on every frame: `(T, G, 3)`, `(T, G, 4)` wxyz."""
    model = viewer_model(robot)
    ids = robot_geoms(robot).geom_ids
    data = mujoco.MjData(model)
    T = qpos.shape[0]
    pos = np.empty((T, len(ids), 3))
    mat = np.empty((T, len(ids), 9))
    for t in range(T):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        pos[t] = data.geom_xpos[ids]
        mat[t] = data.geom_xmat[ids]
    return pos, matrix_to_quat(mat.reshape(T, len(ids), 3, 3))


def subtree_geoms(robot: str, root_body: str) -> np.ndarray:
    """Indices into `robot_geoms(robot).geoms` of the geoms on `root_body` and its descendants."""
    model = viewer_model(robot)
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root_body)
    if root < 0:
        raise ValueError(f"robot {robot!r} has no body {root_body!r}")
    rg = robot_geoms(robot)
    out = []
    for g, gid in enumerate(rg.geom_ids):
        b = int(model.geom_bodyid[gid])
        while b not in (0, root):
            b = int(model.body_parentid[b])
        if b == root:
            out.append(g)
    return np.asarray(out, dtype=np.int64)


def body_poses_at(robot: str, qpos: np.ndarray, bodies: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """World poses of `bodies` on every frame of `qpos (T, nq)`: `(T, B, 3)`, `(T, B, 4)` wxyz."""
    model = viewer_model(robot)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    if min(ids) < 0:
        raise ValueError(f"robot {robot!r} lacks some of the bodies {bodies}")
    data = mujoco.MjData(model)
    pos = np.empty((qpos.shape[0], len(ids), 3))
    quat = np.empty((qpos.shape[0], len(ids), 4))
    for t in range(qpos.shape[0]):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        pos[t] = data.xpos[ids]
        quat[t] = data.xquat[ids]
    return pos, quat
