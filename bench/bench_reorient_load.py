"""Load benchmark of the planner node: concurrent plan-only ``~/reorient`` calls, latency percentiles.

Brings up both nodes (``cone-manipulator bringup``'s supervisor, real time, the package's params file) on this
machine only and in a ROS domain of its own (unless ROS_DOMAIN_ID is set), warms the planner's caches with one call
per request, then starts CLIENTS clients, spread as evenly as possible over K client processes (``--client-processes``,
by default one per client). A process has one rclpy context and one node per client, each with its own
``/cone_planner/reorient`` client, all in one rclpy EventsExecutor (no polling; its wait costs a fraction of a
millisecond of CPU, a SingleThreadedExecutor's about 2 ms per call, which 20 clients would take from the node they
measure on a small machine). After each client's first call (Fast DDS answers a new client's first call late, see the
README) all processes build their requests and wait for each other, then every client calls
``/cone_planner/reorient`` CALLS times, all clients at once, each back to back (its next call sent from the previous
call's done callback), cycling over REQUESTS; the latency of a call is from its sending to its answer's arrival.
Fewer processes mean fewer DDS participants (and their threads) competing for the CPU with the node they measure;
every client still receives and discards every other client's answers (ros2/rmw_fastrtps#559). Prints p50 / p90 /
p99 / max over all calls of each repetition, the medians over the repetitions, and how many calls were answered with
success (exit status 1 if any was not). A client process that has not exited :data:`CLIENT_EXIT_TIMEOUT`
after the last results is killed (with a warning).

By default the requests repeat, so the node answers them from its answer cache; ``--distinct`` makes every
call a new request (its start configuration moved by a few microradians), so that every call is planned.

Run: ``make bench``, or ``.venv/bin/python bench/bench_reorient_load.py [--clients N] [--calls N] [--repeats N]
[--client-processes K] [--distinct]`` from the repository root.
"""

from __future__ import annotations

import argparse
import copy
import multiprocessing
import os
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import rclpy
from cone_manipulator_msgs.msg import ConeConfiguration
from cone_manipulator_msgs.srv import Reorient
from rclpy.client import Client
from rclpy.executors import Executor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import PlanRequest
from cone_manipulator.plan_command import default_params_file
from cone_manipulator.ros.bringup import Supervisor, node_commands, use_local_ros_environment
from cone_manipulator.ros.conversions import part_to_msg, plan_request_to_msg
from cone_manipulator.ros.reorient_command import RESPONSE_QUEUE_DEPTH

#: The requests, cycled over the calls: (part, start (edge, palm), goal, flat start, mu_max).
REQUESTS = (("example", (0, Palm.LEFT), (1, Palm.LEFT), True, 0.25),
            ("example", (0, Palm.LEFT), (2, Palm.RIGHT), False, 0.0),
            ("rectangle_2to1", (0, Palm.LEFT), (2, Palm.RIGHT), False, 0.25),
            ("pentagon", (0, Palm.LEFT), (4, Palm.LEFT), False, 0.25))
START_TIMEOUT = 60.0
ANSWER_TIMEOUT = 60.0
#: A client process still running this long after its results came is killed, s: Fast DDS 2.14 can spin (a full
#: core) in destroy_node (DomainParticipant::set_listener), which would hang the benchmark and load the machine.
CLIENT_EXIT_TIMEOUT = 30.0
#: --distinct: the k-th call's start configuration is moved by k times this, rad.
DISTINCT_STEP = 1e-6


def _messages() -> list[Reorient.Request]:
    parts = load_parts_library()
    messages = []
    for name, start, goal, flat, mu_max in REQUESTS:
        part = parts[name]
        request = PlanRequest(start=mechanics.state_id(part, *start), goal=mechanics.state_id(part, *goal),
                              flat_start=flat, mu_max=mu_max)
        messages.append(plan_request_to_msg(request, part_to_msg(part)))
    return messages


def _distinct(message: Reorient.Request, start: tuple[float, float], offset: float) -> Reorient.Request:
    """The request with its start configuration given: ``start`` moved by ``offset`` (phi for a flat start)."""
    phi, beta = start
    message.start_configuration = (ConeConfiguration(phi=phi + offset, beta=beta) if message.start_flat
                                   else ConeConfiguration(phi=phi, beta=beta + offset))
    return message


