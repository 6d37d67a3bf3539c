"""The params file check bringup runs before it starts the nodes (:mod:`cone_manipulator.ros.params_file`)."""

import re
import tempfile

import pytest

from cone_manipulator.core.params_file import load_document, node_parameters
from cone_manipulator.core.planner import PlannerSettings
from cone_manipulator.plan_command import default_params_file
from cone_manipulator.ros.driver_node import PARAMETERS as DRIVER
from cone_manipulator.ros.params_file import params_file_problems
from cone_manipulator.ros.planner_node import PARAMETERS as PLANNER

NODES = {"cone_planner": PLANNER, "cone_driver": DRIVER}


def check(tmp_path, text: str):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return params_file_problems(path, NODES)


def test_the_package_params_file_passes():
    assert params_file_problems(default_params_file(), NODES) == ([], [])


def test_wildcard_sections_standard_parameters_and_qos_overrides_are_accepted(tmp_path):
    result = check(tmp_path, "/**:\n  ros__parameters:\n    use_sim_time: true\n    palm_length: 0.3\n"
                             "    backend: sim\n    qos_overrides:\n      /joint_states:\n        publisher:\n"
                             "          depth: 5\n/cone_driver:\n  ros__parameters:\n    friction: 0.2\n")
    assert result == ([], [])


def test_every_problem_is_named_with_its_section(tmp_path):
    problems, warnings = check(tmp_path, "/**:\n  ros__parameters:\n    max_velocity: [1, 0.5]\n    bogus: 1\n"
                                         "    use_sim_time: 1\ncone_drvier:\n  ros__parameters: {}\n"
                                         "cone_planner:\n  ros__parameters:\n    settle_time: 100.0\n"
                                         "    joint_names: [hinge, 2]\n")
    assert problems == [
        "section '/**': max_velocity must be a non-empty list of floats, got [1, 0.5] (write 1.0, not 1)",
        "/**: unknown parameter 'bogus', which the node would ignore; known: " + ", ".join(sorted(
            {s.name for s in PLANNER + DRIVER} | {"use_sim_time", "start_type_description_service"})),
        "section '/**': use_sim_time must be a boolean, got an integer 1",
        "section 'cone_planner': settle_time values must lie in [0.001, 60], got 100.0",
        "section 'cone_planner': joint_names must be a non-empty list of strings, got ['hinge', 2]",
    ]
    assert warnings == ["section 'cone_drvier' applies to none of the nodes cone_planner, cone_driver: it is not used"]


def test_an_empty_file_and_a_list_are_not_params_files(tmp_path):
    assert check(tmp_path, "").problems == ["empty: no node sections"]
    assert check(tmp_path, "[1, 2]\n").problems == [
        "not a mapping of node names to sections (cone_planner: {ros__parameters: {...}}) but a list"]


def test_floats_with_an_exponent_and_rcl_wildcard_patterns_are_read_as_rcl_reads_them(tmp_path):
    """PyYAML reads 6e-3 as a string (rcl: a float), and /**/cone_driver is a pattern rcl applies to the driver:
    both made bringup refuse a file the nodes accept."""
    text = ("/**/cone_driver:\n  ros__parameters:\n    max_velocity: [5e-1, 0.5]\n"
            "cone_planner:\n  ros__parameters:\n    flat_start_tilt: 6e-3\n")
    assert check(tmp_path, text) == ([], [])
    document = load_document(text)
    assert node_parameters(document, "cone_driver") == {"max_velocity": [0.5, 0.5]}
    assert node_parameters(document, "cone_planner") == {"flat_start_tilt": 0.006}
    assert PlannerSettings.from_params_file(tmp_path / "params.yaml").flat_start_tilt == 0.006


def test_the_planner_settings_see_the_wildcard_sections_the_node_sees(tmp_path):
    """`plan --params` read only the 'cone_planner' section: a palm length under /** was the node's, not the CLI's."""
    path = tmp_path / "params.yaml"
    path.write_text("/**:\n  ros__parameters:\n    palm_length: 0.3\ncone_planner:\n  ros__parameters:\n"
                    "    settle_time: 0.5\n")
    settings = PlannerSettings.from_params_file(path)
    assert settings.limits.palm_length == 0.3 and settings.settle_time == 0.5


