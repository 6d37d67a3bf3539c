"""Benchmark of ``mechanics.stable_states``: median time per query, library parts and random polygons.

Each query is one call at a (phi, beta) drawn at random with the part caught (palm length
0.25 m); the medians are over ``--queries`` configurations, each timed as the mean of
``--inner`` back-to-back calls. Also times ``fall`` (no palm length), ``release_from_state`` (a
random state, palm length 0.25 m: what the planner and tracker call) and ``stable_beta_intervals``.

Run: ``PYTHONPATH=. python bench/bench_stable_states.py [--queries N] [--inner N]`` from the repository root.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from cone_manipulator.core.conventions import catch_limit
from cone_manipulator.core.mechanics import all_states, fall, release_from_state, stable_beta_intervals, stable_states
from cone_manipulator.core.part import Part, load_parts_library, make_part

PALM_LENGTH = 0.25
TARGET_US = 50.0


def regular_ish_polygon(count: int, rng: np.random.Generator) -> Part:
    """A convex polygon near a regular ``count``-gon of radius 3 cm (angles and radii jittered a little)."""
    spacing = 2.0 * math.pi / count
    angles = (np.arange(count) + rng.uniform(-0.2, 0.2, count)) * spacing
    sagitta = (0.6 * spacing) ** 2 / 8.0   # of the shortest chord: a smaller radial jitter keeps every vertex
    radii = 0.03 * (1.0 + rng.uniform(-0.25, 0.25, count) * sagitta)
    return make_part(np.stack([radii * np.cos(angles), radii * np.sin(angles)], -1), name=f"random_{count}")


def configurations(rng: np.random.Generator, count: int) -> list[tuple[float, float]]:
    phis = rng.uniform(0.3, 2.8, count)
    return [(float(phi), float(rng.uniform(-1.0, 1.0) * catch_limit(phi))) for phi in phis]


def median_us(call, configs: list[tuple[float, float]], inner: int) -> float:
    """Median over configurations of the mean time of ``inner`` calls ``call(phi, beta)``, microseconds."""
    timings = []
    for phi, beta in configs:
        call(phi, beta)  # warm the per-part cache
        start = time.perf_counter()
        for _ in range(inner):
            call(phi, beta)
        timings.append((time.perf_counter() - start) / inner * 1e6)
    return statistics.median(timings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=200, help="random (phi, beta) per part")
    parser.add_argument("--inner", type=int, default=20, help="back-to-back calls per configuration")
    args = parser.parse_args()
    rng = np.random.default_rng(2024)
    parts = list(load_parts_library().values())
    parts += [regular_ish_polygon(count, rng) for count in (4, 8, 16, 32, 64, 128, 256)]
    configs = configurations(rng, args.queries)
    print(f"median microseconds per call over {args.queries} random caught (phi, beta), "
          f"palm length {PALM_LENGTH} m (target for stable_states: < {TARGET_US:.0f} us)")
    print(f"{'part':<16} {'N':>4} {'stable_states':>14} {'states':>7} {'fall':>9} {'release':>9} "
          f"{'beta_intervals':>15}")
    for part in parts:
        state = all_states(part)[0]
        thetas = rng.uniform(-math.pi, math.pi, len(configs))
        theta_of = dict(zip(configs, thetas))
        t_stable = median_us(lambda phi, beta: stable_states(part, phi, beta, PALM_LENGTH), configs, args.inner)
        t_fall = median_us(lambda phi, beta: fall(part, phi, beta, theta_of[(phi, beta)]), configs, args.inner)
        states = all_states(part)
        state_of = dict(zip(configs, (states[k] for k in rng.integers(0, len(states), len(configs)))))
        t_release = median_us(lambda phi, beta: release_from_state(part, state_of[(phi, beta)], phi, beta, PALM_LENGTH),
                              configs, args.inner)
        t_intervals = median_us(lambda phi, beta: stable_beta_intervals(part, state, phi, PALM_LENGTH),
                                configs, args.inner)
        mean_states = statistics.mean(len(stable_states(part, phi, beta, PALM_LENGTH)) for phi, beta in configs)
        print(f"{part.name:<16} {part.vertex_count:>4} {t_stable:>14.1f} {mean_states:>7.1f} {t_fall:>9.1f} "
              f"{t_release:>9.1f} {t_intervals:>15.1f}")


if __name__ == "__main__":
    main()
