"""Reading a ROS params file as rcl reads it, without ROS: the sections that apply to a node, and its values.

A params file maps node-name patterns to ``{ros__parameters: {name: value}}`` (nested names joined
with dots). A pattern applies to a node of the root namespace ``/N`` when it is ``N`` or ``/N``, or
uses rcl's wildcards: ``*`` for one name token, ``**`` for any number of them (``/**``, ``/*``,
``/**/N``). Floats are read as rcl reads them: ``6e-3`` is a float (PyYAML's YAML 1.1 rules read a
number without a dot as a string). One reader for the planner's settings (the command line's
``--params``) and for bringup's checks, so that both see what the nodes will.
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
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_document(text: str) -> Any:
    """The YAML document of a params file, numbers typed as rcl types them (raises ``yaml.YAMLError``)."""
    return yaml.load(text, Loader=_RclLoader)  # noqa: S506 (a SafeLoader subclass)


def is_wildcard(pattern: str) -> bool:
    """Whether a section's node-name pattern has rcl wildcards (it may apply to several nodes)."""
    return "*" in pattern


def applies_to(pattern: str, node: str) -> bool:
    """Whether the section ``pattern`` applies to the node ``node`` of the root namespace."""
    regex = "".join("(?:/[^/]+)*" if token == "**" else "/[^/]+" if token == "*" else "/" + re.escape(token)
                    for token in pattern.strip("/").split("/"))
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


def node_parameters(document: Mapping[str, Any], node: str) -> dict[str, Any] | None:
    """The parameters the file gives ``node``: its wildcard sections', overridden by its own; None without any.

    For a document whose sections are well formed (bringup checks them first).
    """
    found: dict[str, Any] | None = None
    for wildcard in (True, False):
        for pattern, section in document.items():
            if is_wildcard(str(pattern)) == wildcard and applies_to(str(pattern), node):
                found = (found or {}) | flatten((section or {}).get(PARAMETERS_KEY) or {})
    return found
