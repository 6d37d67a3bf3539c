"""Check the mechanics against a conformance vectors file (``shared/conformance/cone_model_v1.json``).

Every entry of the file is one check: a ``stable_states`` entry (the complete set of
stable states at a cone configuration), a ``tilt_boundaries`` entry (the stable beta
intervals of a state at fixed phi and the outcome just outside each end) and a
``falls`` entry (the target and energy margin of a quasi-static fall). Tolerances are
the file's: angles 1e-6 rad (modulo 2*pi), interval ends 1e-5 rad, margins 1e-6 m.

Command line: ``cone-manipulator conformance FILE [--verbose]``; prints each mismatch
and ``N passed, N failed``; exit status 1 on any mismatch, 2 on a file that is unreadable, malformed
(the message names the entry) or holds no vectors.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from .conventions import Palm, StateId, angles_close
from .mechanics import FallResult, fall, release_from_state, stable_beta_intervals, stable_states, state_id
from .part import Part, make_part

ANGLE_TOLERANCE = 1e-6
INTERVAL_TOLERANCE = 1e-5
MARGIN_TOLERANCE = 1e-6
#: Tolerance for the file's part description (stored rounded to 1e-9).
GEOMETRY_TOLERANCE = 1e-8
_STATE = {"edge_normal_angle": None, "palm": None}
_EXIT = {"outcome": None, "target_stable": None, "energy_margin": None, **_STATE}
#: The keys of a part entry and of everything in it (the file's README): a key maps to the schema of its value
#: (or of each item of a list), None for a value without keys. A key not here would go unchecked (misspelt).
PART_SCHEMA: dict[str, Any] = {
    "name": None, "polygon": None, "palm_length": None, "centroid": None,
    "edges": {"normal_angle": None, "from": None, "to": None},
    "stable_states": {"phi": None, "beta": None, "states": {"theta": None, **_STATE}},
    "tilt_boundaries": {"phi": None, **_STATE, "stable_beta_intervals": {
        "beta_min": None, "beta_max": None, "exits": {"decreasing_beta": _EXIT, "increasing_beta": _EXIT}}},
    "falls": {"phi": None, "beta": None, "start_theta": None, "energy_margin": None, **_STATE},
}
#: Offset of the exit evaluations beyond an interval end (the file's README), rad.
EXIT_OFFSET = 0.002


class ConformanceFileError(ValueError):
    """The file is not a conformance vectors file, or describes its parts inconsistently."""


@dataclass(frozen=True)
class Mismatch:
    """One failed check: what was checked, what the file expects, what the model gives."""

    what: str
    expected: str
    got: str

    def __str__(self) -> str:
        """Three indented lines for the report."""
        return f"MISMATCH {self.what}\n  expected: {self.expected}\n  got:      {self.got}"


@dataclass
class ConformanceReport:
    """Counts of passed and failed checks, the mismatches, and a label per passed check."""

    passed: int = 0
    failed: int = 0
    mismatches: list[Mismatch] = field(default_factory=list)
    passed_checks: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every check passed."""
        return self.failed == 0

    @property
    def summary(self) -> str:
        """The final line, ``N passed, N failed``."""
        return f"{self.passed} passed, {self.failed} failed"

    def record(self, what: str, mismatch: Mismatch | None) -> None:
        """Count one check."""
        if mismatch is None:
            self.passed += 1
            self.passed_checks.append(what)
        else:
            self.failed += 1
            self.mismatches.append(mismatch)


def _state_text(edge_normal_angle: float, palm: Palm | str, theta: float | None = None) -> str:
    text = f"(n={edge_normal_angle:+.9f}, {Palm.parse(palm).label}"
    return text + (f", theta={theta:+.9f})" if theta is not None else ")")


def _outcome_text(outcome: Mapping[str, Any]) -> str:
    if outcome.get("outcome") != "fall":
        return str(outcome.get("outcome"))
    stability = f" target_stable={outcome['target_stable']}" if "target_stable" in outcome else ""
    return (f"fall to {_state_text(outcome['edge_normal_angle'], outcome['palm'])}{stability} "
            f"margin={outcome['energy_margin']:+.7f}")


def _result_outcome(result: FallResult) -> dict[str, Any]:
    """A FallResult in the file's exit format."""
    if result.outcome != "fall" or result.target is None:
        return {"outcome": result.outcome}
    return {"outcome": "fall", "edge_normal_angle": result.target.edge_normal_angle,
            "palm": result.target.palm.label, "target_stable": result.target_stable,
            "energy_margin": result.energy_margin}


def _outcomes_agree(expected: Mapping[str, Any], got: Mapping[str, Any]) -> bool:
    """Same outcome; for a fall the same target, margin and (if the file gives it) target stability."""
    if expected.get("outcome") != got["outcome"]:
        return False
    if got["outcome"] != "fall":
        return True
    return (Palm.parse(expected["palm"]) is Palm.parse(got["palm"])
            and angles_close(expected["edge_normal_angle"], got["edge_normal_angle"], ANGLE_TOLERANCE)
            and bool(expected.get("target_stable", got["target_stable"])) == got["target_stable"]
            and abs(expected["energy_margin"] - got["energy_margin"]) <= MARGIN_TOLERANCE)


