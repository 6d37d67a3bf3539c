"""``cone-manipulator reorient``: ask the running planner node to plan, and with ``--execute`` run, a reorientation.

The command a user types instead of ``ros2 service call /cone_planner/reorient
...`` (ros2cli is not on PyPI). It takes the part and the states in the syntax
of ``cone-manipulator plan`` (``EDGE/PALM``; EDGE an index or
``n=<normal angle>``), calls the service and prints the plan as ``plan`` does,
then, executed, the state observed at the end.

Exit status: 0 when the node answers with success; 1 when it refuses or the
execution fails (its error code and message are printed); 2 for bad input on
the command line; 3 when the service does not appear within ``--timeout``
seconds or the node goes away before it answers; 130 when interrupted (Ctrl-C).

It uses the ROS environment as it is: run it with the same ``ROS_DOMAIN_ID``
(and ``ROS_AUTOMATIC_DISCOVERY_RANGE``) as the nodes, and with ``--namespace``
the nodes' namespace when they run in one (``NS/cone_planner/reorient``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any, Sequence

import rclpy
from cone_manipulator_msgs.msg import ObjectState
from cone_manipulator_msgs.srv import Reorient
from rclpy.exceptions import InvalidNamespaceException
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_namespace import validate_namespace

from cone_manipulator.core.part import InvalidPartError, Part
from cone_manipulator.core.planner import Objective, PlanRequest
from cone_manipulator.plan_command import (add_part_arguments, add_state_arguments, describe_plan,
                                           finite_number, friction, parse_state, part_from_arguments, plan_to_dict)
from cone_manipulator.ros.conversions import object_state_from_msg, part_to_msg, plan_from_response, \
    plan_request_to_msg

#: The planner's service, relative: in the namespace ``--namespace`` gives (the root namespace by default).
SERVICE = "cone_planner/reorient"
#: Exit statuses.
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_UNAVAILABLE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: Queue depth of a ``~/reorient`` client's answers. Every client of a DDS service receives every client's answers
#: (ros2/rmw_fastrtps#559) and its queue keeps the latest of them: with many clients calling at once, a shallow queue
#: drops the client's own answer. 40 clients calling 20 times each, back to back, lost an answer in 1 of 2 runs at
#: depth 100 and in none of 3 at this depth.
RESPONSE_QUEUE_DEPTH = 2000
#: While waiting for an answer, check this often that the service is still there, s.
ALIVE_PERIOD = 0.5


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cone-manipulator reorient", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_part_arguments(parser)
    add_state_arguments(parser, "the part lies on the start edge on that palm held flat (executing: the palm must "
                                "be flat now)")
    parser.add_argument("--execute", action="store_true",
                        help="run the plan on the device (or simulator) and report the observed final state")
    parser.add_argument("--namespace", default="/", metavar="NS",
                        help="the nodes' namespace (their --ros-args -r __ns:=NS), default the root: the service "
                             "is NS/cone_planner/reorient")
    parser.add_argument("--goal-theta", type=finite_number, help="exact world orientation at the goal, rad")
    parser.add_argument("--objective", default=None, choices=[o.name.lower() for o in Objective],
                        help="what the plan optimises (default: the node's default_objective)")
    parser.add_argument("--mu-max", type=friction, default=0.0,
                        help="friction the plan must tolerate (default 0: the node's default_mu_max)")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="wait this long for the service, and without --execute for the answer (default 10)")
    parser.add_argument("--json", action="store_true", help="print the answer as JSON")
    return parser


def _request(args: argparse.Namespace, part: Part) -> tuple[PlanRequest, Any]:
    """The core request and its ``Reorient`` message (the part by library name, else by outline)."""
    request = PlanRequest(start=parse_state(args.start, part), goal=parse_state(args.goal, part),
                          flat_start=args.flat_start, goal_theta=args.goal_theta,
                          objective=Objective.parse(args.objective or Objective.MOST_ROBUST.name),
                          mu_max=args.mu_max)
    msg = plan_request_to_msg(request, part_to_msg(part, by_name=bool(args.part)), execute=args.execute)
    if args.objective is None:
        msg.objective = Reorient.Request.OBJECTIVE_DEFAULT
    return request, msg


def _observed_to_dict(observed) -> dict[str, Any]:
    """The observed final state as JSON (see ``msg/ObjectState``)."""
    state = object_state_from_msg(observed)
    return {"source": int(observed.source), "x": observed.x, "y": observed.y, "theta": observed.theta,
            "at_rest": observed.at_rest, "lost": observed.lost,
            "rest_state": None if state is None else {"edge_index": state.edge_index,
                                                      "edge_normal_angle": state.edge_normal_angle,
                                                      "palm": state.palm.label}}


def describe_observed(observed) -> str:
    """One line about an observed ``ObjectState``: its rest state, theta, and where it comes from."""
    source = {ObjectState.SOURCE_MODEL: "model estimate", ObjectState.SOURCE_SIMULATION: "simulation",
              ObjectState.SOURCE_SENSOR: "sensor"}.get(observed.source, f"source {observed.source}")
    if observed.lost:
        return f"observed: the part is lost (dropped or unsupported) ({source})"
    state = object_state_from_msg(observed)
    where = f"{state}" if state is not None else "no rest state"
    return (f"observed: {where}, theta={observed.theta:+.4f} rad, CG at ({observed.x:+.4f}, {observed.y:+.4f}) m, "
            f"{'at rest' if observed.at_rest else 'moving'} ({source})")


def call_reorient(node, msg, timeout: float, execute: bool):
    """Call ``SERVICE`` (in the node's namespace) from ``node`` (spun here); the response, or why there is none."""
    # A DDS service's answers reach every client of it: a deep queue, so that other clients' answers arriving
    # at the same time do not push this one's out.
    client = node.create_client(Reorient, SERVICE, qos_profile=QoSProfile(depth=RESPONSE_QUEUE_DEPTH))
    service = node.resolve_service_name(SERVICE)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            return (f"the service {service} is not available after {timeout:g} s: is the planner running "
                    f"(cone-manipulator bringup) with the same ROS_DOMAIN_ID (and namespace)?")
        future = client.call_async(msg)
        deadline = time.monotonic() + timeout
        next_check = time.monotonic() + ALIVE_PERIOD
        while not future.done():
            rclpy.spin_once(node, timeout_sec=0.05)
            now = time.monotonic()
            if not execute and now > deadline:
                return f"no answer from {service} within {timeout:g} s"
            if now > next_check:   # executing, the node's own execution_timeout bounds the wait
                next_check = now + ALIVE_PERIOD
                if not client.service_is_ready():
                    return f"the service {service} went away before answering (did the planner stop?)"
        return future.result()
    finally:
        node.destroy_client(client)


def _print_answer(response, request: PlanRequest, part: Part, as_json: bool) -> None:
    codes = {value: name for name, value in vars(Reorient.Response).items()
             if name.isupper() and isinstance(value, int)}
    plan = plan_from_response(response, request, part) if response.steps else None
    if as_json:
        document = plan_to_dict(plan) if plan is not None else {"steps": [], "duration": 0.0, "trajectory": None}
        document.update(success=bool(response.success), error=codes.get(response.error_code, str(response.error_code)),
                        reason=response.message, executed=bool(response.executed),
                        observed_final_state=_observed_to_dict(response.observed_final_state)
                        if response.executed else None)
        print(json.dumps(document, indent=1, allow_nan=False))
        return
    if plan is not None:
        print(describe_plan(plan))
    if response.executed:
        print(describe_observed(response.observed_final_state))
    verdict = "ok" if response.success else f"failed ({codes.get(response.error_code, response.error_code)})"
    print(f"{verdict}: {response.message}")


def cli_main(argv: Sequence[str]) -> int:
    """Call the planner; exit 0 on success, 1 on a refusal or failed execution, 2 on bad input, 3 no service."""
    args = _parser().parse_args(list(argv))
    prog = "cone-manipulator reorient"
    if not args.timeout > 0:
        print(f"{prog}: --timeout must be a positive number of seconds, got {args.timeout}", file=sys.stderr)
        return EXIT_USAGE
    try:
        validate_namespace(args.namespace if args.namespace.startswith("/") else f"/{args.namespace}")
    except InvalidNamespaceException as exc:
        print(f"{prog}: --namespace: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        part = part_from_arguments(args)
        request, msg = _request(args, part)
    except (InvalidPartError, ValueError, OSError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_USAGE

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(f"cone_manipulator_reorient_{os.getpid()}", namespace=args.namespace,
                                 start_parameter_services=False)
        try:
            answer = call_reorient(node, msg, args.timeout, args.execute)
        finally:
            node.destroy_node()
    except KeyboardInterrupt:
        action = f"{'/' + args.namespace.strip('/') if args.namespace.strip('/') else ''}/cone_planner/reorient_part"
        print(f"{prog}: interrupted" + (f" (an execution goes on in the planner; its action {action} can be "
                                        "canceled)" if args.execute else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        rclpy.try_shutdown()
    if isinstance(answer, str):
        print(f"{prog}: {answer}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    _print_answer(answer, request, part, args.json)
    return EXIT_OK if answer.success else EXIT_FAILED
