"""Checks of a ROS params file for the nodes, before they start: what rcl refuses, and what rclpy silently ignores.

rcl refuses a file it cannot parse with a traceback of ``rclpy.init`` in every node; rclpy ignores a
parameter it has not declared (a misspelt name) and a node section that is not there (the node then runs
on its defaults), and refuses a value of another type than the default's (``phi_min: 1`` for a float)
only when the node declares it. :func:`params_file_problems` says all of that at once, per node, so
that ``bringup`` can refuse the file (exit status 2) before it starts anything.

The file is read as rcl reads it (:mod:`cone_manipulator.core.params_file`: the sections that apply to a
node, rcl's wildcards, floats such as ``6e-3``); sections that apply to none of the nodes are reported as
such (a warning: a file may serve other nodes too).
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

from cone_manipulator.core.params_file import (PARAMETERS_KEY, applies_to, is_wildcard, load_document,
                                               section_parameters, sections)
from cone_manipulator.ros.parameters import ParameterSpec

#: The parameters every rclpy node declares itself (name -> type of the value).
STANDARD_PARAMETERS: dict[str, type] = {"use_sim_time": bool, "start_type_description_service": bool}
#: Prefix of the QoS override parameters (declared by rclpy for publishers and subscriptions that allow them).
QOS_OVERRIDES_PREFIX = "qos_overrides."


class ParamsFileCheck(NamedTuple):
    """What is wrong with a params file (``problems``: the nodes must not start) and what is only odd."""

    problems: list[str]
    warnings: list[str]


_TYPE_NAMES = {bool: "a boolean", int: "an integer", float: "a float", str: "a string"}


def _type_name(value: Any) -> str:
    return _TYPE_NAMES.get(type(value), f"a {type(value).__name__}")


def _type_problem(name: str, spec_default: Any, value: Any) -> str | None:
    """Why ``value`` does not have the ROS type of ``spec_default`` (rclpy does not convert, e.g. 1 to 1.0)."""
    if isinstance(spec_default, list):
        item = type(spec_default[0]) if spec_default else float
        if not isinstance(value, list) or not value or not all(type(v) is item for v in value):
            return f"{name} must be a non-empty list of {_TYPE_NAMES[item].split()[-1]}s, got {value!r}" + (
                " (write 1.0, not 1)" if item is float and isinstance(value, list)
                and any(type(v) is int for v in value) else "")
        return None
    if type(value) is not type(spec_default):
        hint = " (write 1.0, not 1)" if type(spec_default) is float and type(value) is int else ""
        return f"{name} must be {_type_name(spec_default)}, got {_type_name(value)} {value!r}{hint}"
    return None


def _name_problem(node: str, name: str, known: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else f"; known: {', '.join(sorted(known))}"
    return f"{node}: unknown parameter {name!r}, which the node would ignore{hint}"


def params_file_problems(path: str | Path, nodes: Mapping[str, Sequence[ParameterSpec]]) -> ParamsFileCheck:
    """Check the params file ``path`` for the ``nodes`` (name -> parameter declarations) about to run with it.

    Problems: the file cannot be read or is not YAML, is not a mapping of node sections, a section
    is malformed, a node has no section (it would run on its defaults: give it an empty
    ``ros__parameters: {}`` to mean that), a parameter no node declares, a value of another type
    than its declaration's, or outside its declared range. Warnings: sections for none of the nodes.
    """
    problems: list[str] = []
    warnings: list[str] = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return ParamsFileCheck([f"cannot be read: {exc}"], [])
    try:
        document = load_document(text)
    except ValueError as exc:
        return ParamsFileCheck([str(exc)], [])
    if not isinstance(document, dict):
        return ParamsFileCheck([f"not a mapping of node names to sections ({next(iter(nodes))}: "
                                f"{{{PARAMETERS_KEY}: {{...}}}}) but {_type_name(document)}"
                                if document is not None else "empty: no node sections"], [])
    specs = {node: {spec.name: spec for spec in declared} for node, declared in nodes.items()}
    found: dict[str, list[str]] = {node: [] for node in nodes}      # node -> keys of its sections
    for key, section in sections(document):
        targets = [node for node in nodes if applies_to(key, node)]
        if not targets:
            warnings.append(f"section {key!r} applies to none of the nodes {', '.join(nodes)}: it is not used")
            continue
        for node in targets:
            found[node].append(key)
        try:
            parameters = section_parameters(key, section)
        except ValueError as exc:
            problems.append(str(exc))
            continue
        for name, value in parameters.items():
            if name.startswith(QOS_OVERRIDES_PREFIX):
                continue
            declared = [specs[node][name] for node in targets if name in specs[node]]
            if name in STANDARD_PARAMETERS:
                if type(value) is not STANDARD_PARAMETERS[name]:
                    problems.append(f"section {key!r}: {name} must be {_TYPE_NAMES[STANDARD_PARAMETERS[name]]}, "
                                    f"got {_type_name(value)} {value!r}")
            elif not declared:
                known = {n: None for node in targets for n in specs[node]} | STANDARD_PARAMETERS
                problems.append(_name_problem(key if is_wildcard(key) else targets[0], name, known))
            else:
                reasons = [_type_problem(name, spec.default, value) or spec.out_of_range(value) for spec in declared]
                problems += [f"section {key!r}: {reason}" for reason in dict.fromkeys(reasons) if reason]
    for node, keys in found.items():
        if not keys:
            problems.append(f"no section for {node} ({node}: {{{PARAMETERS_KEY}: {{...}}}}): it would run on "
                            f"its defaults (an empty '{PARAMETERS_KEY}: {{}}' says that on purpose)")
    return ParamsFileCheck(problems, warnings)
