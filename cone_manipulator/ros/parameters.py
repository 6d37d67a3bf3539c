"""ROS parameter declarations shared by the nodes: name, default, description, range, read-only.

A range is that of a number, or of every number of an array; rclpy enforces it for single numbers
only, so the nodes check arrays themselves (the planner's speed and acceleration limits in
:class:`~cone_manipulator.core.planner.PlannerSettings`), and bringup checks a params file's values
with :meth:`ParameterSpec.out_of_range` before it starts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from cone_manipulator.ros.process import rcl_error_reason

#: Lower ends of the declared ranges of values that must be positive: times (s), rates (Hz), angles (rad), lengths
#: (m). A range includes its ends, so one from 0 declared 0 valid (``ros2 param describe``, bringup's check of a
#: params file) though the node refuses it.
MIN_TIME, MIN_RATE, MIN_ANGLE, MIN_LENGTH = 1e-3, 1e-3, 1e-4, 1e-4
#: Declared range of the hinge limits: the opening must stay inside (0, pi).
PHI_RANGE = (MIN_ANGLE, math.pi - MIN_ANGLE)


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


def help_text(node: str, summary: str, specs: Sequence[ParameterSpec]) -> str:
    """What ``NODE --help`` prints: the usage, what the node is, and its parameters with defaults and ranges."""
    lines = [f"usage: {node} [--ros-args [-p NAME:=VALUE]... [--params-file FILE] [-r __ns:=NAMESPACE]]", "",
             summary.replace("``", ""), "",
             "parameters (read-only ones only at start; README.md, 'ROS 2 nodes', says more):"]

    def shown(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:.6g}"
        return f"[{', '.join(map(shown, value))}]" if isinstance(value, (list, tuple)) else repr(value)

    for spec in specs:
        bounds = f", in [{spec.minimum:.6g}, {spec.maximum:.6g}]" if spec.minimum is not None else ""
        lines.append(f"  {spec.name} (default {shown(spec.default)}{bounds}{', read-only' if spec.read_only else ''})"
                     f": {spec.description}")
    return "\n".join(lines)


def resolve_topic(node: Any, parameter: str, topic: str) -> str:
    """``node.resolve_topic_name(topic)``, for a topic a parameter gives.

    Raises:
        ValueError: not a valid topic name, naming the parameter and with rcl's reason (rclpy raises its
            ``RCLError``, which the nodes' start did not expect: a traceback).
    """
    try:
        return node.resolve_topic_name(topic)
    except Exception as exc:  # rclpy's RCLError and its own name errors
        raise ValueError(f"{parameter} gives {topic!r}, which is not a valid topic name: "
                         f"{rcl_error_reason(exc)}") from None
