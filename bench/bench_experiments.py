"""Benchmark of the paper's 50-trial experiment in simulation (median wall time of repeated runs).

Run: ``make bench``, or ``.venv/bin/python bench/bench_experiments.py [--repeats N] [--workers W]`` from the
repository root. The plan is made once (the planner's graph and crossings are not timed); each repeat
runs the 50 trials, each in a fresh rig, in a pool of worker processes.
"""

from __future__ import annotations

import argparse
import statistics
import time

from cone_manipulator.core import experiments
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Planner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=experiments.DEFAULT_WORKERS)
    parser.add_argument("--trials", type=int, default=experiments.PAPER_TRIALS)
    args = parser.parse_args()
    started = time.perf_counter()
    planner = Planner(load_parts_library()["example"])
    plan = experiments.paper_plan(planner)
    planning = time.perf_counter() - started
    timings, successes = [], []
    for repeat in range(args.repeats):
        began = time.perf_counter()
        document = experiments.paper_trial(trials=args.trials, workers=args.workers, seed=repeat, planner=planner)
        timings.append(time.perf_counter() - began)
        successes.append(document["successes"])
    print(f"paper trial: {experiments.plan_label(plan)}, {args.trials} trials at mu = {experiments.PAPER_MU}, "
          f"{args.workers} workers, median of {args.repeats}")
    print(f"  planning (graph, crossings for mu_max {experiments.PAPER_MU_MAX}, plan): {planning:6.2f} s (once)")
    print(f"  {args.trials} trials: median {statistics.median(timings):6.2f} s "
          f"(min {min(timings):.2f}, max {max(timings):.2f}); successes per repeat: {successes}")


if __name__ == "__main__":
    main()
