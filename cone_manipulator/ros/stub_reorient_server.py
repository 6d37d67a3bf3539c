"""A stand-in ROS 2 node that serves ``srv/Reorient`` and answers "not implemented".

It exists so that the interfaces and the DDS set-up can be tested end to end
before the real planner node (``cone_manipulator.ros.planner_node``) exists.
Optionally it also publishes a fixed ``msg/ObjectState`` (see
:func:`example_object_state`) so that a subscriber in another process can
check the message's fields.

Run it with::

    python -m cone_manipulator.ros.stub_reorient_server [--service NAME]
        [--object-state-topic TOPIC] [--rate HZ]

It prints ``READY`` on stdout once the service (and publisher) exist, and
exits cleanly on SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

#: Default name of the Reorient service.
DEFAULT_SERVICE = "reorient"

#: Message of every answer.
NOT_IMPLEMENTED = "not implemented"


def stub_response(response):
    """Fill a ``Reorient.Response`` with the stub"s "not implemented" answer."""
    response.success = False
    response.error_code = response.INVALID_REQUEST
    response.message = NOT_IMPLEMENTED
    response.executed = False
    return response


def example_object_state(stamp=None):
    """Return the fixed ``ObjectState`` that the stub publishes."""
    from cone_manipulator_msgs.msg import ObjectState, RestState

    state = ObjectState()
    if stamp is not None:
        state.header.stamp = stamp
    state.header.frame_id = "world"
    state.source = ObjectState.SOURCE_SIMULATION
    state.x = 0.0125
    state.y = -0.25
    state.theta = 1.25
    state.left_palm_contact = True
    state.right_palm_contact = False
    state.at_rest = True
    state.has_rest_state = True
    state.rest_state = RestState(edge_index=2, edge_normal_angle=-1.5, palm=RestState.RIGHT, theta=1.25)
    state.lost = False
    return state


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m cone_manipulator.ros.stub_reorient_server",
        description="Serve srv/Reorient answering 'not implemented' (a stand-in for the planner node).",
    )
    parser.add_argument("--service", default=DEFAULT_SERVICE, help="service name (default: %(default)s)")
    parser.add_argument("--node-name", default="cone_reorient_stub", help="node name (default: %(default)s)")
    parser.add_argument("--object-state-topic", default="",
                        help="also publish a fixed cone_manipulator_msgs/ObjectState on this topic")
    parser.add_argument("--rate", type=float, default=10.0, help="publishing rate, Hz (default: %(default)s)")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the stub node until SIGINT or SIGTERM; return the exit status."""
    args = _parse_args(sys.argv[1:] if argv is None else argv)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from cone_manipulator_msgs.msg import ObjectState
    from cone_manipulator_msgs.srv import Reorient

    from cone_manipulator.ros import process

    stop = process.init()
    node = rclpy.create_node(args.node_name)
    try:
        def handle(request, response):
            node.get_logger().info("Reorient request received: answering 'not implemented'")
            return stub_response(response)

        node.create_service(Reorient, args.service, handle)
        if args.object_state_topic:
            publisher = node.create_publisher(ObjectState, args.object_state_topic, 10)

            def publish():
                publisher.publish(example_object_state(node.get_clock().now().to_msg()))

            node.create_timer(1.0 / args.rate, publish)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        print("READY", flush=True)
        try:
            process.spin_until(executor, stop)
        finally:
            executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
