"""ROS parameter declarations shared by the nodes: name, default, description, range, read-only.

A range is that of a number, or of every number of an array; rclpy enforces it for single numbers
only, so the nodes check arrays themselves (the planner's speed and acceleration limits in
:class:`~cone_manipulator.core.planner.PlannerSettings`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


@dataclass(frozen=True)
class ParameterSpec:
    """A node parameter: name, default, description, numeric range (of each element of an array), read-only."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        """The ROS parameter descriptor (with a range for numbers)."""
        descriptor = ParameterDescriptor(name=self.name, description=self.description, read_only=self.read_only)
        if self.minimum is not None:
            if isinstance(self.default, int) and not isinstance(self.default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(self.minimum), to_value=int(self.maximum))]
            else:
                descriptor.floating_point_range = [FloatingPointRange(from_value=float(self.minimum),
                                                                      to_value=float(self.maximum))]
        return descriptor
