"""``cone-manipulator demo``: the product's main job, end to end, on the simulated cone.

1. Brings up ``cone_planner`` and ``cone_driver`` (sim backend, ``use_sim_time``;
   real time while the planner builds the part's graph, 4x real time while
   executing) with the package's params file, as ``bringup`` does,
   on this machine only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and in a
   ROS domain of its own unless ``ROS_DOMAIN_ID`` is set
   (:func:`cone_manipulator.ros.bringup.use_local_ros_environment`).
2. Resets the simulated example part onto the flat left palm, lying on edge 0
   (theta = 0), at the opening where the planner starts a flat start
   (:meth:`Planner.flat_start_configuration`).
3. Asks ``/cone_planner/reorient`` to plan and execute the paper's trial (as
   :func:`cone_manipulator.core.experiments.paper_plan`): from edge 0 lying on
   the flat left palm to edge 1 on the left palm, planned for friction up to
   mu_max = 0.25 (the simulated palms have mu = 0.19, the paper's air table).
   The plan has two transitions: after the flat start's ramp past the friction
   angle, closing the cone drops the part onto edge 2 on the right palm, and
   tilting up brings it back onto the left palm on edge 1 (a turn of about
   -1.58 rad).
4. Prints the plan and the observed result, writes ``plan.png`` (the paper's
   Figure 7, :func:`plot_plan`) and ``execution.gif`` (the simulated run, from
   the driver's ``~/object_state`` and ``joint_states``, with the planner's
   ``~/object_state_estimate`` dashed) into ``out/demo/``,
   the nodes' logs into ``out/demo/logs/``, and stops the nodes.

Exit status 0 only if the observed final state is the goal.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import imageio.v2 as imageio
import matplotlib
import numpy as np
import rclpy
from cone_manipulator_msgs.msg import ObjectState
from cone_manipulator_msgs.srv import Reorient, ResetSimulation
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from cone_manipulator.core import mechanics  # noqa: E402
from cone_manipulator.core.conventions import JOINT_NAMES, Palm, StateId, angle_difference, flush_theta, \
    palm_direction, rotation  # noqa: E402
from cone_manipulator.core.experiments import PAPER_GOAL_EDGE, PAPER_MU_MAX, PAPER_START_EDGE  # noqa: E402
from cone_manipulator.core.part import Part, load_parts_library  # noqa: E402
from cone_manipulator.core.planner import Objective, Plan, Planner, PlannerSettings, PlanRequest  # noqa: E402
from cone_manipulator.figures import state_colours  # noqa: E402
from cone_manipulator.plan_command import default_params_file, describe_plan  # noqa: E402
from cone_manipulator.plan_figure import plot_plan  # noqa: E402
from cone_manipulator.ros.bringup import Supervisor, node_commands, use_local_ros_environment  # noqa: E402
from cone_manipulator.ros.conversions import (object_state_from_msg, part_to_msg, plan_from_response,  # noqa: E402
                                              plan_request_to_msg, state_to_msg)
from cone_manipulator.ros.reorient_command import describe_observed  # noqa: E402

#: The demo's part and palm (start and goal: the paper's trial, see the module docstring).
PART_NAME = "example"
PALM = Palm.LEFT
#: Where the part lies on the flat palm: palm coordinate of its CG, m.
FLAT_POSITION = 0.08
#: Sim seconds per wall second of the driver while executing (0: as fast as it can, about 8x on two cores;
#: 4 leaves the CPU to the other processes, so that no published state is lost on a busy machine).
REAL_TIME_FACTOR = 4.0
#: Frames per second of the GIF (it plays in real time: one frame per 1/fps s of simulated time).
GIF_FPS = 12
#: Simulated time shown before the palms start moving, and after the part came to rest at the end, s.
PRE_ROLL, POST_ROLL = 0.5, 1.0
#: Seconds to wait for the nodes' services, for the reset, and for the executed plan.
START_TIMEOUT, RESET_TIMEOUT, EXECUTE_TIMEOUT = 30.0, 10.0, 40.0
#: The animation draws the model's estimate only when it is this close in time to the simulated state, s.
MODEL_MAX_AGE = 0.1
#: Depth of the recorder's subscription queues.
QUEUE_DEPTH = 2000
#: Joint motion above this (rad) counts as the start of the execution.
MOTION_THRESHOLD = 1e-4
#: After the reset, the part is where it was placed when its theta is this close to the flush theta, rad.
PLACED_TOLERANCE = 0.02


@dataclass
class ObjectTrack:
    """Object states of one source: sim-time stamps (s), CG x, y and theta (world), rest state (or None).

    The driver reports a rest state only while the part is at rest; the model estimate whenever it tracks one.
    """

    times: list[float] = field(default_factory=list)
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    states: list[StateId | None] = field(default_factory=list)

    def add(self, msg: ObjectState) -> None:
        """Append one ``ObjectState``."""
        self.times.append(_seconds(msg.header.stamp))
        self.poses.append((msg.x, msg.y, msg.theta))
        self.states.append(object_state_from_msg(msg))


@dataclass
class Recording:
    """What the nodes published during the execution: the simulation, the model's estimate and the joints."""

    simulation: ObjectTrack = field(default_factory=ObjectTrack)    # the driver's ~/object_state
    model: ObjectTrack = field(default_factory=ObjectTrack)         # the planner's ~/object_state_estimate
    joint_times: list[float] = field(default_factory=list)
    joints: list[tuple[float, float]] = field(default_factory=list)  # phi, beta


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class DemoClient:
    """The demo's ROS node (spun in a thread): the driver's reset, the planner's reorient, and the recorder."""

    def __init__(self) -> None:
        """Create the node, its clients and subscriptions; start spinning."""
        self.node = rclpy.create_node(f"cone_manipulator_demo_{os.getpid()}", start_parameter_services=False)
        self.reset = self.node.create_client(ResetSimulation, "/cone_driver/reset")
        self.reorient = self.node.create_client(Reorient, "/cone_planner/reorient")
        self.driver_parameters = self.node.create_client(SetParameters, "/cone_driver/set_parameters")
        self.latest_state: ObjectState | None = None
        self.recording: Recording | None = None
        self._lock = threading.Lock()
        # Deep queues: the driver publishes hundreds of states per wall second when faster than real time.
        self.node.create_subscription(ObjectState, "/cone_driver/object_state", self._on_state, QUEUE_DEPTH)
        self.node.create_subscription(ObjectState, "/cone_planner/object_state_estimate", self._on_estimate,
                                      QUEUE_DEPTH)
        self.node.create_subscription(JointState, "/joint_states", self._on_joints, QUEUE_DEPTH)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="demo client", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_state(self, msg: ObjectState) -> None:
        with self._lock:
            self.latest_state = msg
            if self.recording is not None:
                self.recording.simulation.add(msg)

    def _on_estimate(self, msg: ObjectState) -> None:
        with self._lock:
            if self.recording is not None:
                self.recording.model.add(msg)

    def _on_joints(self, msg: JointState) -> None:
        with self._lock:
            if self.recording is not None and all(name in msg.name for name in JOINT_NAMES):
                self.recording.joint_times.append(_seconds(msg.header.stamp))
                self.recording.joints.append(tuple(msg.position[list(msg.name).index(name)] for name in JOINT_NAMES))

    def start_recording(self) -> None:
        """Record from now on."""
        with self._lock:
            self.recording = Recording()

    def stop_recording(self, until: float, timeout: float) -> Recording:
        """Stop recording once the driver's states up to sim time ``until`` came in (at most ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                times = self.recording.simulation.times
                if times and times[-1] >= until:
                    break
            time.sleep(0.02)
        with self._lock:
            recording, self.recording = self.recording, None
        return recording

    def call(self, client, request, timeout: float, alive) -> object:
        """Call a service; raise :class:`DemoError` on no answer within ``timeout`` or when ``alive()`` fails."""
        return self.wait(client.call_async(request), timeout, alive, client.srv_name)

    @staticmethod
    def wait(future, timeout: float, alive, what: str = "the planner") -> object:
        """The future's result; raise :class:`DemoError` after ``timeout`` s or when ``alive()`` fails."""
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise DemoError(f"no answer from {what} within {timeout:g} s")
            alive()
            time.sleep(0.02)
        return future.result()

    def set_real_time_factor(self, value: float, alive) -> None:
        """Set the driver's ``real_time_factor``; raise :class:`DemoError` if it refuses."""
        request = SetParameters.Request(parameters=[Parameter("real_time_factor", value=float(value))
                                                    .to_parameter_msg()])
        result = self.call(self.driver_parameters, request, RESET_TIMEOUT, alive).results[0]
        if not result.successful:
            raise DemoError(f"the driver refused real_time_factor = {value:g}: {result.reason}")

    def wait_for_rest(self, state: StateId, theta: float, timeout: float, alive) -> ObjectState:
        """Wait until the driver reports the part at rest in ``state`` at ``theta`` (within PLACED_TOLERANCE)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.latest_state
            if msg is not None and msg.at_rest and abs(angle_difference(msg.theta, theta)) < PLACED_TOLERANCE:
                observed = object_state_from_msg(msg)
                if observed is not None and state.matches(observed.edge_normal_angle, observed.palm):
                    return msg
            alive()
            time.sleep(0.02)
        raise DemoError(f"the part did not come to rest in {state} within {timeout:g} s after the reset")

    def close(self) -> None:
        """Stop spinning and destroy the node."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()


