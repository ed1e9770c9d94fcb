"""Candidate-pair costs, the contact probe, and the pairs the training scenes keep (counts from the models)."""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np
import pytest
from mujoco import mjx
from mujoco.mjx._src import collision_driver

from robots.g1_dex3 import constants as g1c
from robots.g1_dex3 import model as g1
from robots.sharpa import model as sharpa_model
from wbm.geometry.spec import ObjectSpec, PartSpec
from wbm.sim import scene as S
from wbm.sim.contact_pairs import ContactProbe, group_costs, label_by_geom, pair_costs, rows_per_contact

ROOT = pathlib.Path(__file__).resolve().parents[2]
BOX_LIFT = ROOT / "data" / "demos" / "box_lift.npz"
BOX_LIFT_PLAN = ROOT / "data" / "plans" / "box_lift.plan.npz"
BOX = ObjectSpec("box", (PartSpec("body", "box", (0.05, 0.05, 0.05), 0.5),))


def _pairs(model: mujoco.MjModel) -> set[tuple[str, str]]:
    """Candidate pairs as sorted geom-name pairs."""
    return {tuple(sorted((model.geom(c.geom1).name, model.geom(c.geom2).name))) for c in pair_costs(model)}


def _geoms(model: mujoco.MjModel, prefix: str) -> list[str]:
    return [model.geom(g).name for g in range(model.ngeom) if model.geom(g).name.startswith(prefix) and model.geom_contype[g]]


# ---------------------------------------------------------------------------
# Costs and the probe
# ---------------------------------------------------------------------------


def test_pair_costs_are_mjx_layout_and_hand_computed():
    # G1 + table + box, nothing excluded: MJX's own contact buffer and contact rows.
    m = S.compile_scene(S.SceneSpec(robot="g1_dex3", objects=(BOX,), table=S.TableSpec()), "mjx")
    costs = pair_costs(m)
    dims = collision_driver.make_condim(m)
    assert len(costs) == 101
    assert sum(c.slots for c in costs) == len(dims) == mjx.make_data(mjx.put_model(m))._impl.contact.dist.shape[0] == 182
    assert sum(c.rows for c in costs) == sum(rows_per_contact(m, int(d)) for d in dims)
    # By hand: a sphere on a plane is 1 contact, condim 3 under a pyramidal cone 2 x (3 - 1) = 4 rows;
    # capsule-plane 2 contacts, box-plane and box-box 4.
    label = label_by_geom(lambda model, g: "floor" if model.geom(g).name == "floor" else model.geom(g).name.split("_", 1)[-1])
    groups = group_costs(m, costs, label)
    assert dataclasses.astuple(groups["floor - foot_heel_in_collision"]) == (2, 2, 8)  # two feet
    assert dataclasses.astuple(groups["floor - shin_collision"]) == (2, 4, 16)
    assert dataclasses.astuple(groups["box/body - floor"]) == (1, 4, 16)
    assert dataclasses.astuple(groups["hand_palm_collision - table"]) == (2, 8, 32)


def test_the_probe_counts_what_touches_and_only_that():
    m = S.compile_scene(S.SceneSpec(robot=None, objects=(BOX,)), "mjx")
    probe = ContactProbe(m, label_by_geom(lambda model, g: model.geom(g).name))
    qpos = m.qpos0.copy()
    qpos[2] = 0.05 - 0.002  # 2 mm into the floor, flat: MuJoCo C's box-plane gives the 4 corners
    probe.observe(qpos)
    qpos[2] = 0.06  # 1 cm above: nothing
    probe.observe(qpos)
    g = probe.groups["box/body - floor"]
    assert probe.states == 2 and g.states == 1 and g.pair_states == 1 and g.contacts == 4
    assert g.max_depth == pytest.approx(0.002, abs=1e-6)
    with pytest.raises(ValueError, match="nq"):
        probe.observe(qpos[:3])


# ---------------------------------------------------------------------------
# The training scenes keep what their tasks need and drop what never touches
# ---------------------------------------------------------------------------


def test_the_tracking_scene_is_the_soles_on_the_floor():
    from wbm.tracker.config import TrackerEnvConfig
    from wbm.tracker.task import tracker_scene

    m = tracker_scene(TrackerEnvConfig()).compile()
    soles = [n for n in g1.collision_geom_names() if "foot" in n]
    assert len(soles) == 8
    assert _pairs(m) == {tuple(sorted(("floor", s))) for s in soles}


