"""The robot configurations wbm knows, by name.

Each entry maps a name to a function `build_spec(variant) -> mujoco.MjSpec`
(variant "mjx" or "viewer") and a one-line description; scenes
(`wbm/sim/scene.py`) and `wbm robots` read this table. Adding a robot is one
line in `_ENTRIES`. Builders are imported lazily so that listing the names
imports nothing heavy.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Callable

# name -> (module, builder function, description)
_ENTRIES: dict[str, tuple[str, str, str]] = {
    "g1_dex3": ("robots.g1_dex3.model", "build_spec", "G1 29-DoF + 2 Dex3 hands"),
    "sharpa_bimanual": ("robots.sharpa.model", "build_bimanual_spec", "2 Sharpa Wave hands (22 DoF each) on 6-DoF floating wrists"),
    "sharpa_bimanual": ("robots.sharpa.model", "build_bimanual_spec", "2 Sharpa Wave hands, floating wrists"),
}


def robot_names() -> tuple[str, ...]:
    return tuple(_ENTRIES)


def spec_builder(name: str) -> Callable[..., "object"]:
    """The `build_spec(variant)` function of robot `name`."""
    if name not in _ENTRIES:
        raise KeyError(f"unknown robot {name!r}; known robots: {', '.join(_ENTRIES)}")
    module, function, _ = _ENTRIES[name]
    return getattr(importlib.import_module(module), function)


@dataclasses.dataclass(frozen=True)
class RobotInfo:
    """Counts read from the compiled MJX variant of a robot."""

    name: str
    description: str
    num_joints: int  # hinge + slide joints (free joints not counted)
    num_free_joints: int
    num_actuators: int
    nq: int
    nv: int
    num_bodies: int  # world excluded
    num_collision_geoms: int  # contype or conaffinity != 0
    mass: float  # kg


def robot_info(name: str) -> RobotInfo:
    """Build robot `name` (MJX variant) and count its joints, actuators and geoms."""
    import mujoco
    import numpy as np

    model = spec_builder(name)("mjx").compile()
    jnt = model.jnt_type
    return RobotInfo(
        name=name,
        description=_ENTRIES[name][2],
        num_joints=int(np.sum((jnt == mujoco.mjtJoint.mjJNT_HINGE) | (jnt == mujoco.mjtJoint.mjJNT_SLIDE))),
        num_free_joints=int(np.sum(jnt == mujoco.mjtJoint.mjJNT_FREE)),
        num_actuators=int(model.nu),
        nq=int(model.nq),
        nv=int(model.nv),
        num_bodies=int(model.nbody - 1),
        num_collision_geoms=int(np.sum((model.geom_contype | model.geom_conaffinity) != 0)),
        mass=float(np.sum(model.body_mass)),
    )


def robot_table():
    """Every robot configuration with its joint and actuator counts, as a rich `Table`."""
    from rich.table import Table

    table = Table(title="wbm robots")
    for column in ("name", "joints", "free joints", "actuators", "bodies", "collision geoms", "mass (kg)", "description"):
        table.add_column(column, justify="left" if column in ("name", "description") else "right", no_wrap=column == "name")
    for name in robot_names():
        info = robot_info(name)
        table.add_row(
            info.name,
            str(info.num_joints),
            str(info.num_free_joints),
            str(info.num_actuators),
            str(info.num_bodies),
            str(info.num_collision_geoms),
            f"{info.mass:.2f}",
            info.description,
        )
    return table


def print_robot_table(console=None) -> None:
    """Print `robot_table()` with rich."""
    from rich.console import Console

    (console or Console()).print(robot_table())
