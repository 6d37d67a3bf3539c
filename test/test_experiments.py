"""The paper's experiments in simulation: determinism, the trial, model agreement, the command's files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import asdict, replace

import numpy as np
import pytest

from cone_manipulator.core import experiments as ex, mechanics
from cone_manipulator.core.conventions import Palm
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Planner, PlannerSettings, PlanRequest
from cone_manipulator.core.sim import ConeRig

LIBRARY = load_parts_library()
EXAMPLE = LIBRARY["example"]


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(EXAMPLE)


@pytest.fixture(scope="module")
def paper_plan(planner):
    return ex.paper_plan(planner)


def _without_timing(results) -> list[dict]:
    return [{k: v for k, v in asdict(r).items() if k != "wall_time"} for r in results]


def test_same_seed_same_results_and_parallel_equals_serial(planner, paper_plan):
    specs = ex.plan_trial_specs(planner, paper_plan, [0.0, 0.25], 2, seed=3, experiment="test")
    serial = ex.run_parallel(ex.run_plan_trial, specs, workers=1)
    again = ex.run_parallel(ex.run_plan_trial, ex.plan_trial_specs(planner, paper_plan, [0.0, 0.25], 2, seed=3,
                                                                      experiment="test"), workers=1)
    parallel = ex.run_parallel(ex.run_plan_trial, specs, workers=2)
    assert _without_timing(serial) == _without_timing(again) == _without_timing(parallel)
    other = ex.plan_trial_specs(planner, paper_plan, [0.0], 2, seed=4, experiment="test")
    assert [s.flat_position for s in other] != [s.flat_position for s in specs[:2]]
    # the same random starts at every friction value
    assert [s.flat_position for s in specs[:2]] == [s.flat_position for s in specs[2:]]


def test_the_paper_trial_at_reduced_size_reaches_the_goal_every_time(planner):
    progress = []
    document = ex.paper_trial(trials=6, workers=2, planner=planner, progress=lambda done, total: progress.append(done))
    assert document["plan"] == "flat:e0/left->e1/left"
    assert document["successes"] == document["trials"] == 6, [r.final_state for r in document["results"]]
    assert progress[-1] == 6
    low, high = ex.flat_start_interval(EXAMPLE, Palm.LEFT, 0, float(ex.paper_plan(planner).waypoints[0][0]), 0.25)
    assert all(low <= r.start_position <= high for r in document["results"])


def test_flat_start_interval_is_where_the_rig_accepts_the_part():
    phi = 1.7
    low, high = ex.flat_start_interval(EXAMPLE, Palm.LEFT, 0, phi, 0.25)
    assert 0.0 < low < high < 0.25
    rig = ConeRig(EXAMPLE, mu=0.0, palm_length=0.25)
    for position in (low, 0.5 * (low + high), high):
        rig.place_on_flat_palm(Palm.LEFT, 0, position, phi)
    for position in (low - 1e-4, high + 1e-4):
        with pytest.raises(ValueError):
            rig.place_on_flat_palm(Palm.LEFT, 0, position, phi)


def test_a_flat_start_far_along_the_palm_arrives_at_the_hinge_without_tipping_over():
    # The pentagon lying on edge 2 far out on the flat left palm: with a steeper first tilt the slide
    # ended in an impact at the hinge that tipped it into e3/right at mu = 0.
    pentagon = LIBRARY["pentagon"]
    planner = Planner(pentagon)
    start, goal = mechanics.state_id(pentagon, 2, Palm.LEFT), mechanics.state_id(pentagon, 4, Palm.RIGHT)
    plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True))
    low, high = ex.flat_start_interval(pentagon, Palm.LEFT, 2, float(plan.waypoints[0][0]), 0.25)
    far = low + np.array([0.6, 0.7, 0.8]) * (high - low)       # 0.15 to 0.2 m from the hinge
    specs = [replace(spec, flat_position=float(position)) for spec, position in
             zip(ex.plan_trial_specs(planner, plan, [0.0], 3, seed=0, experiment="test"), far)]
    results = ex.run_parallel(ex.run_plan_trial, specs, workers=2)
    assert [r.final_state for r in results] == [goal.label] * 3, [r.visited for r in results]


def test_a_plan_for_mu_max_reaches_its_goal_with_friction_from_a_flat_start():
    # The pentagon on edge 2 of the flat left palm to e4/right, planned for mu_max 0.25. Before friction-aware flat
    # starts and squeezes, the part stayed put at the flat start's small tilt (mu 0.02), or, closing the cone from
    # the flat start's opening, lifted a contact and rolled into e3/right (mu >= 0.1).
    pentagon = LIBRARY["pentagon"]
    planner = Planner(pentagon)
    start, goal = mechanics.state_id(pentagon, 2, Palm.LEFT), mechanics.state_id(pentagon, 4, Palm.RIGHT)
    plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.25))
    assert plan.friction_problems == ()
    specs = ex.plan_trial_specs(planner, plan, [0.02, 0.1, 0.25], 2, seed=0, experiment="test")
    results = ex.run_parallel(ex.run_plan_trial, specs, workers=2)
    assert [r.final_state for r in results] == [goal.label] * len(specs), [(r.mu, r.visited) for r in results]


def test_the_model_predicts_clear_frictionless_falls():
    """The issue's test: >= 95 % agreement on transitions with a clearly positive margin at mu = 0."""
    specs = ex.transition_specs(["rectangle_2to1", "pentagon", "hex_nut"], 48, seed=0, mu=0.0)
    results = ex.run_parallel(ex.run_transition, specs, workers=2)
    clear = [r for r in results if r.normalised_margin >= ex.CLEAR_MARGIN and r.held_at_start]
    assert len(clear) >= 20
    agreement = sum(r.agrees for r in clear) / len(clear)
    assert agreement >= 0.95, [(r.part, r.source, r.motion, r.model_target, r.final_state) for r in clear
                               if not r.agrees]
    table = ex.agreement_table(results)
    assert [row["bin"] for row in table] == ["<0", "0-0.02", "0.02-0.05", ">=0.05"]
    assert sum(row["transitions"] + row["start_not_held"] for row in table) == len(results)
    assert sum(row["agree"] for row in table) == sum(r.agrees for r in results if r.held_at_start)