class DemoError(RuntimeError):
    """The demo cannot go on (the message says why)."""


# ---------------------------------------------------------------- the animation

def _frame_times(recording: Recording, duration: float, fps: float) -> tuple[np.ndarray, float]:
    """Sim times of the frames, and the time the palms started moving.

    The frames run from just before the palms move until shortly after the part is at rest at the end.
    """
    joints = np.array(recording.joints)
    times = np.array(recording.simulation.times)
    moved = np.flatnonzero(np.abs(joints - joints[0]).max(axis=1) > MOTION_THRESHOLD)
    motion_start = recording.joint_times[moved[0]] if moved.size else times[0]
    at_rest = np.array([state is not None for state in recording.simulation.states])  # the driver's rest states
    resting = np.flatnonzero((times >= motion_start + duration) & at_rest)
    end = times[resting[0]] + POST_ROLL if resting.size else times[-1]
    return np.arange(max(motion_start - PRE_ROLL, times[0]), min(end, times[-1]), 1.0 / fps), float(motion_start)


def _latest(times: np.ndarray, t: float) -> int:
    """Index of the last sample at or before ``t`` (the first one before the first sample)."""
    return max(int(np.searchsorted(times, t, side="right")) - 1, 0)


def _step_text(plan: Plan, plan_time: float) -> str:
    """What the plan does at ``plan_time`` (s since the palms started moving)."""
    if plan_time < 0.0:
        return "before the motion"
    if plan_time > plan.duration:
        return "end of the plan: holding"
    starts = np.array([step.start_time for step in plan.steps])
    index = min(max(int(np.searchsorted(starts, plan_time, side="right")) - 1, 0), len(plan.steps) - 1)
    step = plan.steps[index]
    what = (f"{step.motion.name.lower().replace('_', ' ')}: {step.from_state.label} -> {step.to_state.label}"
            if step.is_transition else f"move inside {step.from_state.label}")
    return f"step {index} (steps 0 to {len(plan.steps) - 1}, as the printed plan numbers them), {what}"