def _call_back_to_back(executor: Executor, sequences: list[tuple[Client, list[Reorient.Request]]]
                       ) -> list[list[tuple[float, bool, Reorient.Response | None]]]:
    """Each client's requests back to back, all clients at once; per call (latency, success, answer).

    Each next call is sent from the previous one's done callback, and a call's latency runs from its sending to
    its answer's arrival (that callback), so calls are timed one by one however many clients share the executor.
    Calls not answered within :data:`ANSWER_TIMEOUT` of the start (all sequences together: a lost answer
    must not hold a repetition for long) count as unanswered, each with the time its client's pending call
    waited as its latency; answers arriving later are ignored.
    """
    outcomes: list[list[tuple[float, bool, Reorient.Response | None]]] = [[] for _ in sequences]
    sent = [0.0] * len(sequences)
    all_done = Future()
    running = len(sequences)

    def send(which: int) -> None:
        nonlocal running
        client, requests = sequences[which]
        if len(outcomes[which]) == len(requests):
            running -= 1
            if running == 0:
                all_done.set_result(None)
            return
        sent[which] = time.perf_counter()
        client.call_async(requests[len(outcomes[which])]).add_done_callback(lambda future: answered(which, future))

    def answered(which: int, future: Future) -> None:
        if all_done.cancelled():
            return
        outcomes[which].append((time.perf_counter() - sent[which], bool(future.result().success), future.result()))
        send(which)

    for which in range(len(sequences)):
        send(which)
    executor.spin_until_future_complete(all_done, timeout_sec=ANSWER_TIMEOUT)
    gave_up = time.perf_counter()
    if not all_done.done():
        all_done.cancel()
    for outcome, (_, requests), began in zip(outcomes, sequences, sent):
        outcome.extend([(gave_up - began, False, None)] * (len(requests) - len(outcome)))
    return outcomes


def _failure(ok: bool, answer: Reorient.Response | None) -> str:
    """Why a call failed ("" if it did not): the answer's error code and message, or that none came."""
    if ok:
        return ""
    if answer is None:
        return f"no answer within {ANSWER_TIMEOUT:g} s"
    return f"error_code {answer.error_code}: {answer.message}"


def _client_node(name: str) -> tuple[Node, Client]:
    """A node of its own and its ``/cone_planner/reorient`` client."""
    node = rclpy.create_node(name, start_parameter_services=False)
    return node, node.create_client(Reorient, "/cone_planner/reorient",
                                    qos_profile=QoSProfile(depth=RESPONSE_QUEUE_DEPTH))