def test_margin_bins_and_plan_labels():
    assert [ex.margin_bin(m) for m in (-0.1, 0.0, 0.01, 0.02, 0.049, 0.05, 1.0)] == \
        ["<0", "0-0.02", "0-0.02", "0.02-0.05", "0.02-0.05", ">=0.05", ">=0.05"]
    mus = ex.SWEEP_MUS
    assert ex.label_plan({m: 1.0 for m in mus}) == "robust"
    assert ex.label_plan({m: (1.0 if m <= 0.25 else 0.0) for m in mus}) == "robust"
    assert ex.label_plan({m: (1.0 if m <= 0.02 else 0.2) for m in mus}) == "sensitive"
    assert ex.label_plan({m: (1.0 if m <= 0.1 else 0.0) for m in mus}) == "sensitive"
    assert ex.label_plan({m: (0.5 if m == 0.0 else 1.0) for m in mus}) == "other"
    assert ex.label_plan({m: 0.0 for m in mus}) == "other"


def test_verification_by_simulation_and_the_planner_hook(paper_plan):
    assert Planner(EXAMPLE).verify_by_simulation(paper_plan) is None          # off by default
    checked = Planner(EXAMPLE, PlannerSettings(simulation_trials=2))
    result = checked.verify_by_simulation(paper_plan, seed=1)
    assert result.trials == 2 and result.mu == paper_plan.request.mu_max
    assert result.successes == sum(r.success for r in result.results) == 2 and result.passed
    with pytest.raises(ValueError, match="trials"):
        ex.verify_plan_by_simulation(checked, paper_plan, 0, 0.1)
    # With simulation_trials > 0 the planner checks every plan before it returns it.
    assert paper_plan.simulation is None
    planned = checked.plan(paper_plan.request)
    assert planned.simulation is not None and planned.simulation.trials == 2 and planned.simulation.passed
    assert not any("simulation check" in w for w in planned.warnings)


