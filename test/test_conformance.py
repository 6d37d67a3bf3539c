"""The mechanics reproduce every entry of the shared conformance vectors."""

from __future__ import annotations

import json

import pytest

from cone_manipulator.core.conformance import ConformanceFileError, check_vectors, cli_main
from conftest import CONFORMANCE_VECTORS as VECTORS

needs_vectors = pytest.mark.skipif(not VECTORS.exists(), reason=f"conformance vectors not found at {VECTORS} "
                                   "(the shared/ folder beside the checkout)")


@needs_vectors
def test_every_conformance_entry_passes():
    report = check_vectors(VECTORS)
    assert report.failed == 0, "\n".join(str(m) for m in report.mismatches)
    assert report.passed > 0
    document = json.loads(VECTORS.read_text())
    entries = sum(len(p[k]) for p in document["parts"] for k in ("stable_states", "tilt_boundaries", "falls"))
    assert report.passed == entries


@needs_vectors
def test_cli_prints_the_summary_and_exits_zero(capsys):
    assert cli_main([str(VECTORS)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1].endswith(" passed, 0 failed")


@needs_vectors
def test_a_corrupted_theta_is_one_failure(tmp_path, capsys):
    document = json.loads(VECTORS.read_text())
    entry = next(e for e in document["parts"][0]["stable_states"] if e["states"])
    entry["states"][0]["theta"] += 1e-3
    corrupted = tmp_path / "corrupted.json"
    corrupted.write_text(json.dumps(document))
    report = check_vectors(corrupted)
    assert report.failed == 1 and len(report.mismatches) == 1
    assert cli_main([str(corrupted)]) == 1
    out = capsys.readouterr().out
    assert "MISMATCH" in out and "expected:" in out and "got:" in out
    assert out.splitlines()[-1] == f"{report.passed} passed, 1 failed"


@needs_vectors
def test_corrupted_interval_exit_and_margin_are_failures(tmp_path):
    document = json.loads(VECTORS.read_text())
    part = document["parts"][1]
    part["tilt_boundaries"][0]["stable_beta_intervals"][0]["beta_max"] += 1e-4
    part["tilt_boundaries"][1]["stable_beta_intervals"][0]["exits"]["increasing_beta"] = {"outcome": "unsupported"}
    part["falls"][0]["energy_margin"] += 3e-6
    corrupted = tmp_path / "corrupted.json"
    corrupted.write_text(json.dumps(document))
    assert check_vectors(corrupted).failed == 3


def test_unreadable_or_malformed_files_are_reported(tmp_path, capsys):
    with pytest.raises(ConformanceFileError, match="cannot read"):
        check_vectors(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"parts": "none"}')
    with pytest.raises(ConformanceFileError, match="'parts'"):
        check_vectors(bad)
    assert cli_main([str(bad)]) == 2
    assert "conformance" in capsys.readouterr().err
    square = [[0, 0], [0.02, 0], [0.02, 0.02], [0, 0.02]]
    entries = ({"polygon": square[:2]}, {"polygon": [["a", 0], [0.02, 0], [0.02, 0.02]]})
    for entry in entries:      # a bad polygon in the file (the core's ValueError): malformed (exit 2), not a traceback
        bad.write_text(json.dumps({"parts": [{"name": "square", "palm_length": 0.25} | entry]}))
        with pytest.raises(ConformanceFileError, match=r"malformed part parts\[0\] \(InvalidPartError"):
            check_vectors(bad)


@needs_vectors
def test_a_malformed_entry_is_named(tmp_path):
    document = json.loads(VECTORS.read_text())
    part = document["parts"][1]
    del part["falls"][2]["beta"]
    path = tmp_path / "malformed.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ConformanceFileError, match=rf"malformed entry {part['name']} falls\[2\] \(KeyError: 'beta'"):
        check_vectors(path)


@needs_vectors
def test_a_misspelt_section_or_a_file_without_vectors_is_an_error(tmp_path, capsys):
    """A section the format does not know would go unchecked, and a file of no entries would pass: both exit 2."""
    document = json.loads(VECTORS.read_text())
    document["parts"][0]["fall"] = document["parts"][0].pop("falls")
    path = tmp_path / "misspelt.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ConformanceFileError, match=r"keys the format does not know .*: parts\[0\]\.fall$"):
        check_vectors(path)
    document["parts"][0]["falls"] = document["parts"][0].pop("fall")
    exit_ = document["parts"][1]["tilt_boundaries"][2]["stable_beta_intervals"][0]["exits"]["decreasing_beta"]
    exit_["target_stabel"] = exit_.pop("target_stable", True)         # one level down: the same
    path.write_text(json.dumps(document))
    with pytest.raises(ConformanceFileError, match=r"parts\[1\]\.tilt_boundaries\[2\]\.stable_beta_intervals\[0\]"
                                                   r"\.exits\.decreasing_beta\.target_stabel$"):
        check_vectors(path)
    for part in document["parts"]:
        for section in ("stable_states", "tilt_boundaries", "falls", "fall"):
            part.pop(section, None)
    path.write_text(json.dumps(document))
    assert cli_main([str(path)]) == 2
    assert "no vectors to check" in capsys.readouterr().err


def test_a_file_whose_part_disagrees_with_its_polygon_is_rejected(tmp_path):
    document = {"parts": [{"name": "square", "polygon": [[0, 0], [0.02, 0], [0.02, 0.02], [0, 0.02]],
                           "centroid": [0.011, 0.01], "edges": [], "palm_length": 0.25}]}
    path = tmp_path / "square.json"
    path.write_text(json.dumps(document))
    with pytest.raises(ConformanceFileError, match="centroid"):
        check_vectors(path)