@pytest.fixture(scope="module")
def sharpa_scene():
    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.reference import load_sharpa_reference
    from wbm.residual.sharpa_task import CONTROL_HZ, task_scene

    cfg = sharpa_residual_config(str(BOX_LIFT))
    return cfg, task_scene(load_sharpa_reference(BOX_LIFT, CONTROL_HZ, playback_speed=cfg.playback_speed), cfg)


def test_the_sharpa_scene_keeps_every_link_on_the_objects_and_hand_on_hand(sharpa_scene):
    from wbm.residual.sharpa_task import build_model

    cfg, scene = sharpa_scene
    m = build_model(scene, cfg.hand_table_collision, cfg.hand_self_collision, cfg.inter_finger_collision,
                    cfg.object_floor_collision, cfg.inter_finger_tip_collision)
    pairs = _pairs(m)
    (box,) = [S.part_body_name(o, p) for o in scene.objects for p in o.parts]
    left, right = _geoms(m, "left_"), _geoms(m, "right_")
    assert len(left) == len(right) == 23
    # Every link of both hands against the object; the object on the table.
    assert {tuple(sorted((g, box))) for g in left + right} <= pairs
    assert tuple(sorted((box, S.TABLE_GEOM))) in pairs
    # Hand against hand: the 7 x 7 palm-capsule and fingertip pairs.
    hand_hand = {tuple(sorted(p)) for p in sharpa_model.self_collision_pairs(hand_hand=True, inter_finger=False)}
    assert len(hand_hand) == 49 and hand_hand <= pairs
    # Neighbouring fingers meet through their phalanges, not their tips (measured: the tips 3 pair-states in 3,863).
    phalanges = {tuple(sorted(p)) for p in sharpa_model.self_collision_pairs(False, True, inter_finger_tips=False)}
    tips = {tuple(sorted(p)) for p in sharpa_model.self_collision_pairs(False, True)} - phalanges
    assert len(phalanges) == 2 * 5 and len(tips) == 2 * 15
    assert phalanges <= pairs and not (tips & pairs)
    assert all("fingertip" not in g for p in phalanges for g in p)
    # Nothing on the floor: the hands never reach it and the box cannot pass the table plane; no hand on the table.
    assert not any(S.FLOOR_GEOM in p for p in pairs)
    assert not any(S.TABLE_GEOM in p and box not in p for p in pairs)
    assert len(pairs) == 23 * 2 + 1 + 49 + 10
    # The box table keeps the object on the floor (a box can fall off a slab); the trained set is all of it.
    slab = dataclasses.replace(scene, table=dataclasses.replace(scene.table, collision="box"))
    assert tuple(sorted((box, S.FLOOR_GEOM))) in _pairs(build_model(slab, False))
    trained = _pairs(build_model(scene, False, True))
    assert trained - pairs == tips | {tuple(sorted((box, S.FLOOR_GEOM)))}


def test_the_g1_residual_scene_keeps_the_dex3_links_on_the_objects_and_the_soles_on_the_floor():
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_reference import load_g1_reference
    from wbm.residual.g1_task import CONTROL_HZ, build_model

    cfg = g1_residual_config(str(BOX_LIFT), str(BOX_LIFT_PLAN))
    scene = load_g1_reference(BOX_LIFT, BOX_LIFT_PLAN, CONTROL_HZ).scene_spec("g1_dex3")
    m = build_model(scene, cfg.hand_table_collision, cfg.body_object_collision, cfg.object_floor_collision)
    pairs = _pairs(m)
    (box,) = [S.part_body_name(o, p) for o in scene.objects for p in o.parts]
    dex3 = [n for n in g1.collision_geom_names() if "_hand_" in n]
    soles = [n for n in g1.collision_geom_names() if "foot" in n]
    assert len(dex3) == 2 * 10 and len(g1c.HAND_CONTACT_LINKS_LEFT) == 7
    assert {tuple(sorted((g, box))) for g in dex3} <= pairs
    assert {tuple(sorted((g, S.FLOOR_GEOM))) for g in soles} <= pairs
    assert tuple(sorted((box, S.TABLE_GEOM))) in pairs
    robot = set(g1.collision_geom_names())
    on_floor = {g for p in pairs if S.FLOOR_GEOM in p for g in p if g in robot}
    assert on_floor == set(soles)
    assert not any(S.TABLE_GEOM in p and (set(p) & robot) for p in pairs)
    # The box keeps the floor: the slab table has an edge, and evaluation episodes run on after a drop.
    assert tuple(sorted((box, S.FLOOR_GEOM))) in pairs
    assert len(pairs) == 20 + 8 + 2