def test_the_agreement_figure_title_fits_in_the_figure(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    fits = []

    def savefig(figure, *args, **kwargs):
        figure.canvas.draw()
        box = figure.axes[0].title.get_window_extent()
        fits.append(box.x0 >= 0.0 and box.x1 <= figure.bbox.width)

    monkeypatch.setattr(Figure, "savefig", savefig)
    rows = [{"bin": label, "transitions": 100, "agree": 99, "agreement": 0.99, "start_not_held": 10, "dropped": 0}
            for label in ("<0", "0-0.02", "0.02-0.05", ">=0.05")]
    ex._plot_agreement({"by_margin": rows, "mu": 0.02, "parts": ["example", "pentagon", "hex_nut"]}, tmp_path / "a.png")
    assert fits == [True]


def test_the_agreement_summary_counts_the_transitions_left_out():
    from cone_manipulator.simulate_command import _summary

    rows = [{"bin": "<0", "transitions": 2, "agree": 2, "start_not_held": 0},
            {"bin": ">=0.05", "transitions": 17, "agree": 17, "start_not_held": 1}]
    line = _summary({"experiment": "agreement", "transitions": 20, "parts": ["example"], "mu": 0.0, "by_margin": rows,
                     "clear_margin": 0.05, "clear_agreement": 1.0, "elapsed": 0.1})
    assert "20 transitions" in line and "1 whose start slipped" in line       # the rows add up to 19


def test_the_simulate_command_writes_json_csv_and_png(tmp_path, capsys):
    from cone_manipulator.cli import main

    assert main(["simulate", "trial", "--trials", "2", "--out", str(tmp_path)]) == 0
    assert main(["simulate", "sweep", "--part", "right_triangle", "--trials", "1", "--mu", "0", "0.25",
                 "--out", str(tmp_path)]) == 0
    assert main(["simulate", "agreement", "--part", "rectangle_2to1", "--trials", "3", "--out", str(tmp_path)]) == 0
    output = capsys.readouterr()
    assert "reached the goal" in output.out and "robust" in output.out and "transitions" in output.out
    assert "trial [" in output.err                                               # the progress bar
    for name in ("trial", "sweep_right_triangle", "agreement"):
        document = json.loads((tmp_path / f"{name}.json").read_text())
        rows = (tmp_path / f"{name}.csv").read_text().splitlines()
        assert len(rows) == 1 + len(document["results"]) and len(document["results"]) > 0
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    sweep = json.loads((tmp_path / "sweep_right_triangle.json").read_text())
    assert sweep["plans"] == len(sweep["table"]) and set(sweep["split"]) == {"robust", "sensitive", "other"}
    assert sum(sweep["verified_split"].values()) == sum(row["friction_verified"] for row in sweep["table"])
    assert all(row["friction_verified"] == (not row["friction_problems"]) for row in sweep["table"])
    assert (tmp_path / "sweep_right_triangle_table.csv").exists()
    assert main(["simulate", "trial", "--part", "no_such_part"]) == 2
    for bad in (["trial", "--mu", "-1"], ["trial", "--mu-max", "nan"], ["trial", "--mu-max", "11"],
                ["sweep", "--mu", "0", "-0.1"]):
        with pytest.raises(SystemExit) as stopped:        # refused before planning, not a traceback after it
            main(["simulate", *bad, "--trials", "1", "--out", str(tmp_path)])
        assert stopped.value.code == 2
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert main(["simulate", "trial", "--trials", "1", "--out", str(blocker / "out")]) == 2   # before the trial
    assert "a_file" in capsys.readouterr().err


def _ignores_ctrl_c(_: int) -> bool:
    return signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def test_ctrl_c_ends_a_command_with_one_line_and_no_traceback(monkeypatch, capsys):
    from cone_manipulator import cli, plan_command

    def interrupted(argv):
        raise KeyboardInterrupt

    monkeypatch.setattr(plan_command, "cli_main", interrupted)
    try:
        status = cli.main(["plan"])
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C propagated out of the command: a traceback")
    assert status == 130
    assert capsys.readouterr().err == "cone-manipulator plan: interrupted\n"

    def broken_pipe(argv):      # a pipe of the command's own, stdout still open: the error is not hidden
        raise BrokenPipeError("a pipe of the command's")

    monkeypatch.setattr(plan_command, "cli_main", broken_pipe)
    with pytest.raises(BrokenPipeError):
        cli.main(["plan"])
    # The pool's workers leave Ctrl-C (SIGINT to the whole process group) to the parent: each printed a traceback.
    assert ex.run_parallel(_ignores_ctrl_c, [0, 1, 2, 3], workers=2) == [True] * 4


def test_a_ctrl_c_after_the_last_result_of_a_pool_is_not_lost():
    """A SIGINT while the last progress is shown only set the pool's flag, and the command carried on."""
    def progress(done: int, total: int) -> None:
        if done == total:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        ex.run_parallel(_ignores_ctrl_c, [0, 1, 2, 3], workers=2, progress=progress)


@pytest.mark.parametrize("output", [[], ["--json"]])          # flushed at exit / written while printing
def test_output_into_a_closed_pipe_ends_quietly(output):
    command = [sys.executable, "-m", "cone_manipulator.cli", "plan", "--part", "example", "--from", "0/left",
               "--to", "1/left", *output]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()                  # as `| head` does once it has its lines; before the plan is printed
    err = process.communicate(timeout=60)[1].decode()
    assert process.returncode == 141 and "BrokenPipeError" not in err, err     # was a traceback, status 1


def test_ctrl_c_during_simulate_stops_it_and_its_workers_without_tracebacks(tmp_path):
    """Ctrl-C in a terminal sends SIGINT to the whole group: each worker printed a traceback, and once the command
    hung in the pool's shutdown (a KeyboardInterrupt raised inside its waits)."""
    command = [sys.executable, "-m", "cone_manipulator.cli", "simulate", "trial", "--workers", "2", "--out",
               str(tmp_path)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    shown = b""
    while b"6/50" not in shown:             # the workers run trials (the progress counts chunks of 6)
        chunk = os.read(process.stderr.fileno(), 4096)
        assert chunk, f"simulate ended before its first trials: {shown!r}"
        shown += chunk
    os.killpg(process.pid, signal.SIGINT)
    try:
        err = process.communicate(timeout=60)[1]
    except subprocess.TimeoutExpired:           # say what still runs (the command, or a worker holding the pipe)
        still = subprocess.run(["ps", "-o", "pid,stat,wchan:24,args", "-g", str(process.pid)], capture_output=True,
                               text=True).stdout
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        pytest.fail(f"still running 60 s after Ctrl-C (exit status {process.poll()}):\n{still}")
    err = (shown + err).decode()
    assert process.returncode == 130, err
    assert "cone-manipulator simulate: interrupted" in err and "Traceback" not in err, err


def test_the_rig_follows_the_planner_speed_without_lag(paper_plan):
    rig = ConeRig(EXAMPLE, mu=0.0, palm_length=0.25)
    assert rig.max_joint_speed >= max(PlannerSettings().max_velocity)
    # per pymunk step, a palm point three radii out moves at most one slop
    assert 3.0 * rig.max_joint_speed * rig.dt / rig.substeps <= rig.collision_slop / EXAMPLE.radius + 1e-12
    sampled = ex.sampled_trajectory(paper_plan, rig.dt)
    rig.place_on_flat_palm(Palm.LEFT, 0, 0.1, float(paper_plan.waypoints[0][0]))
    assert rig.follow(sampled) == len(sampled.times) - 1
    assert np.allclose(paper_plan.trajectory.positions[-1], sampled.positions[-1])
