"""``cone-manipulator demo``: the product's main job, end to end on the simulated cone.

Placeholder until the planner and driver nodes exist (issue "ROS 2 nodes"):
it says so and exits successfully.
"""

from __future__ import annotations

from typing import Sequence


def cli_main(argv: Sequence[str]) -> int:
    """Print what the demo will do once the nodes exist."""
    del argv
    print("cone-manipulator demo: not available yet. It will bring up the planner and the simulated driver,\n"
          "reorient the example part from a flat left palm to its goal, and write the plan figure and an\n"
          "animation of the execution. Until then: 'cone-manipulator conformance <vectors.json>'.")
    return 0
