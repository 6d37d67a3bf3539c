"""``cone-manipulator simulate``: the paper's experiments on the simulated rig (no ROS needed).

Subcommands (see :mod:`cone_manipulator.core.experiments`):

- ``trial``: the paper's trial, 50 runs of one plan at mu = 0.19 from random positions;
- ``sweep``: every plan between ordered pairs of states at mu from 0 to 0.3 (``--part all``: every
  library part), each plan labelled robust, sensitive or other;
- ``agreement``: simulated falls against the model's targets, by energy margin.

Plans use the planner settings of ``--params`` (default: the package's params file, as the nodes and
``cone-manipulator plan`` do). Each writes ``<name>.json`` (every trial and a summary), ``<name>.csv``
and ``<name>.png`` into ``--out`` and prints a summary; a progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Sequence, TextIO

from cone_manipulator.core import experiments
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import PlannerSettings
from cone_manipulator.plan_command import default_params_file, friction

DEFAULT_OUT = Path("out/simulate")


class ProgressBar:
    """A one-line text progress bar: ``label [#####.....] done/total elapsed``."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        """Draw to ``stream``, by default the ``sys.stderr`` of the moment (not of the import)."""
        self.label, self.stream, self.width = label, sys.stderr if stream is None else stream, width
        self.began = time.perf_counter()
        self._shown = -1

    def __call__(self, done: int, total: int) -> None:
        """Redraw for ``done`` of ``total`` (at most once per percent)."""
        percent = 100 * done // max(total, 1)
        if percent == self._shown and done != total:
            return
        self._shown = percent
        filled = self.width * done // max(total, 1)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} "
                          f"{time.perf_counter() - self.began:5.1f} s")
        if done == total:
            self.stream.write("\n")
        self.stream.flush()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cone-manipulator simulate",
                                     description="Run the paper's experiments on the simulated rig (no ROS needed).")
    sub = parser.add_subparsers(dest="experiment", required=True)
    defaults = argparse.ArgumentDefaultsHelpFormatter      # each option's help shows its default
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--workers", type=int, default=experiments.DEFAULT_WORKERS, help="worker processes")
    common.add_argument("--seed", type=int, default=0, help="seed of the random starts and samples")
    common.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    common.add_argument("--params", type=Path, default=None,
                        help="params file of the planner settings (default config/cone_manipulator.yaml)%(default).0s")
    trial = sub.add_parser("trial", parents=[common], help="the paper's 50-trial experiment", formatter_class=defaults)
    trial.add_argument("--part", default="example", help="library part")
    trial.add_argument("--trials", type=int, default=experiments.PAPER_TRIALS, help="trials")
    trial.add_argument("--mu", type=friction, default=experiments.PAPER_MU, help="friction of the runs")
    trial.add_argument("--mu-max", type=friction, default=experiments.PAPER_MU_MAX, help="friction bound of the plan")
    sweep = sub.add_parser("sweep", parents=[common], help="all-pairs plans against friction", formatter_class=defaults)
    sweep.add_argument("--part", default="example", help="library part, or 'all'")
    sweep.add_argument("--trials", type=int, default=experiments.SWEEP_TRIALS, help="trials per plan and mu")
    sweep.add_argument("--mu", type=friction, nargs="+", default=list(experiments.SWEEP_MUS),
                       help="friction values")
    sweep.add_argument("--mu-max", type=friction, default=experiments.PAPER_MU_MAX, help="friction bound of the plans")
    agreement = sub.add_parser("agreement", parents=[common], help="model against physics, by energy margin",
                               formatter_class=defaults)
    agreement.add_argument("--part", nargs="+", default=list(experiments.AGREEMENT_PARTS), help="library parts")
    agreement.add_argument("--trials", type=int, default=experiments.AGREEMENT_TRANSITIONS,
                           help="transitions sampled")
    agreement.add_argument("--mu", type=friction, default=0.0, help="friction of the runs")
    return parser


def _summary(document: dict[str, Any]) -> str:
    kind = document["experiment"]
    if kind == "trial":
        return (f"{document['part']}: plan {document['plan']} ({', '.join(document['plan_steps'])}), mu_max "
                f"{document['mu_max']:g}, run at mu {document['mu']:g}: {document['successes']}/"
                f"{document['trials']} reached the goal, {document['followed_plan']} in the planned states "
                f"(paper's hardware: {document['paper_hardware']}); {document['elapsed']:.1f} s")
    if kind == "sweep":
        split, verified = document["split"], document["verified_split"]
        return (f"{document['part']}: {document['plans']} plans (mu_max {document['mu_max']:g}), robust "
                f"{split['robust']}, sensitive {split['sensitive']}, other {split['other']}; friction-verified "
                f"{sum(verified.values())} (robust {verified['robust']}, sensitive {verified['sensitive']}, other "
                f"{verified['other']}); {len(document['no_plan'])} pairs without a plan; {document['elapsed']:.1f} s")
    rows = "; ".join(f"{r['bin']}: {r['agree']}/{r['transitions']}" for r in document["by_margin"])
    slipped = sum(r["start_not_held"] for r in document["by_margin"])
    return (f"{document['transitions']} transitions of {', '.join(document['parts'])} at mu {document['mu']:g} "
            f"({slipped} whose start slipped, left out): {rows}; clearly positive (>= {document['clear_margin']:g}): "
            f"{document['clear_agreement']:.1%}; {document['elapsed']:.1f} s")


def cli_main(argv: Sequence[str]) -> int:
    """Run one experiment; write its files; print a summary."""
    args = _parser().parse_args(list(argv))
    if args.workers < 1 or args.trials < 1:
        print("cone-manipulator simulate: --workers and --trials must be at least 1", file=sys.stderr)
        return 2
    try:
        settings = PlannerSettings.from_params_file(args.params or default_params_file())
    except (OSError, ValueError) as exc:
        print(f"cone-manipulator simulate: cannot read the params file: {exc}", file=sys.stderr)
        return 2
    try:      # before the experiment, which can take minutes
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"cone-manipulator simulate: cannot create the output directory: {exc}", file=sys.stderr)
        return 2
    library = load_parts_library()
    names = args.part if isinstance(args.part, list) else (sorted(library) if args.part == "all" else [args.part])
    unknown = [n for n in names if n not in library]
    if unknown:
        print(f"cone-manipulator simulate: unknown part(s) {', '.join(unknown)}; library: {', '.join(library)}",
              file=sys.stderr)
        return 2
    documents = []
    if args.experiment == "trial":
        documents.append(experiments.paper_trial(library[names[0]], args.trials, args.mu, args.mu_max, args.seed,
                                                 args.workers, settings, progress=ProgressBar("trial")))
    elif args.experiment == "sweep":
        for name in names:
            documents.append(experiments.friction_sweep(library[name], args.mu, args.trials, args.mu_max, args.seed,
                                                        args.workers, settings, progress=ProgressBar(f"sweep {name}")))
    else:
        documents.append(experiments.model_agreement(names, args.trials, args.mu, args.seed, args.workers,
                                                     settings, progress=ProgressBar("agreement")))
    for document in documents:
        paths = experiments.write_results(document, args.out)
        print(_summary(document))
        print("  wrote " + ", ".join(str(p) for p in paths))
    return 0