def test_sections_apply_in_the_files_order_and_only_on_a_full_match(tmp_path):
    """As rclpy applies them: a later section overrides an earlier one (a /** after the node's own wins), and a
    pattern with a trailing slash names no node (it made the node's section look present)."""
    document = load_document("cone_planner:\n  ros__parameters:\n    palm_length: 0.2\n"
                             "/**:\n  ros__parameters:\n    palm_length: 0.3\n"
                             "cone_driver/:\n  ros__parameters: {}\n")
    assert node_parameters(document, "cone_planner") == {"palm_length": 0.3}
    assert node_parameters(document, "cone_driver") == {"palm_length": 0.3}      # the /** only
    assert node_parameters(load_document("cone_driver/:\n  ros__parameters: {}\n"), "cone_driver") is None
    assert "no section for cone_driver" in " ".join(check(tmp_path, "cone_planner:\n  ros__parameters: {}\n"
                                                               "cone_driver/:\n  ros__parameters: {}\n").problems)


def test_odd_files_are_refused_with_a_message(tmp_path):
    path = tmp_path / "params.yaml"
    for text, reason in (("cone_planner:\n", "must hold exactly 'ros__parameters:'"),   # rcl refuses it; not defaults
                         ("cone_planner:\n  ros__parameters: 3\n", "'ros__parameters' must be a mapping"),
                         ("cone_planner:\n  ros__parameters:\n    settle_time: ._\n", "settle_time"),
                         ("cone_planner: [\n", "not valid YAML")):
        path.write_text(text)
        with pytest.raises(ValueError, match=re.escape(reason)):
            PlannerSettings.from_params_file(path)
    assert load_document("a: ._\nb: -.5\nc: 1.5e3\nd: 1\ne: 1e5\n") == {"a": "._", "b": -0.5, "c": 1500.0, "d": 1,
                                                                       "e": 100000.0}


def test_sections_nested_by_namespace_are_read_as_rcl_reads_them(tmp_path):
    """rcl reads `/**: {cone_planner: {ros__parameters: ...}}` as the section /**/cone_planner (checked with rclpy);
    it was refused as a malformed /** section, so bringup refused a file the nodes read."""
    text = ("/**:\n  cone_planner:\n    ros__parameters:\n      settle_time: 0.9\n"
            "cone1:\n  cone_driver:\n    ros__parameters:\n      friction: 0.3\n"
            "cone_driver:\n  ros__parameters: {}\n")
    document = load_document(text)
    assert node_parameters(document, "cone_planner") == {"settle_time": 0.9}
    assert node_parameters(document, "cone_driver") == {}          # cone1/cone_driver is another node's
    assert check(tmp_path, text) == ([], ["section 'cone1/cone_driver' applies to none of the nodes cone_planner, "
                                          "cone_driver: it is not used"])
    path = tmp_path / "nested.yaml"
    path.write_text(text)
    assert PlannerSettings.from_params_file(path).settle_time == 0.9


#: Plain scalars whose type PyYAML's YAML 1.1 rules and rcl's parser disagree on, and some they agree on.
SCALARS = ["y", "n", "Yes", "off", "True", "inf", "-inf", "nan", ".inf", "-.inf", ".nan", "1_000", "6e-3", "1.5e3",
           "-.5", "1.", "+3", "010", "0x10", "0b101", "2026-01-01", "12:30", "~", "text", "1e400", "1e-400", "5e-324"]


def test_plain_scalars_are_typed_as_rcl_types_them():
    """The reader's values against rclpy's own parse of the same file (bringup refused `use_sim_time: y`, and
    took `inf` for a string; `1_000` for a number, which the node reads as a string)."""
    import math

    import rclpy
    from rclpy.node import Node

    names = {f"p{k}": text for k, text in enumerate(s for s in SCALARS if s != "~")}
    text = "reader_check:\n  ros__parameters:\n" + "".join(f"    {name}: {value}\n" for name, value in names.items())
    ours = node_parameters(load_document(text), "reader_check")
    context = rclpy.Context()
    with tempfile.NamedTemporaryFile("w", suffix=".yaml") as params:
        params.write(text)
        params.flush()
        rclpy.init(context=context, args=["test", "--ros-args", "--params-file", params.name])
        try:
            node = Node("reader_check", context=context, automatically_declare_parameters_from_overrides=True)
            theirs = {name: node.get_parameter(name).value for name in names}
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
    for name, value in theirs.items():
        mine = ours[name]
        assert type(mine) is type(value), (names[name], mine, value)
        assert mine == value or (isinstance(value, float) and math.isnan(value) and math.isnan(mine)), names[name]
    assert load_document("a: ~\nb: \"y\"\n") == {"a": None, "b": "y"}