def _load_part(entry: Mapping[str, Any]) -> Part:
    """The file's part, checked against the file's own centroid and hull edges."""
    name = str(entry.get("name", "part"))
    part = make_part(entry["polygon"], name=name)
    if not np.allclose(part.center_of_gravity, entry["centroid"], atol=GEOMETRY_TOLERANCE, rtol=0.0):
        raise ConformanceFileError(f"part {name!r}: the file's centroid {entry['centroid']} differs from the "
                                   f"polygon's area centroid {part.center_of_gravity.tolist()}")
    edges = entry["edges"]
    if len(edges) != part.vertex_count:
        raise ConformanceFileError(f"part {name!r}: the file lists {len(edges)} hull edges, the polygon has "
                                   f"{part.vertex_count}")
    for given, ours in zip(edges, part.edges):
        if not (angles_close(given["normal_angle"], ours.normal_angle, ANGLE_TOLERANCE)
                and np.allclose(given["from"], ours.start, atol=GEOMETRY_TOLERANCE, rtol=0.0)
                and np.allclose(given["to"], ours.end, atol=GEOMETRY_TOLERANCE, rtol=0.0)):
            raise ConformanceFileError(f"part {name!r}: the file's hull edge {given} differs from edge "
                                       f"{ours.index} of the polygon's hull ({ours})")
    return part


def _file_state(part: Part, edge_normal_angle: float, palm: str) -> StateId:
    return state_id(part, part.edge_index(edge_normal_angle, ANGLE_TOLERANCE), palm)


def check_stable_states(part: Part, entry: Mapping[str, Any], palm_length: float) -> Mismatch | None:
    """Compare the complete set of stable states at (phi, beta)."""
    phi, beta = entry["phi"], entry["beta"]
    got = stable_states(part, phi, beta, palm_length)
    unmatched = list(got)
    missing = []
    for expected in entry["states"]:
        match = next((pose for pose in unmatched
                      if pose.state.matches(expected["edge_normal_angle"], expected["palm"], ANGLE_TOLERANCE)
                      and angles_close(pose.theta, expected["theta"], ANGLE_TOLERANCE)), None)
        if match is None:
            missing.append(expected)
        else:
            unmatched.remove(match)
    if not missing and not unmatched:
        return None
    return Mismatch(
        f"{part.name}: stable states at phi={phi:.9f}, beta={beta:.9f}",
        "; ".join(_state_text(s["edge_normal_angle"], s["palm"], s["theta"]) for s in entry["states"]) or "none",
        "; ".join(_state_text(p.state.edge_normal_angle, p.state.palm, p.theta) for p in got) or "none")


def check_tilt_boundary(part: Part, entry: Mapping[str, Any], palm_length: float) -> Mismatch | None:
    """Compare the stable beta intervals of a state at fixed phi, and the exit at each end."""
    phi = entry["phi"]
    state = _file_state(part, entry["edge_normal_angle"], entry["palm"])
    what = f"{part.name}: stable beta intervals of {_state_text(entry['edge_normal_angle'], entry['palm'])} " \
           f"at phi={phi:.9f}"
    expected = entry["stable_beta_intervals"]
    got = stable_beta_intervals(part, state, phi, palm_length)
    expected_text = ", ".join(f"[{i['beta_min']:+.7f}, {i['beta_max']:+.7f}]" for i in expected) or "none"
    got_text = ", ".join(f"[{lo:+.7f}, {hi:+.7f}]" for lo, hi in got) or "none"
    if len(got) != len(expected) or any(
            abs(lo - i["beta_min"]) > INTERVAL_TOLERANCE or abs(hi - i["beta_max"]) > INTERVAL_TOLERANCE
            for (lo, hi), i in zip(got, expected)):
        return Mismatch(what, expected_text, got_text)
    for (lo, hi), interval in zip(got, expected):
        for key, beta in (("decreasing_beta", lo - EXIT_OFFSET), ("increasing_beta", hi + EXIT_OFFSET)):
            exit_expected = interval["exits"][key]
            exit_got = _result_outcome(release_from_state(part, state, phi, beta, palm_length))
            if not _outcomes_agree(exit_expected, exit_got):
                return Mismatch(f"{what}: exit {key} of [{lo:+.7f}, {hi:+.7f}] (beta={beta:+.7f})",
                                _outcome_text(exit_expected), _outcome_text(exit_got))
    return None