def _client_process(indices: list[int], calls: int, repeats: int, starts, barrier, results) -> None:
    """One client process, its clients (``indices``) each a node in one EventsExecutor.

    Connects, makes each client's first call, then per repetition builds its clients' requests, waits for all
    processes and has each of its clients call ``calls`` times, all at once.
    """
    rclpy.init()
    executor = EventsExecutor()
    nodes, clients = zip(*(_client_node(f"load_client_{index}_{os.getpid()}") for index in indices))
    for node in nodes:
        executor.add_node(node)
    messages = _messages()

    def request(index: int, repeat: int, k: int) -> Reorient.Request:
        which = (index + k) % len(messages)
        if starts is None:
            return messages[which]
        serial = 1 + (repeat * calls + k) * 1000 + index     # unique over all calls of the run
        # A shallow copy (the part message is shared, never changed): building the messages anew takes
        # some 5 ms of CPU per call (the parts library is read), which the node would lose to the clients.
        return _distinct(copy.copy(messages[which]), starts[which], serial * DISTINCT_STEP)

    try:
        for client in clients:
            if not client.wait_for_service(timeout_sec=START_TIMEOUT):
                raise RuntimeError("no /cone_planner/reorient")
        _call_back_to_back(executor, [(client, [messages[index % len(messages)]])    # discovery's first-call delay
                                      for index, client in zip(indices, clients)])
        for repeat in range(repeats):
            sequences = [(client, [request(index, repeat, k) for k in range(calls)])
                         for index, client in zip(indices, clients)]
            barrier.wait()
            outcomes = _call_back_to_back(executor, sequences)
            for index, outcome in zip(indices, outcomes):
                results.put((repeat, index, [(latency, ok, _failure(ok, answer)) for latency, ok, answer in outcome]))
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def _warm_up() -> list[tuple[float, float]] | None:
    """One call per request (each part's graph and crossings); where each plan starts, None on a failure."""
    rclpy.init()
    executor = EventsExecutor()
    node, client = _client_node(f"load_warm_up_{os.getpid()}")
    executor.add_node(node)
    try:
        if not client.wait_for_service(timeout_sec=START_TIMEOUT):
            print("bench_reorient_load: the planner did not come up", file=sys.stderr)
            return None
        starts = []
        for _, ok, response in _call_back_to_back(executor, [(client, _messages())])[0]:
            if not ok:
                print(f"bench_reorient_load: a warm-up request failed: {response and response.message}",
                      file=sys.stderr)
                return None
            starts.append(tuple(response.trajectory.points[0].positions))
        return starts
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--calls", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--client-processes", type=int, metavar="K",
                        help="spread the clients over K processes (default: one process per client)")
    parser.add_argument("--distinct", action="store_true", help="every call a new request (no answer cache)")
    args = parser.parse_args()
    processes = args.clients if args.client_processes is None else args.client_processes
    if not 1 <= processes <= args.clients:
        parser.error(f"--client-processes must be between 1 and --clients ({args.clients})")
    print(f"bench_reorient_load: {use_local_ros_environment()}")
    command = " ".join([Path(sys.executable).name, *sys.argv])
    supervisor = Supervisor(node_commands(default_params_file(), "sim", False, None),
                            Path("build") / "bench_reorient_load_logs", stop_timeout=10.0, echo=False)
    supervisor.start()
    try:
        began = time.perf_counter()
        starts = _warm_up()
        if starts is None:
            return 1
        print(f"warm-up ({len(REQUESTS)} requests, 3 parts: graphs and crossings): {time.perf_counter() - began:.1f} s")
        context = multiprocessing.get_context("spawn")
        barrier, results = context.Barrier(processes), context.Queue()
        workers = [context.Process(target=_client_process,
                                   args=(list(range(p, args.clients, processes)), args.calls, args.repeats,
                                         starts if args.distinct else None, barrier, results))
                   for p in range(processes)]
        for worker in workers:
            worker.start()
        collected: dict[int, list[tuple[float, bool, str]]] = {}
        for _ in range(args.clients * args.repeats):
            repeat, _, latencies = results.get(timeout=START_TIMEOUT + ANSWER_TIMEOUT)
            collected.setdefault(repeat, []).extend(latencies)
        deadline = time.monotonic() + CLIENT_EXIT_TIMEOUT
        for worker in workers:
            worker.join(timeout=max(deadline - time.monotonic(), 0.0))
        stuck = [worker for worker in workers if worker.is_alive()]
        for worker in stuck:
            worker.kill()
        if stuck:
            print(f"bench_reorient_load: {len(stuck)} client process(es) did not exit within {CLIENT_EXIT_TIMEOUT:g} s "
                  f"of the last results (all results are in): killed", file=sys.stderr)
        summary, calls, failures = [], 0, 0
        for repeat in sorted(collected):
            latencies = np.array([1e3 * t for t, _, _ in collected[repeat]])
            answered = sum(ok for _, ok, _ in collected[repeat])
            p50, p90, p99 = np.percentile(latencies, [50, 90, 99])
            summary.append((p50, p90, p99, latencies.max()))
            calls, failures = calls + len(latencies), failures + len(latencies) - answered
            print(f"repetition {repeat + 1}: {answered}/{len(latencies)} answered with success; latency p50 "
                  f"{p50:.1f} ms, p90 {p90:.1f} ms, p99 {p99:.1f} ms, max {latencies.max():.1f} ms")
        medians = [statistics.median(column) for column in zip(*summary)]
        kind = "distinct (all planned)" if args.distinct else "repeated (answer cache)"
        print(f"{args.clients} clients in {processes} processes x {args.calls} plan-only calls, {kind} requests, "
              f"median of {len(summary)} repetitions: p50 {medians[0]:.1f} ms, p90 {medians[1]:.1f} ms, p99 "
              f"{medians[2]:.1f} ms, max "
              f"{medians[3]:.1f} ms (target p99 < 50 ms); load average {os.getloadavg()[0]:.1f} on "
              f"{os.cpu_count()} CPUs")
        print(f"answered with success: {calls - failures} of {calls} calls" + (" (a failure)" if failures else ""))
        reasons = Counter(reason for repeat in collected.values() for _, ok, reason in repeat if not ok)
        for reason, count in reasons.most_common():
            print(f"  {count} x {reason}")
        print(f"command: {command}")
        return 1 if failures else 0
    finally:
        problems = supervisor.stop()
        if problems:
            print(f"bench_reorient_load: the nodes did not stop cleanly: {'; '.join(problems)}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
