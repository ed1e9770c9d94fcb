"""A box tilted onto one corner of the table: MJX and MuJoCo C must see the same contacts.

With the table as a box, MJX's box-box collision always returns 4 contacts and repeats a
lone corner 4 times (MuJoCo C returns it once), so the table holds the corner 4x as hard;
on box_lift this alone lifted the box 5 cm higher in MJX than in MuJoCo C for the same
actions (docs/results.md). With the table as a plane both return the corner once.
"""

from __future__ import annotations

import dataclasses

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx
from xla_effort import FAST_COMPILE

from wbm.geometry.spec import ObjectSpec, PartSpec
from wbm.math import quat_from_rotvec
from wbm.sim import scene as S

BOX = ObjectSpec("box", (PartSpec("body", "box", (0.10, 0.12, 0.08), 1.0),))  # box_lift's box


def _corner_down(collision: str):
    """(model, data) with the box turned 0.2 rad about x and 0.15 about y, its lowest corner 0.5 mm into the top."""
    table = S.TableSpec(collision=collision)
    model = S.compile_scene(S.SceneSpec(robot=None, objects=(BOX,), table=table))
    data = mujoco.MjData(model)
    quat = np.asarray(quat_from_rotvec(np.array([0.2, 0.15, 0.0])), np.float64)
    corners = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.12, 0.12) for z in (-0.08, 0.08)])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    lowest = (corners @ rot.reshape(3, 3).T)[:, 2].min()
    data.qpos[:7] = [*table.center_xy, table.height - lowest - 0.0005, *quat]
    mujoco.mj_forward(model, data)
    return model, data


def _table_contacts_c(model, data) -> np.ndarray:
    table = model.geom(S.TABLE_GEOM).id
    return np.array([c.pos for c in data.contact[: data.ncon] if table in (c.geom1, c.geom2)]).reshape(-1, 3)


def _table_contacts_mjx(model, data) -> np.ndarray:
    d = jax.jit(mjx.forward, compiler_options=FAST_COMPILE)(mjx.put_model(model), mjx.put_data(model, data))  # compile-bound: least effort
    c = d._impl.contact
    active = np.asarray(c.dist) < 0
    touches = np.any(np.asarray(c.geom) == model.geom(S.TABLE_GEOM).id, axis=1)
    return np.asarray(c.pos)[active & touches]


@pytest.mark.parametrize("collision", ["plane", "box"])
def test_a_corner_on_the_table_is_one_contact_in_mujoco_c_and_in_mjx_only_on_a_plane(collision):
    model, data = _corner_down(collision)
    c_points = _table_contacts_c(model, data)
    mjx_points = _table_contacts_mjx(model, data)
    assert len(c_points) == 1  # MuJoCo C: the corner, once
    np.testing.assert_allclose(mjx_points, np.broadcast_to(c_points[0], mjx_points.shape), atol=1e-3)  # at the corner (within its 0.5 mm depth)
    if collision == "plane":
        assert len(mjx_points) == 1
    else:
        assert len(mjx_points) == 4  # MJX's box-box: the same corner 4 times (why the Sharpa task uses the plane)


def test_the_plane_table_keeps_the_slab_in_the_viewer_and_rejects_unknown_kinds():
    spec = S.SceneSpec(robot=None, objects=(BOX,), table=S.TableSpec(collision="plane"))
    viewer = S.compile_scene(spec, "viewer")
    assert viewer.geom_type[viewer.geom(S.TABLE_GEOM).id] == mujoco.mjtGeom.mjGEOM_PLANE
    slab = viewer.geom("table_slab").id
    assert viewer.geom_type[slab] == mujoco.mjtGeom.mjGEOM_BOX and viewer.geom_contype[slab] == 0
    with pytest.raises(S.SceneError, match="collision"):
        S.compile_scene(S.SceneSpec(robot=None, objects=(BOX,), table=S.TableSpec(collision="mesh")))


def test_the_sharpa_task_collides_objects_with_a_plane_table():
    """The Sharpa residual task's default: on box_lift the box table let MJX lift the box 5 cm higher than
    MuJoCo C for the same actions and, once a palm pressed the box through the 4 cm slab, throw it (box
    258 rad/s, a wrist 17,600 rad/s); with the plane the two stay within 2.5 cm over the episode, under the
    3.5 cm two C replays part by when the actions differ by N(0, 1e-4) (docs/results.md)."""
    import pathlib

    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.reference import load_sharpa_reference
    from wbm.residual.sharpa_task import CONTROL_HZ, build_model, task_scene

    demo = pathlib.Path(__file__).resolve().parents[2] / "data" / "demos" / "box_lift.npz"
    cfg = sharpa_residual_config(str(demo))
    assert cfg.table_collision == "plane"
    scene = task_scene(load_sharpa_reference(demo, CONTROL_HZ, playback_speed=cfg.playback_speed), cfg)
    model = build_model(scene, cfg.hand_table_collision, cfg.hand_self_collision)
    assert model.geom_type[model.geom(S.TABLE_GEOM).id] == mujoco.mjtGeom.mjGEOM_PLANE
    box = dataclasses.replace(cfg, table_collision="box")
    assert build_model(task_scene(load_sharpa_reference(demo, CONTROL_HZ, playback_speed=cfg.playback_speed), box),
                       False).geom_type[model.geom(S.TABLE_GEOM).id] == mujoco.mjtGeom.mjGEOM_BOX
