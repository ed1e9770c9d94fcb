"""`wbm robots`."""

from __future__ import annotations

import dataclasses

from robots.registry import robot_table
from wbm.terminal import console, print_table


@dataclasses.dataclass(frozen=True)
class Robots:
    """List the robot configurations with their joint and actuator counts."""

    def run(self) -> None:
        print_table(robot_table(), console())
