"""Validation, cleaning and canonical hull order of parts (cone_manipulator.core.part)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from cone_manipulator.core import part as part_module
from cone_manipulator.core.part import (InvalidPartError, load_parts_library, make_part, parse_polygon,
                                        parts_from_mapping, resolve_part)

SQUARE = [[0.0, 0.0], [0.02, 0.0], [0.02, 0.02], [0.0, 0.02]]


@pytest.mark.parametrize("vertices, message", [
    ([["a", 0], [1, 0], [0, 1]], "list of \\(x, y\\) numbers"),
    ([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], "list of \\(x, y\\) pairs"),
    ([0.0, 0.01, 0.02], "list of \\(x, y\\) pairs"),
    ([[0, 0], [0.01, 0]], "at least 3 vertices"),
    ([[0, 0], [0.01, 0], [math.nan, 0.01]], "finite"),
    ([[0, 0], [0.01, 0], [0.0, math.inf]], "finite"),
    ([[0, 0], [20.0, 0], [0, 0.01]], "absurd"),
    ([[0, 0], [1e-6, 0], [0, 1e-6]], "spans only"),
    ([[0, 0], [0.02, 0.02], [0.02, 0], [0, 0.02]], "intersects itself"),
    ([[0, 0], [0.01, 0.01], [0.02, 0.02]], "zero area"),
    ([[0, 0], [0.02, 0], [0.01, 0], [0.03, 0]], "intersects itself"),   # folds back on itself
    ([[0.03, -7e-11], [0.0, 1e-11], [0.025, 4e-11], [0.025, -8e-11]], "convex hull is collinear"),  # a sliver
])
def test_invalid_outlines_are_rejected_with_a_reason(vertices, message):
    with pytest.raises(InvalidPartError, match=message):
        make_part(vertices, name="bad")


@pytest.mark.parametrize("cg, message", [
    ([0.03, 0.01], "not strictly inside"),
    ([0.02, 0.01], "not strictly inside"),       # on an edge
    ([0.0, 0.0], "not strictly inside"),         # at a vertex
    ([0.01], "two finite numbers"),
    ([0.01, math.nan], "two finite numbers"),
])
def test_invalid_centre_of_gravity_is_rejected(cg, message):
    with pytest.raises(InvalidPartError, match=message):
        make_part(SQUARE, center_of_gravity=cg)


def test_the_message_names_the_part():
    with pytest.raises(InvalidPartError, match="'widget'"):
        make_part([[0, 0], [0.01, 0]], name="widget")


def test_duplicate_and_collinear_vertices_are_removed():
    noisy = [[0.0, 0.0], [0.0, 0.0], [0.01, 0.0], [0.02, 0.0], [0.02, 0.01], [0.02, 0.02], [0.0, 0.02], [0.0, 0.0]]
    part = make_part(noisy)
    assert len(part.outline) == 4
    assert np.allclose(part.hull, SQUARE)
    assert np.allclose(part.center_of_gravity, [0.01, 0.01])


def test_clockwise_input_and_any_start_give_the_canonical_hull():
    reference = make_part(SQUARE)
    for shift in range(4):
        for vertices in (np.roll(SQUARE, shift, axis=0), np.roll(SQUARE, shift, axis=0)[::-1]):
            part = make_part(vertices)
            assert np.allclose(part.hull, reference.hull)
            assert np.allclose(part.edge_normal_angles, reference.edge_normal_angles)
    assert np.allclose(reference.hull[0], [0.0, 0.0])     # lowest x, then lowest y
    assert np.allclose(reference.edge_normal_angles, [-math.pi / 2, 0.0, math.pi / 2, math.pi])


def test_edges_run_counter_clockwise_with_outward_normals():
    part = make_part([[0.0, 0.0], [0.05, 0.0], [0.058, 0.02], [0.025, 0.037], [-0.007, 0.017]])
    assert np.allclose(part.hull[0], [-0.007, 0.017])
    for i, edge in enumerate(part.edges):
        assert edge.index == i
        assert np.allclose(edge.start, part.hull[i]) and np.allclose(edge.end, part.hull[(i + 1) % len(part.hull)])
        normal = np.array([math.cos(edge.normal_angle), math.sin(edge.normal_angle)])
        assert np.dot(normal, np.subtract(edge.end, edge.start)) == pytest.approx(0.0, abs=1e-15)
        assert np.dot(normal, np.subtract(part.center_of_gravity, edge.start)) < 0.0
    assert np.all(np.diff(np.mod(part.edge_normal_angles - part.edge_normal_angles[0], 2 * math.pi)) > 0)
    assert part.edge_index(part.edge_normal_angles[2] + 2 * math.pi) == 2
    with pytest.raises(KeyError, match="no hull edge"):
        part.edge_index(part.edge_normal_angles[2] + 0.01)
    for angle in (math.nan, math.inf, -math.inf):       # no normal: was edge 0 (argmin of all-NaN differences)
        with pytest.raises(KeyError, match="no hull edge"):
            part.edge_index(angle)


def test_non_convex_part_uses_its_hull_but_its_own_area_centroid():
    part = load_parts_library()["l_bracket"]
    assert len(part.outline) == 6 and len(part.hull) == 5
    assert not any(np.allclose(v, [0.012, 0.012]) for v in part.hull)
    horizontal, vertical = 0.05 * 0.012, 0.012 * 0.028
    expected = (horizontal * np.array([0.025, 0.006]) + vertical * np.array([0.006, 0.026])) / (horizontal + vertical)
    assert np.allclose(part.center_of_gravity, expected, atol=1e-15)
    assert part.area == pytest.approx(horizontal + vertical)
    hull_only = make_part(part.hull)
    assert not np.allclose(hull_only.center_of_gravity, part.center_of_gravity, atol=1e-4)


def test_explicit_cg_and_hull_from_cg():
    part = make_part(SQUARE, center_of_gravity=[0.005, 0.015])
    assert np.allclose(part.hull_from_cg, np.array(SQUARE) - [0.005, 0.015])
    assert part.radius == pytest.approx(math.hypot(0.015, 0.015))


def test_transformed_moves_the_cg_along():
    part = make_part(SQUARE, center_of_gravity=[0.005, 0.015])
    mirrored = part.transformed(mirror_x=True)
    assert np.allclose(mirrored.center_of_gravity, [-0.005, 0.015])
    turned = part.transformed(rotation_angle=math.pi / 2, offset=(1.0, 0.0), scale=2.0)
    assert np.allclose(turned.center_of_gravity, [1.0 - 0.03, 0.01])
    assert np.allclose(np.sort(turned.edge_normal_angles), np.sort(part.edge_normal_angles))


def test_parse_polygon_and_resolve_part():
    assert parse_polygon("0,0 0.02,0 0,0.02") == [(0.0, 0.0), (0.02, 0.0), (0.0, 0.02)]
    with pytest.raises(InvalidPartError, match="x1,y1"):
        parse_polygon("0,0 0.02;0")
    for text in ("0,0 0.05,0 0.05", "0,0 0.05,0,1 0,0.05", "", "  "):   # not x,y pairs: said so, not numpy's words
        with pytest.raises(InvalidPartError, match="x1,y1"):
            parse_polygon(text)
    library = load_parts_library()
    assert resolve_part("pentagon", library=library) is library["pentagon"]
    assert resolve_part(vertices=SQUARE).vertex_count == 4
    with pytest.raises(InvalidPartError, match="unknown part 'gear'"):
        resolve_part("gear", library=library)
    with pytest.raises(InvalidPartError, match="either"):
        resolve_part("pentagon", vertices=SQUARE, library=library)
    with pytest.raises(InvalidPartError, match="either"):
        resolve_part()


def test_library_entries_are_validated(tmp_path):
    with pytest.raises(InvalidPartError, match="needs 'vertices'"):
        parts_from_mapping({"blob": {"description": "no outline"}})
    bad = tmp_path / "parts.yaml"
    bad.write_text("- just\n- a list\n")
    with pytest.raises(InvalidPartError, match="expected a mapping"):
        load_parts_library(bad)
    good = tmp_path / "good.yaml"
    good.write_text("parts:\n  tri:\n    vertices: [[0, 0], [0.02, 0], [0, 0.02]]\n    description: small\n")
    parts = load_parts_library(good)
    assert list(parts) == ["tri"] and parts["tri"].description == "small"


def test_outside_a_checkout_and_a_ros_environment_the_library_is_looked_for_under_the_prefix(monkeypatch, tmp_path):
    """Code installed without its checkout, AMENT_PREFIX_PATH unset: the ament index raised OSError; the next
    place in the documented order is the prefix's share folder."""
    monkeypatch.delenv("CONE_MANIPULATOR_PARTS", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.setattr(part_module, "__file__", str(tmp_path / "site-packages" / "cone_manipulator" / "core" /
                                                     "part.py"))
    assert part_module.default_library_path() == \
        Path(sys.prefix) / "share" / "cone_manipulator" / "config" / "parts.yaml"