def write_animation(recording: Recording, part: Part, planner: Planner, plan: Plan, path: Path,
                    fps: float = GIF_FPS) -> int:
    """Draw the palms and the part at each frame time and write a GIF; returns the number of frames.

    Filled: the simulated part, in the colour of the model's state (grey when the model has none);
    dashed: the model's estimate of its pose.
    """
    colours = state_colours(planner.graph.states)
    simulation, model = recording.simulation, recording.model
    sim_times, sim_poses = np.array(simulation.times), np.array(simulation.poses)
    model_times = np.array(model.times)
    joint_times, joints = np.array(recording.joint_times), np.array(recording.joints)
    times, motion_start = _frame_times(recording, plan.duration, fps)
    outline = part.outline - part.center_of_gravity
    palm_length = planner.settings.limits.palm_length
    # The view: every simulated CG position with a margin of two part radii, and the hinge.
    margin = 2.0 * part.radius
    low = np.minimum(sim_poses[:, :2].min(axis=0) - margin, [-margin, -0.5 * margin])
    high = np.maximum(sim_poses[:, :2].max(axis=0) + margin, [margin, margin])
    width = 5.0
    fig = plt.figure(figsize=(width, width * (high[1] - low[1]) / (high[0] - low[0]) + 0.75), dpi=100)
    ax = fig.add_axes((0.01, 0.01, 0.98, 1.0 - 0.77 / fig.get_figheight()))
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.axhline(0.0, color="0.85", lw=0.8, zorder=0)
    palms = [ax.plot([], [], color=c, lw=4, solid_capstyle="round")[0] for c in ("#1f4e9a", "#b5531d")]
    body = ax.add_patch(Polygon(outline, closed=True, edgecolor="k", lw=1.2, alpha=0.9))
    estimate = ax.add_patch(Polygon(outline, closed=True, fill=False, edgecolor="k", lw=1.0, ls="--"))
    (cg,) = ax.plot([], [], "k+", ms=9)
    text = fig.text(0.02, 0.99, "", fontsize=8.5, family="monospace", va="top")
    ax.text(0.99, 0.01, "filled: simulation, dashed: model", transform=ax.transAxes, ha="right", va="bottom",
            fontsize=7.5, color="0.4")
    frames = []
    for t in times:
        k = _latest(sim_times, t)   # the latest simulated state, and the joints measured with it
        x, y, theta = sim_poses[k]
        phi, beta = joints[_latest(joint_times, sim_times[k])]
        m = _latest(model_times, t) if model.times else None
        model_state = model.states[m] if m is not None else None
        for line, palm in zip(palms, (Palm.LEFT, Palm.RIGHT)):
            end = rotation(beta) @ (palm_length * palm_direction(phi, palm))
            line.set_data([0.0, end[0]], [0.0, end[1]])
        body.set_xy(outline @ rotation(theta).T + np.array([x, y]))
        body.set_facecolor(colours.get(model_state, "0.75"))
        # The estimate comes when the planner gets to it: drawn only when it is of about this moment, and not
        # before the motion (the model has no pose for the flat start).
        current = m is not None and abs(model_times[m] - sim_times[k]) <= MODEL_MAX_AGE
        estimate.set_visible(model_state is not None and current and t >= motion_start)
        if model_state is not None:
            mx, my, mtheta = model.poses[m]
            estimate.set_xy(outline @ rotation(mtheta).T + np.array([mx, my]))
        cg.set_data([x], [y])
        observed = simulation.states[k]
        seen = f"at rest in {observed.label}" if observed is not None else "moving"
        text.set_text(f"t={max(t - motion_start, 0.0):5.2f} s  phi={phi:.2f}  beta={beta:+.2f}\n"
                      f"{_step_text(plan, t - motion_start)}\n"
                      f"model: {model_state.label if model_state is not None else '-'}   simulation: {seen}")
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    return len(frames)