def check_fall(part: Part, entry: Mapping[str, Any]) -> Mismatch | None:
    """Compare a quasi-static fall's target state and energy margin (no palm limit)."""
    phi, beta, theta = entry["phi"], entry["beta"], entry["start_theta"]
    expected = {"outcome": "fall", "edge_normal_angle": entry["edge_normal_angle"], "palm": entry["palm"],
                "energy_margin": entry["energy_margin"]}
    got = _result_outcome(fall(part, phi, beta, theta))
    if _outcomes_agree(expected, got):
        return None
    return Mismatch(f"{part.name}: fall at phi={phi:.9f}, beta={beta:.9f} from theta={theta:+.9f}",
                    _outcome_text(expected), _outcome_text(got))


def _unknown_keys(value: Any, schema: Mapping[str, Any] | None, where: str) -> list[str]:
    """Where ``value`` (a mapping, or a list of them) has keys that ``schema`` does not know, as paths."""
    if schema is None:
        return []
    found = []
    for k, item in enumerate(value if isinstance(value, list) else [value]):
        at = f"{where}[{k}]" if isinstance(value, list) else where
        if isinstance(item, Mapping):      # (anything else is malformed: its check says so)
            for key, nested in item.items():
                found += _unknown_keys(nested, schema[key], f"{at}.{key}") if key in schema else [f"{at}.{key}"]
    return found


def _checks(document: Mapping[str, Any], source: str) -> Iterator[tuple[str, Callable[[], Mismatch | None]]]:
    """(label, check) for every entry of the file, in file order.

    Raises:
        ConformanceFileError: a part entry that is not an object, has a key the format does not know anywhere
            in it (a misspelt key would go unchecked) or describes its part wrongly.
    """
    for index, part_entry in enumerate(document["parts"]):
        if not isinstance(part_entry, Mapping):
            raise ConformanceFileError(f"{source}: parts[{index}] is not an object")
        unknown = _unknown_keys(part_entry, PART_SCHEMA, f"parts[{index}]")
        if unknown:
            raise ConformanceFileError(f"{source}: keys the format does not know (they would go unchecked): "
                                       f"{', '.join(unknown[:5])}{' ...' if len(unknown) > 5 else ''}")
        try:
            part = _load_part(part_entry)
            palm_length = float(part_entry.get("palm_length", math.inf))
        except ConformanceFileError:
            raise
        except (KeyError, TypeError, ValueError) as exc:      # ValueError: a bad polygon or number in the file
            raise ConformanceFileError(f"{source}: malformed part parts[{index}] ({type(exc).__name__}: {exc})") \
                from None
        for i, entry in enumerate(part_entry.get("stable_states", [])):
            yield f"{part.name} stable_states[{i}]", lambda e=entry: check_stable_states(part, e, palm_length)
        for i, entry in enumerate(part_entry.get("tilt_boundaries", [])):
            yield f"{part.name} tilt_boundaries[{i}]", lambda e=entry: check_tilt_boundary(part, e, palm_length)
        for i, entry in enumerate(part_entry.get("falls", [])):
            yield f"{part.name} falls[{i}]", lambda e=entry: check_fall(part, e)


def check_vectors(path: str | os.PathLike) -> ConformanceReport:
    """Run every check of a conformance vectors file.

    Raises:
        ConformanceFileError: the file is unreadable, not in the expected format (an entry or part that is
            malformed, a key the format does not know) or holds no vectors.
    """
    try:
        with open(path, encoding="utf-8") as stream:
            document = json.load(stream)
    except (OSError, json.JSONDecodeError) as exc:
        raise ConformanceFileError(f"cannot read conformance vectors {os.fspath(path)!r}: {exc}") from None
    if not isinstance(document, Mapping) or not isinstance(document.get("parts"), list):
        raise ConformanceFileError(f"{os.fspath(path)}: expected a JSON object with a list 'parts'")
    source = os.fspath(path)
    report = ConformanceReport()
    for label, check in _checks(document, source):
        try:
            mismatch = check()
        except (KeyError, TypeError, ValueError) as exc:      # ValueError: a bad palm or number in the entry
            raise ConformanceFileError(f"{source}: malformed entry {label} ({type(exc).__name__}: {exc})") from None
        report.record(label, mismatch)
    if report.passed + report.failed == 0:
        raise ConformanceFileError(f"{source}: no vectors to check (no part has stable_states, tilt_boundaries "
                                   "or falls entries)")
    return report


def cli_main(argv: Sequence[str]) -> int:
    """``cone-manipulator conformance FILE [--verbose]``."""
    parser = argparse.ArgumentParser(prog="cone-manipulator conformance",
                                     description="Check the cone model against a conformance vectors file.")
    parser.add_argument("file", help="conformance vectors, e.g. shared/conformance/cone_model_v1.json")
    parser.add_argument("--verbose", "-v", action="store_true", help="also list every check that passed")
    args = parser.parse_args(list(argv))
    try:
        report = check_vectors(args.file)
    except ConformanceFileError as exc:
        print(f"cone-manipulator conformance: {exc}", file=sys.stderr)
        return 2
    if args.verbose:
        for label in report.passed_checks:
            print(f"ok {label}")
    for mismatch in report.mismatches:
        print(mismatch)
    print(report.summary)
    return 0 if report.ok else 1
