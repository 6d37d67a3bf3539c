"""Reading a ROS params file as rcl and rclpy read it, without ROS: the sections for a node, and its values.

A params file maps node-name patterns to ``{ros__parameters: {name: value}}`` (nested names joined
with dots). A pattern applies to a node of the root namespace ``/N`` when it is ``N`` or ``/N``, or
uses rcl's wildcards: ``*`` for one name token, ``**`` for any number of them (``/**``, ``/*``,
``/**/N``); patterns may also be nested by namespace (``/**: {N: {ros__parameters: ...}}``). The
sections that apply are taken in the file's order, a later one overriding an earlier one, as rclpy
does. Floats are typed as rcl types them where PyYAML's YAML 1.1 rules read a string: an exponent
without a dot or without a sign (``6e-3``, ``1.5e3``) and ``-.5``. One reader for the planner's
settings (the command line's ``--params``) and for bringup, so that both see what the nodes will.
"""

from __future__ import annotations

import re
from typing import Any, Mapping

import yaml

PARAMETERS_KEY = "ros__parameters"


class _RclLoader(yaml.SafeLoader):
    """PyYAML's safe loader with a float rule like rcl's (``strtod``): an exponent without a dot is a float."""


_RclLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^[-+]?(?:[0-9]+\.[0-9]*(?:[eE][-+]?[0-9]+)?
                  |[0-9]+[eE][-+]?[0-9]+
                  |\.[0-9]+(?:[eE][-+]?[0-9]+)?)$""", re.X),
    list("-+0123456789."))


def load_document(text: str) -> Any:
    """The YAML document of a params file, numbers typed as rcl types them.

    Raises:
        ValueError: not valid YAML (with the line and column).
    """
    try:
        return yaml.load(text, Loader=_RclLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ValueError(f"not valid YAML: {getattr(exc, 'problem', None) or exc}{where}") from None


def is_wildcard(pattern: str) -> bool:
    """Whether a section's node-name pattern has rcl wildcards (it may apply to several nodes)."""
    return "*" in pattern


def applies_to(pattern: str, node: str) -> bool:
    """Whether the section ``pattern`` applies to the node ``node`` of the root namespace (a full match)."""
    qualified = pattern if pattern.startswith("/") else f"/{pattern}"
    regex = "".join("(?:/[^/]+)*" if token == "**" else "/[^/]+" if token == "*" else "/" + re.escape(token)
                    for token in qualified[1:].split("/"))
    return re.fullmatch(regex, f"/{node}") is not None


def flatten(parameters: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{a: {b: 1}}`` as ``{"a.b": 1}`` (how rcl names nested parameters)."""
    flat: dict[str, Any] = {}
    for name, value in parameters.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


def section_parameters(pattern: str, section: Any) -> dict[str, Any]:
    """The flattened parameters of one section, which must be ``{ros__parameters: {name: value, ...}}``.

    Raises:
        ValueError: the section is not of that form (rcl refuses it), saying what it holds.
    """
    if not isinstance(section, Mapping) or set(section) != {PARAMETERS_KEY}:
        raise ValueError(f"section {pattern!r} must hold exactly '{PARAMETERS_KEY}:' with the parameters under it "
                         f"({pattern}: {{{PARAMETERS_KEY}: {{name: value, ...}}}}), got "
                         f"{sorted(section) if isinstance(section, Mapping) else repr(section)}")
    parameters = section[PARAMETERS_KEY]
    if parameters is not None and not isinstance(parameters, Mapping):
        raise ValueError(f"section {pattern!r}: '{PARAMETERS_KEY}' must be a mapping of names to values, "
                         f"got {parameters!r}")
    return flatten(parameters or {})


def sections(document: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """The (node-name pattern, section) pairs of a params document, in the file's order.

    rcl also reads names nested by namespace (``/**: {cone_planner: {ros__parameters: ...}}`` is the section
    ``/**/cone_planner``): a mapping without ``ros__parameters`` whose values are all mappings is a namespace.
    """
    found: list[tuple[str, Any]] = []

    def walk(prefix: str, mapping: Mapping[Any, Any]) -> None:
        for key, value in mapping.items():
            name = f"{prefix.rstrip('/')}/{str(key).lstrip('/')}" if prefix else str(key)
            if (isinstance(value, Mapping) and value and PARAMETERS_KEY not in value
                    and all(isinstance(inner, Mapping) for inner in value.values())):
                walk(name, value)
            else:
                found.append((name, value))

    walk("", document)
    return found


def node_parameters(document: Mapping[str, Any], node: str) -> dict[str, Any] | None:
    """The parameters the file gives ``node`` (the sections that apply, in order); None when none applies.

    Raises:
        ValueError: a section that applies is malformed (:func:`section_parameters`).
    """
    if not isinstance(document, Mapping):
        raise ValueError(f"not a mapping of node names to sections but {type(document).__name__}")
    found: dict[str, Any] | None = None
    for pattern, section in sections(document):
        if applies_to(pattern, node):
            found = (found or {}) | section_parameters(pattern, section)
    return found
