"""Planner benchmark: crossings, one plan and all-pairs plans, with the graph built (its time shown apart).

Run: ``PYTHONPATH=. .venv/bin/python bench/bench_planner.py [--repeats N] [--plans-only]`` from the repository root.
Per library part and a near-regular 8-gon, each repeat takes a fresh planner on the already
built graph and times, in this order: its crossings for mu_max 0 and 0.25 (the first call per
mu_max computes them; 0.25 is left out with ``--plans-only``), a first pass of all-pairs plans
(mu_max 0; the planner's path and replay memos start empty), then a second pass (memos warm),
and then every pair once more, each on its own fresh planner given the crossings already found
("cold": every per-planner memo but the crossings empty). Prints medians over the repeats;
"plan ms" is the median of the single plans of a pass. Other jobs on the machine skew wall
clock times: the load averages are printed before and after, and the cold plans' CPU time
(process time) is shown beside them.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import time

from bench_graph import near_regular_part

from cone_manipulator.core.graph import build_transition_graph
from cone_manipulator.core.part import Part, load_parts_library
from cone_manipulator.core.planner import Planner, PlannerSettings, PlanningError, PlanRequest

SETTINGS = PlannerSettings()
FRICTION = 0.25


def _timed(action) -> float:
    began = time.perf_counter()
    action()
    return time.perf_counter() - began


def _plan_once(planner: Planner, start, goal) -> bool:
    """Plan start -> goal (mu_max 0); False when there is no plan."""
    try:
        planner.plan(PlanRequest(start=start, goal=goal))
    except PlanningError:
        return False
    return True


def _cold_plans(part: Part, graph, warm: Planner) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of every pair's plan on a fresh planner holding ``warm``'s crossings."""
    wall, cpu = [], []
    for start, goal in itertools.permutations(graph.states, 2):
        planner = Planner(part, SETTINGS, graph)
        planner._crossings.update(warm._crossings)      # crossings precomputed, the other memos empty
        began, began_cpu = time.perf_counter(), time.process_time()
        _plan_once(planner, start, goal)
        wall.append(time.perf_counter() - began)
        cpu.append(time.process_time() - began_cpu)
    return wall, cpu


def _all_pairs(planner: Planner) -> tuple[list[float], int]:
    """Per-plan seconds of one all-pairs pass (mu_max 0), and how many pairs got a plan."""
    seconds, ok = [], 0
    for start, goal in itertools.permutations(planner.graph.states, 2):
        began = time.perf_counter()
        ok += _plan_once(planner, start, goal)
        seconds.append(time.perf_counter() - began)
    return seconds, ok


def report(part: Part, repeats: int, friction: bool) -> None:
    """One table row for ``part``: medians over ``repeats`` fresh planners (``friction``: time mu_max > 0 too)."""
    began = time.perf_counter()
    graph = build_transition_graph(part, SETTINGS.limits)
    graph_time = time.perf_counter() - began
    rows: dict[str, list[float]] = {key: [] for key in ("mu0", "mu", "plan1", "pairs1", "plan2", "pairs2", "cold",
                                                        "cold_cpu")}
    ok = 0
    for _ in range(repeats):
        planner = Planner(part, SETTINGS, graph)
        rows["mu0"].append(_timed(lambda: planner.crossings(0.0)))
        rows["mu"].append(_timed(lambda: planner.crossings(FRICTION)) if friction else math.nan)
        for tag in ("1", "2"):
            seconds, ok = _all_pairs(planner)
            rows["plan" + tag].append(statistics.median(seconds))
            rows["pairs" + tag].append(sum(seconds))
        wall, cpu = _cold_plans(part, graph, planner)
        rows["cold"].append(statistics.median(wall))
        rows["cold_cpu"].append(statistics.median(cpu))
    median = {key: statistics.median(values) for key, values in rows.items()}
    pairs = len(graph.states) * (len(graph.states) - 1)
    print(f"{part.name:<16}{part.vertex_count:>5}{graph_time:>8.2f}{median['mu0']:>9.2f}{median['mu']:>9.2f}"
          f"{1e3 * median['plan1']:>9.2f}{median['pairs1']:>9.2f}{1e3 * median['plan2']:>9.2f}"
          f"{median['pairs2']:>9.2f}{1e3 * median['cold']:>9.2f}{1e3 * median['cold_cpu']:>9.2f}{ok:>6}/{pairs:<4}",
          flush=True)


def _load() -> str:
    with open("/proc/loadavg", encoding="ascii") as stream:
        return " ".join(stream.read().split()[:3])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="fresh planners per part (medians over them)")
    parser.add_argument("--plans-only", action="store_true",
                        help=f"skip the crossings for mu {FRICTION:g} (plans use mu 0 only; that column shows nan)")
    args = parser.parse_args()
    print(f"load average {_load()}; medians of {args.repeats} repeats; crossings and all-pairs in s, plans in ms")
    print(f"{'':<29}{'crossings':>18}{'first pass':>18}{'second pass':>18}{'cold plan':>18}")
    print(f"{'part':<16}{'hull':>5}{'graph':>8}{'mu 0':>9}{f'mu {FRICTION:g}':>9}{'plan':>9}{'pairs':>9}"
          f"{'plan':>9}{'pairs':>9}{'wall':>9}{'cpu':>9}{'planned':>11}")
    parts = list(load_parts_library().values()) + [near_regular_part(8, seed=8)]
    for part in parts:
        report(part, args.repeats, not args.plans_only)
    print(f"load average {_load()}")


if __name__ == "__main__":
    main()
