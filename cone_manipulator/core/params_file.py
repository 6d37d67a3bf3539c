"""Reading a ROS params file as rcl and rclpy read it, without ROS: the sections for a node, and its values.

A params file maps node-name patterns to ``{ros__parameters: {name: value}}`` (nested names joined
with dots). A pattern applies to a node of the root namespace ``/N`` when it is ``N`` or ``/N``, or
uses rcl's wildcards: ``*`` for one name token, ``**`` for any number of them (``/**``, ``/*``,
``/**/N``); patterns may also be nested by namespace (``/**: {N: {ros__parameters: ...}}``). The
sections that apply are taken in the file's order, a later one overriding an earlier one, as rclpy
does. Plain scalars are typed as rcl types them, not by PyYAML's YAML 1.1 rules: ``y``/``n`` are
booleans, ``6e-3``, ``-.5``, ``inf`` and ``nan`` floats, ``1_000`` a string. One reader for the planner's
settings (the command line's ``--params``) and for bringup, so that both see what the nodes will.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Any, Mapping

import yaml

PARAMETERS_KEY = "ros__parameters"


class _RclLoader(yaml.SafeLoader):
    """PyYAML's safe loader, plain scalar values typed as rcl types them (:func:`_rcl_scalar`).

    Quoted scalars and mapping keys (node names, parameter names) are strings, as in rcl.
    """

    yaml_implicit_resolvers: dict = {}

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        """A mapping whose scalar keys are their text (``n:`` names a node or parameter, it is no boolean)."""
        self.flatten_mapping(node)
        return {self.construct_scalar(key) if isinstance(key, yaml.ScalarNode) else self.construct_object(key, deep):
                self.construct_object(value, deep) for key, value in node.value}


_RCL_SCALAR = "tag:cone-manipulator,2026:rcl-scalar"
_RclLoader.add_implicit_resolver("tag:yaml.org,2002:merge", re.compile(r"<<$"), ["<"])     # as SafeLoader
_RclLoader.add_implicit_resolver(_RCL_SCALAR, re.compile(r".*", re.S), None)
_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
#: strtol(text, base 0) consuming the whole text: decimal, 0x hexadecimal, 0 octal.
_INTEGER = re.compile(r"[-+]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
#: strtod consuming the whole text (decimal forms, inf, infinity, nan), and rcl's own .inf and .nan.
_FLOAT = re.compile(r"[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|(?i:inf|infinity|nan))"
                    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN)")


def _rcl_scalar(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> Any:
    """A plain scalar as rcl's params parser types it: bool words (also y/n), then strtol, then strtod, else text."""
    text = loader.construct_scalar(node)
    if text in ("", "~", "null", "Null", "NULL"):
        return None
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    if _INTEGER.fullmatch(text):
        digits = text.lstrip("+-")
        base = 16 if digits[:2] in ("0x", "0X") else 8 if len(digits) > 1 and digits[0] == "0" else 10
        return int(text, base)
    if _FLOAT.fullmatch(text):
        word = text.lstrip("+-")
        value = float(text.replace(".", "", 1) if word[:1] == "." and word[1:].isalpha() else text)   # rcl's .inf
        # strtod's ERANGE (beyond a double, or below its smallest normal one), which rcl takes for text.
        overflow = math.isinf(value) and "inf" not in text.lower()
        underflow = abs(value) < sys.float_info.min and any(d in text.lower().split("e")[0] for d in "123456789")
        return text if overflow or underflow else value
    return text


_RclLoader.add_constructor(_RCL_SCALAR, _rcl_scalar)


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
