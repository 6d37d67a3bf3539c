"""Benchmark of the pymunk rig: steps per second and real-time factor (medians of repeated runs).

Run: ``make bench``, or ``PYTHONPATH=. python bench/bench_sim.py [--repeats N]`` from the repository root.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass

import numpy as np

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.sim import ConeRig

PALM_LENGTH = 0.25
STEPS = 6000


@dataclass(frozen=True)
class Trajectory:
    times: np.ndarray
    positions: np.ndarray


def _median_seconds(run, repeats: int) -> float:
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        timings.append(time.perf_counter() - start)
    return statistics.median(timings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    part = load_parts_library()["rectangle_2to1"]
    rig = ConeRig(part, mu=0.1, palm_length=PALM_LENGTH)
    state = mechanics.state_id(part, 0, Palm.LEFT)

    def hold() -> None:
        rig.place_in_state(state, 1.5, -0.2)
        rig.step(STEPS)

    def tilt_transition() -> None:  # tilting past the boundary at -0.379: a fall and a new rest
        rig.place_in_state(state, 1.5, -0.2)
        rig.command(1.5, -0.45)
        rig.step(STEPS)

    times = np.linspace(0.0, STEPS * rig.dt, 101)
    trajectory = Trajectory(times, np.stack([1.5 + 0.1 * np.sin(times), -0.2 + 0.15 * np.sin(0.7 * times)], -1))

    def follow() -> None:
        rig.place_in_state(state, 1.5, -0.2)
        rig.step(rig.follow(trajectory))

    print(f"pymunk rig, {part.name}, dt = {rig.dt:.6g} s, iterations {rig.iterations}, {STEPS} steps per run, "
          f"median of {args.repeats}")
    for name, run in (("held at rest", hold), ("tilt transition", tilt_transition), ("following", follow)):
        seconds = _median_seconds(run, args.repeats)
        rate = STEPS / seconds
        print(f"  {name:<16} {rate:10.0f} steps/s  {rate * rig.dt:7.0f}x real time")
    rig.place_in_state(state, 1.5, -0.2)
    calls = 2000
    observe = _median_seconds(lambda: [rig.observe() for _ in range(calls)], args.repeats) / calls
    place = _median_seconds(lambda: [rig.place_in_state(state, 1.5, -0.2) for _ in range(calls)], args.repeats) / calls
    print(f"  observe()        {observe * 1e6:10.1f} us per call")
    print(f"  place_in_state() {place * 1e6:10.1f} us per call")


if __name__ == "__main__":
    main()
