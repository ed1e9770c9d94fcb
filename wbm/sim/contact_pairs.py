"""What the candidate collision pairs of a scene cost in MJX, and which of them ever touch.

MJX (`impl="jax"`) evaluates every candidate geom pair every step, whether the
geoms are near or not, and sizes its contact buffer and constraint rows from
them (`mujoco.mjx._src.collision_driver`): a pair owns `ncon` contact slots (its
collision function's fixed output: 1 for sphere-plane or capsule-capsule, 2 for
capsule-box, 4 for plane-box or box-box), and each slot owns constraint rows
(pyramidal cone: `2 (condim - 1)`, condim 1: 1; elliptic: `condim`).

* `pair_costs(model)`: one `PairCost` per candidate pair, in MJX's own order.
* `group_costs(model, costs, label)`: the same summed per pair group, e.g.
  "soles - floor", where `label(model, geom1, geom2) -> str` names a pair's
  group (`label_by_geom` builds one from a label per geom).
* `ContactProbe`: contacts per pair of a *probe* model (usually the scene with
  nothing pruned) at the states of a simulation that may run a pruned model:
  what a pruned pair would have touched. It copies qpos into its own `MjData`
  and runs MuJoCo C's kinematics and collision only, so it never pushes back.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable

import mujoco
import numpy as np

GeomLabel = Callable[[mujoco.MjModel, int], str]
PairLabel = Callable[[mujoco.MjModel, int, int], str]


@dataclasses.dataclass(frozen=True)
class PairCost:
    """One candidate pair: geom ids (MJX's order: lower geom type first), its contact slots and constraint rows."""

    geom1: int
    geom2: int
    slots: int
    rows: int


def rows_per_contact(model: mujoco.MjModel, condim: int) -> int:
    """Constraint rows one contact slot of dimension `condim` costs under the model's cone."""
    if condim == 1:
        return 1
    if model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL:
        return 2 * (condim - 1)
    return condim


def _pair_condim(model: mujoco.MjModel, g1: int, g2: int, pair_id: int) -> int:
    """The condim MJX gives a pair (`collision_driver._geom_groups`): the explicit pair's, else the
    higher-priority geom's, else the larger."""
    if pair_id > -1:
        return int(model.pair_dim[pair_id])
    p1, p2 = model.geom_priority[g1], model.geom_priority[g2]
    if p1 != p2:
        return int(model.geom_condim[g1] if p1 > p2 else model.geom_condim[g2])
    return int(max(model.geom_condim[g1], model.geom_condim[g2]))


def pair_costs(model: mujoco.MjModel) -> list[PairCost]:
    """Every candidate pair MJX collides each step, with its slots and rows (no `max_geom_pairs` /
    `max_contact_points` numerics: those make the layout dynamic)."""
    from mujoco.mjx._src import collision_driver

    out = []
    for g1, g2, ip in collision_driver.geom_pairs(model):
        types = (mujoco.mjtGeom(int(model.geom_type[g1])), mujoco.mjtGeom(int(model.geom_type[g2])))
        func = collision_driver._COLLISION_FUNC.get(types)
        if func is None:
            raise ValueError(f"MJX has no collision function for geoms {model.geom(g1).name!r} - {model.geom(g2).name!r} {types}")
        condim = _pair_condim(model, int(g1), int(g2), int(ip))
        out.append(PairCost(int(g1), int(g2), int(func.ncon), int(func.ncon) * rows_per_contact(model, condim)))
    return out


def label_by_geom(label: GeomLabel) -> PairLabel:
    """The pair labeller "A - B" of a geom labeller, the two labels in sorted order."""

    def pair(model: mujoco.MjModel, g1: int, g2: int) -> str:
        a, b = sorted((label(model, g1), label(model, g2)))
        return f"{a} - {b}"

    return pair


@dataclasses.dataclass
class GroupCost:
    pairs: int = 0
    slots: int = 0
    rows: int = 0


def group_costs(model: mujoco.MjModel, costs: Iterable[PairCost], label: PairLabel) -> dict[str, GroupCost]:
    """Pairs, slots and rows per pair group, in first-seen order."""
    groups: dict[str, GroupCost] = {}
    for c in costs:
        g = groups.setdefault(label(model, c.geom1, c.geom2), GroupCost())
        g.pairs += 1
        g.slots += c.slots
        g.rows += c.rows
    return groups


@dataclasses.dataclass
class GroupContacts:
    """What one pair group did over the probed states.

    Attributes:
      states: states where at least one pair of the group touched.
      pair_states: (pair, state) combinations in contact.
      contacts: contacts summed over states (MuJoCo C may return several per pair).
      max_depth: the deepest penetration seen (m, >= 0).
    """

    states: int = 0
    pair_states: int = 0
    contacts: int = 0
    max_depth: float = 0.0


class ContactProbe:
    """Counts, per pair group, the contacts of every candidate pair of `model` at the states it is shown.

    `model` must share the simulated model's qpos layout (the same scene with other
    pairs excluded does). `observe(qpos)` runs `mj_kinematics` + `mj_collision` on the
    probe's own data; a contact is MuJoCo C's (signed distance below the geoms' margin,
    0 here: touching or penetrating).
    """

    def __init__(self, model: mujoco.MjModel, label: PairLabel):
        self.model = model
        self.data = mujoco.MjData(model)
        self.label = label
        self.costs = group_costs(model, pair_costs(model), label)
        self.groups: dict[str, GroupContacts] = {name: GroupContacts() for name in self.costs}
        self.states = 0

    def observe(self, qpos: np.ndarray) -> None:
        m, d = self.model, self.data
        if np.shape(qpos) != (m.nq,):
            raise ValueError(f"ContactProbe.observe: qpos has shape {np.shape(qpos)}, the probe model has nq = {m.nq}")
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        self.states += 1
        pairs: dict[tuple[int, int], tuple[int, float]] = {}
        for i in range(d.ncon):
            con = d.contact[i]
            key = (int(min(con.geom1, con.geom2)), int(max(con.geom1, con.geom2)))
            n, depth = pairs.get(key, (0, 0.0))
            pairs[key] = (n + 1, max(depth, -float(con.dist)))
        touched: set[str] = set()
        for (g1, g2), (n, depth) in pairs.items():
            name = self.label(m, g1, g2)
            g = self.groups.setdefault(name, GroupContacts())
            g.pair_states += 1
            g.contacts += n
            g.max_depth = max(g.max_depth, depth)
            touched.add(name)
        for name in touched:
            self.groups[name].states += 1