# ---------------------------------------------------------------- the demo

def _flat_reset_request(part: Part, state: StateId, phi: float) -> ResetSimulation.Request:
    """Place ``part`` lying on ``state``'s edge on its palm made flat at opening ``phi``."""
    request = ResetSimulation.Request(flat=True, flat_position=FLAT_POSITION)    # friction kept
    request.part = part_to_msg(part)
    request.state = state_to_msg(state)
    request.configuration.phi = float(phi)
    return request


def run_demo(out_dir: Path, real_time_factor: float) -> int:
    """The demo (see the module docstring); returns the exit status."""
    began = time.monotonic()

    def say(text: str) -> None:
        print(f"[{time.monotonic() - began:5.1f} s] {text}", flush=True)

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"cone-manipulator demo: cannot write to {out_dir}: {exc}", file=sys.stderr)
        return 2
    say(f"cone-manipulator demo: {use_local_ros_environment()}")
    params = default_params_file()
    part = load_parts_library()[PART_NAME]
    start, goal = mechanics.state_id(part, PAPER_START_EDGE, PALM), mechanics.state_id(part, PAPER_GOAL_EDGE, PALM)
    shutil.rmtree(out_dir / "logs", ignore_errors=True)    # the logs of this run only
    # The driver starts in real time: fast simulation only while executing, so that its stream of /clock and
    # joint states does not slow down the planner's first plan (graph and crossings, a few seconds).
    supervisor = Supervisor(node_commands(params, "sim", True, 1.0), out_dir / "logs", stop_timeout=10.0,
                            echo=False)

    def alive() -> None:
        for node in supervisor.nodes:
            if node.process.poll() is not None:
                raise DemoError(f"{node.name} exited (status {node.process.returncode}); see "
                                f"{out_dir / 'logs' / (node.name + '.log')}")

    status, client, response = 1, None, None
    try:
        supervisor.start()
        say(f"started cone_planner and cone_driver (sim backend, use_sim_time); logs in {out_dir / 'logs'}")
        planner = Planner(part, PlannerSettings.from_params_file(params))   # while the nodes start
        phi0, beta0 = planner.flat_start_configuration(start)
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        client = DemoClient()
        for service in (client.reset, client.reorient, client.driver_parameters):
            deadline = time.monotonic() + START_TIMEOUT
            while not service.wait_for_service(timeout_sec=0.2):
                alive()
                if time.monotonic() > deadline:
                    raise DemoError(f"the service {service.srv_name} did not appear within {START_TIMEOUT:g} s")
        request = PlanRequest(start=start, goal=goal, flat_start=True, objective=Objective.MOST_ROBUST,
                              mu_max=PAPER_MU_MAX)
        msg = plan_request_to_msg(request, part_to_msg(part), execute=False)
        msg.start_flat_position = FLAT_POSITION
        warm_up = client.reorient.call_async(msg)   # the node builds its graph while the part is placed
        reset = client.call(client.reset, _flat_reset_request(part, start, phi0), RESET_TIMEOUT, alive)
        if not reset.success:
            raise DemoError(f"the driver refused the reset: {reset.message}")
        placed = client.wait_for_rest(start, float(flush_theta(start.edge_normal_angle, PALM, phi0, beta0)),
                                      RESET_TIMEOUT, alive)
        say(f"reset: {reset.message}\n  {describe_observed(placed)}")
        client.wait(warm_up, RESET_TIMEOUT + EXECUTE_TIMEOUT, alive)
        say(f"reorient: {start} lying on the flat left palm (phi={phi0:.3f}, beta={beta0:+.3f}) -> {goal}, "
            f"mu_max={PAPER_MU_MAX:g}: executing on the simulator (real_time_factor {real_time_factor:g}) ...")
        msg.execute = True
        client.set_real_time_factor(real_time_factor, alive)
        client.start_recording()
        response = client.call(client.reorient, msg, EXECUTE_TIMEOUT, alive)
        # The recorder's queues may still hold states up to the one the planner judged: take them too.
        recording = client.stop_recording(_seconds(response.observed_final_state.header.stamp), RESET_TIMEOUT)
    except DemoError as exc:
        print(f"cone-manipulator demo: {exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("cone-manipulator demo: interrupted", file=sys.stderr)
        status = 130
    finally:
        if client is not None:
            client.close()
        rclpy.try_shutdown()
        problems = supervisor.stop()
        if problems:
            print(f"cone-manipulator demo: the nodes did not stop cleanly: {'; '.join(problems)}", file=sys.stderr)
    if response is not None:
        plan = plan_from_response(response, request, part) if response.steps else None
        if plan is not None:
            print(describe_plan(plan))
        if response.executed:
            print(f"  {describe_observed(response.observed_final_state)}")
        say(f"planner: {response.message}")
        observed = object_state_from_msg(response.observed_final_state) if response.executed else None
        reached = observed is not None and goal.matches(observed.edge_normal_angle, observed.palm)
        if not problems:
            say("stopped the nodes")
        if plan is not None and recording.simulation.times:
            figure = plot_plan(planner, plan, out_dir / "plan.png")
            frames = write_animation(recording, part, planner, plan, out_dir / "execution.gif")
            say(f"wrote {figure} and {out_dir / 'execution.gif'} ({frames} frames at {GIF_FPS} fps)")
        status = 0 if response.success and reached and not problems else 1
        say("result: " + (f"the part reached the goal {goal}" if reached else
                          f"FAILED: the part did not reach the goal {goal}"))
    say(f"demo finished, exit status {status}")
    return status


def cli_main(argv: Sequence[str]) -> int:
    """Run the demo; exit 0 only if the observed final state is the goal."""
    parser = argparse.ArgumentParser(prog="cone-manipulator demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    parser.add_argument("--real-time-factor", type=float, default=REAL_TIME_FACTOR, metavar="X",
                        help=f"sim seconds per wall second while executing, 0: as fast as possible "
                             f"(default {REAL_TIME_FACTOR:g})")
    args = parser.parse_args(list(argv))
    if not 0.0 <= args.real_time_factor <= 1000.0:
        print(f"cone-manipulator demo: --real-time-factor must be between 0 and 1000, got {args.real_time_factor}",
              file=sys.stderr)
        return 2
    return run_demo(args.out, args.real_time_factor)
