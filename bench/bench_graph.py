"""Benchmark: shadows and the full transition graph, per library part and for growing vertex counts.

Run: ``python bench/bench_graph.py [--repeats N] [--graph-max-vertices N]``. Prints medians
of repeated runs (wall clock, milliseconds), how many quasi-static falls a graph evaluates
(release points) and in how many vectorised ``mechanics.falls`` calls: the graph finds the
arcs of all boundary paths together, stage by stage, so the calls (each with a fixed
overhead) stay few while the release points grow with the part.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Callable

import numpy as np

from cone_manipulator.core import mechanics
from cone_manipulator.core.graph import DeviceLimits, build_transition_graph
from cone_manipulator.core.part import Part, load_parts_library, make_part
from cone_manipulator.core.regions import compute_shadows

LIMITS = DeviceLimits()


def median_time(action: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def counted_falls(action: Callable[[], object]) -> tuple[int, int]:
    """How many release points ``action`` asks the mechanics' vectorised fall for, and in how many calls."""
    original = mechanics.falls
    points = calls = 0

    def counting(part, phi, *args, **kwargs):
        nonlocal points, calls
        calls += 1
        points += int(np.size(phi))
        return original(part, phi, *args, **kwargs)

    mechanics.falls = counting
    try:
        action()
    finally:
        mechanics.falls = original
    return points, calls


def near_regular_part(vertices: int, seed: int) -> Part:
    """A convex near-regular polygon of radius 2 cm (jittered, still strictly convex) with a perturbed CG."""
    rng = np.random.default_rng(seed)
    step = 2.0 * math.pi / vertices
    angles = (np.arange(vertices) + rng.uniform(-0.25, 0.25, vertices)) * step
    radii = 0.02 * (1.0 + 0.2 * step ** 2 * rng.uniform(-1.0, 1.0, vertices))
    points = np.stack([radii * np.cos(angles), radii * np.sin(angles)], -1)
    cg = points.mean(axis=0) + 0.002 * rng.uniform(-1.0, 1.0, 2)
    part = make_part(points, center_of_gravity=cg, name=f"near_regular_{vertices}")
    if part.vertex_count != vertices:
        raise RuntimeError(f"the jittered {vertices}-gon lost hull vertices ({part.vertex_count} left)")
    return part


def report(part: Part, repeats: int, with_graph: bool) -> None:
    shadows = median_time(lambda: compute_shadows(part, LIMITS.palm_length), repeats)
    line = f"{part.name:<18} {part.vertex_count:>4} {shadows * 1e3:>10.1f}"
    if with_graph:
        # Each build is timed; the first is also counted (counting adds a wrapper call per fall call), so a
        # large part's graph is built once.
        graphs, times = [], []
        for repeat in range(repeats):
            began = time.perf_counter()
            if repeat == 0:
                points, calls = counted_falls(lambda: graphs.append(build_transition_graph(part, LIMITS)))
            else:
                build_transition_graph(part, LIMITS)
            times.append(time.perf_counter() - began)
        graph, seconds = graphs[0], statistics.median(times)
        line += (f" {seconds * 1e3:>10.1f} {points:>8} {calls:>6} {len(graph.all_arcs):>6} {len(graph.arcs):>5}"
                 f" {1e6 * seconds / points:>8.1f}")
    print(line, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs per measurement (median)")
    parser.add_argument("--graph-max-vertices", type=int, default=32,
                        help="largest vertex count whose full graph is timed (shadows are timed up to 256)")
    args = parser.parse_args()
    header = (f"{'part':<18} {'hull':>4} {'shadows ms':>10} {'graph ms':>10} {'falls':>8} {'calls':>6} {'arcs':>6}"
              f" {'kept':>5} {'us/fall':>8}")
    print("Library parts (default device limits):")
    print(header)
    for part in load_parts_library().values():
        report(part, args.repeats, True)
    print("\nGrowth, near-regular convex polygons with a perturbed CG:")
    print(header)
    for vertices in (4, 8, 16, 32, 64, 128, 256):
        repeats = args.repeats if vertices <= 16 else 1
        report(near_regular_part(vertices, seed=vertices), repeats, vertices <= args.graph_max_vertices)


if __name__ == "__main__":
    main()
