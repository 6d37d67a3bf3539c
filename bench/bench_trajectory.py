"""Benchmark: time-parameterising a 20-waypoint joint path (median of repeated runs).

Run: ``make bench``, or ``PYTHONPATH=. python bench/bench_trajectory.py`` from the repository root.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from cone_manipulator.core.trajectory import DEFAULT_SAMPLE_PERIOD, time_parameterise

REPEATS = 200
WAYPOINT_COUNT = 20


def main() -> None:
    """Print the median time to parameterise a random 20-waypoint path with holds."""
    rng = np.random.default_rng(0)
    waypoints = np.column_stack([rng.uniform(0.5, 2.5, WAYPOINT_COUNT), rng.uniform(-1.0, 1.0, WAYPOINT_COUNT)])
    holds = np.where(rng.random(WAYPOINT_COUNT) < 0.5, 2.0, 0.0)
    for merge in (False, True):
        durations = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            trajectory = time_parameterise(waypoints, holds, max_velocity=(0.5, 0.2), max_acceleration=(1.0, 0.5),
                                           sample_period=DEFAULT_SAMPLE_PERIOD, merge_collinear=merge)
            durations.append(time.perf_counter() - start)
        print(f"time_parameterise, {WAYPOINT_COUNT} waypoints, merge_collinear={merge}: "
              f"median {statistics.median(durations) * 1e3:.3f} ms over {REPEATS} runs "
              f"({len(trajectory.times)} points, {trajectory.duration:.1f} s trajectory)")


if __name__ == "__main__":
    main()
