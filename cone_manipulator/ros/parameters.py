"""ROS parameter declarations shared by the nodes: name, default, description, range, read-only.

A range applies to a number, and to every number of an array: rclpy checks it for single numbers
only (rclcpp checks arrays too), so the nodes check arrays with :meth:`ParameterSpec.out_of_range`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

#: Range of each joint's speed limit (``max_velocity``), rad/s. Above it the simulated rig splits every physics
#: step into thousands of pymunk steps (at 1e300 rad/s its physics thread never finished one); below it a plan
#: takes days.
SPEED_LIMIT_RANGE = (1e-3, 10.0)
#: Range of each joint's acceleration limit (``max_acceleration``), rad/s^2 (at 1e-300 every plan failed).
ACCELERATION_LIMIT_RANGE = (1e-3, 100.0)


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

    def out_of_range(self, value: Any) -> str | None:
        """Why ``value`` (a number, or every number of an array) is outside the range; None when inside or no range."""
        if self.minimum is None:
            return None
        values = [value] if isinstance(value, (int, float)) else list(value)
        bad = [v for v in values if not self.minimum <= v <= self.maximum]
        if bad:
            return f"{self.name} values must lie in [{self.minimum:g}, {self.maximum:g}], got {bad[0]!r}"
        return None
