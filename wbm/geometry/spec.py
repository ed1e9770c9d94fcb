"""Objects as primitive rigid parts joined by hinges.

A demo's `K` parts are the parts of all its objects, flattened in order
(object 0's parts, then object 1's, ...); `object_pos (T, K, 3)` and contacts
index that flat list. A part's frame is its geometric centre with the
primitive's canonical axes (a cylinder's or capsule's axis is local z); its
centre of mass is at the frame origin (uniform density).

Sizes follow MuJoCo:
  box      (hx, hy, hz) half extents
  cylinder (radius, half_height)
  capsule  (radius, half_length of the cylindrical part)
  sphere   (radius,)
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from wbm.errors import WbmError

SHAPES = {"box": 3, "cylinder": 2, "capsule": 2, "sphere": 1}


class GeometryError(WbmError, ValueError):
    """An object description is malformed (names the object, field and expectation)."""


@dataclasses.dataclass(frozen=True)
class PartSpec:
    """One rigid primitive part.

    Attributes:
      name: unique within its object.
      shape: one of `SHAPES`.
      size: MuJoCo size tuple for the shape (see module docstring).
      mass: kg.
      rgba: display colour.
      friction: sliding friction coefficient used by the simulator.
    """

    name: str
    shape: str
    size: tuple[float, ...]
    mass: float
    rgba: tuple[float, float, float, float] = (0.8, 0.5, 0.2, 1.0)
    friction: float = 1.0

    def bounding_radius(self) -> float:
        """Radius of the smallest origin-centred sphere holding the part (m).

        Also the torque scale `rc` of the part's wrenches (facts: CHORD sec. 3.1).
        """
        s = self.size
        if self.shape == "box":
            return math.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)
        if self.shape == "cylinder":
            return math.sqrt(s[0] ** 2 + s[1] ** 2)
        if self.shape == "capsule":
            return s[0] + s[1]
        return s[0]

    def volume(self) -> float:
        s = self.size
        if self.shape == "box":
            return 8.0 * s[0] * s[1] * s[2]
        if self.shape == "cylinder":
            return math.pi * s[0] ** 2 * 2.0 * s[1]
        if self.shape == "capsule":
            return math.pi * s[0] ** 2 * 2.0 * s[1] + 4.0 / 3.0 * math.pi * s[0] ** 3
        return 4.0 / 3.0 * math.pi * s[0] ** 3


@dataclasses.dataclass(frozen=True)
class HingeSpec:
    """A revolute joint between two parts of one object.

    Attributes:
      name: joint name (unique within the object).
      parent: parent part name.
      child: child part name.
      pos_parent: joint position in the parent part frame `(3,)` (m).
      axis_parent: joint axis in the parent part frame `(3,)`.
      child_pos_parent: child part frame origin in the parent frame at angle 0 `(3,)`.
      child_quat_parent: child part orientation in the parent frame at angle 0, wxyz `(4,)`.
      range: joint limits (rad).
    """

    name: str
    parent: str
    child: str
    pos_parent: tuple[float, float, float]
    axis_parent: tuple[float, float, float]
    child_pos_parent: tuple[float, float, float]
    child_quat_parent: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    range: tuple[float, float] = (0.0, math.pi / 2)
    damping: float = 0.05


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """An object: parts (the first is the root, a free body) and hinges between them."""

    name: str
    parts: tuple[PartSpec, ...]
    hinges: tuple[HingeSpec, ...] = ()

    @property
    def root(self) -> PartSpec:
        return self.parts[0]

    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    def validate(self, where: str = "object") -> None:
        """Raise `GeometryError` on a malformed description."""
        label = f"{where} '{self.name}'"
        if not self.parts:
            raise GeometryError(f"{label}: 'parts' is empty, expected at least one part")
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise GeometryError(f"{label}: part names {names} are not unique")
        for p in self.parts:
            if p.shape not in SHAPES:
                raise GeometryError(f"{label}: part '{p.name}' has shape '{p.shape}', expected one of {sorted(SHAPES)}")
            if len(p.size) != SHAPES[p.shape] or any(not (v > 0.0) for v in p.size):
                raise GeometryError(
                    f"{label}: part '{p.name}' size {p.size} must be {SHAPES[p.shape]} positive numbers for a {p.shape}"
                )
            if not (p.mass > 0.0):
                raise GeometryError(f"{label}: part '{p.name}' mass {p.mass} must be > 0")
        children = set()
        for h in self.hinges:
            for role, part in (("parent", h.parent), ("child", h.child)):
                if part not in names:
                    raise GeometryError(f"{label}: hinge '{h.name}' {role} '{part}' is not one of the parts {names}")
            if h.child == names[0]:
                raise GeometryError(f"{label}: hinge '{h.name}' makes the root part '{names[0]}' a child")
            if h.child in children:
                raise GeometryError(f"{label}: part '{h.child}' is the child of more than one hinge")
            children.add(h.child)
            if not (h.range[0] < h.range[1]):
                raise GeometryError(f"{label}: hinge '{h.name}' range {h.range} must be increasing")
        loose = set(names[1:]) - children
        if loose:
            raise GeometryError(f"{label}: parts {sorted(loose)} are attached by no hinge (only the first part is free)")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any], where: str = "object") -> "ObjectSpec":
        try:
            parts = tuple(
                PartSpec(
                    name=str(p["name"]),
                    shape=str(p["shape"]),
                    size=tuple(float(v) for v in p["size"]),
                    mass=float(p["mass"]),
                    rgba=tuple(float(v) for v in p.get("rgba", (0.8, 0.5, 0.2, 1.0))),
                    friction=float(p.get("friction", 1.0)),
                )
                for p in d["parts"]
            )
            hinges = tuple(
                HingeSpec(
                    name=str(h["name"]),
                    parent=str(h["parent"]),
                    child=str(h["child"]),
                    pos_parent=tuple(float(v) for v in h["pos_parent"]),
                    axis_parent=tuple(float(v) for v in h["axis_parent"]),
                    child_pos_parent=tuple(float(v) for v in h["child_pos_parent"]),
                    child_quat_parent=tuple(float(v) for v in h.get("child_quat_parent", (1.0, 0.0, 0.0, 0.0))),
                    range=tuple(float(v) for v in h.get("range", (0.0, math.pi / 2))),
                    damping=float(h.get("damping", 0.05)),
                )
                for h in d.get("hinges", ())
            )
            spec = ObjectSpec(name=str(d["name"]), parts=parts, hinges=hinges)
        except (KeyError, TypeError, ValueError) as e:
            raise GeometryError(f"{where}: cannot read object description ({type(e).__name__}: {e})") from None
        spec.validate(where)
        return spec


def objects_to_json(objects: tuple[ObjectSpec, ...]) -> str:
    """Serialize a tuple of objects (stored in files as a JSON string, never a pickle)."""
    return json.dumps([o.to_dict() for o in objects])


def objects_from_json(text: str, where: str = "objects") -> tuple[ObjectSpec, ...]:
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise GeometryError(f"{where}: not valid JSON ({e})") from None
    if not isinstance(raw, list):
        raise GeometryError(f"{where}: expected a JSON list of objects, got {type(raw).__name__}")
    return tuple(ObjectSpec.from_dict(d, where=f"{where}[{i}]") for i, d in enumerate(raw))
