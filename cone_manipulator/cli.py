"""``cone-manipulator``: the command-line tool.

Each subcommand lives in the module that owns its concept and exposes
``cli_main(argv) -> int``; this file only dispatches, so importing the tool
does not import rclpy, pymunk or matplotlib until a subcommand needs them.
Ctrl-C ends any subcommand with one line and exit status 130 (commands
with something to stop, such as bringup or reorient, handle it themselves);
output into a pipe closed early (``| head``) ends it quietly, status 141.
"""

from __future__ import annotations

import importlib
import os
import select
import sys
from typing import Sequence

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "conformance": ("cone_manipulator.core.conformance", "check the model against a conformance vectors file"),
    "figures": ("cone_manipulator.figures", "write PNG figures of a part's energy, shadows and graph"),
    "plan": ("cone_manipulator.plan_command", "plan a reorientation and print it (optionally JSON, a figure)"),
    "bringup": ("cone_manipulator.ros.bringup", "start the planner and driver nodes, stop both on Ctrl-C"),
    "reorient": ("cone_manipulator.ros.reorient_command", "ask the running planner node to plan (and execute) one"),
    "demo": ("cone_manipulator.demo", "bring up the nodes on the simulated cone and reorient the example part"),
    "simulate": ("cone_manipulator.simulate_command", "run the paper's experiments on the simulated rig (trial, sweep, "
                 "agreement)"),
}


def _usage() -> str:
    lines = ["usage: cone-manipulator <command> [options]", "", "commands:"]
    lines += [f"  {name:<13} {help_text}" for name, (_, help_text) in SUBCOMMANDS.items()]
    lines += ["", "'cone-manipulator <command> --help' shows a command's options."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run a subcommand and return its exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    command, rest = args[0], args[1:]
    if command not in SUBCOMMANDS:
        print(f"cone-manipulator: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(SUBCOMMANDS[command][0])
        status = int(module.cli_main(rest) or 0)
        sys.stdout.flush()          # here, not at exit, so that a closed pipe is caught below
        return status
    except KeyboardInterrupt:       # Ctrl-C in a command that does not handle it itself: one line, no traceback
        print(f"cone-manipulator {command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        if not _stdout_reader_gone():       # another pipe of the command's: a real error
            raise
        # The reader of stdout went away (``| head``): stop quietly, as SIGPIPE would.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())     # the flush at exit would fail again
        return 141


def _stdout_reader_gone() -> bool:
    """Whether stdout is a pipe whose reader has closed it (poll reports an error on its write end)."""
    try:
        descriptor = sys.stdout.fileno()
    except (OSError, ValueError):       # no file behind stdout (e.g. captured): not a closed pipe
        return False
    poller = select.poll()
    poller.register(descriptor, select.POLLOUT)
    return any(events & select.POLLERR for _, events in poller.poll(0))


if __name__ == "__main__":
    sys.exit(main())
