"""Planner benchmark: one plan and all-pairs plans with the graph (and crossings) built.

Run: .venv/bin/python bench/bench_planner.py [--repeats N]
Prints medians of repeated runs, per library part.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Planner, PlanningError, PlanRequest


def _all_pairs(planner: Planner) -> tuple[int, int]:
    ok = failed = 0
    for start, goal in itertools.permutations(planner.graph.states, 2):
        try:
            planner.plan(PlanRequest(start=start, goal=goal))
            ok += 1
        except PlanningError:
            failed += 1
    return ok, failed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"{'part':<16}{'hull':>5}{'graph s':>9}{'crossings s':>12}{'plan ms':>9}{'all pairs s':>12}{'pairs':>7}")
    for name, part in load_parts_library().items():
        began = time.perf_counter()
        planner = Planner(part)
        graph_time = time.perf_counter() - began
        began = time.perf_counter()
        planner.crossings(0.0)
        crossings_time = time.perf_counter() - began
        states = planner.graph.states
        pairs = list(itertools.permutations(states, 2))
        plan_times = []
        for start, goal in pairs[: min(len(pairs), 20)]:
            for _ in range(args.repeats):
                began = time.perf_counter()
                try:
                    planner.plan(PlanRequest(start=start, goal=goal))
                except PlanningError:
                    pass
                plan_times.append(time.perf_counter() - began)
        all_pairs_times, counts = [], (0, 0)
        for _ in range(max(1, args.repeats // 2)):
            began = time.perf_counter()
            counts = _all_pairs(planner)
            all_pairs_times.append(time.perf_counter() - began)
        print(f"{name:<16}{part.vertex_count:>5}{graph_time:>9.2f}{crossings_time:>12.2f}"
              f"{1e3 * statistics.median(plan_times):>9.2f}{statistics.median(all_pairs_times):>12.2f}"
              f"{counts[0]:>4}/{sum(counts):<3}")


if __name__ == "__main__":
    main()
