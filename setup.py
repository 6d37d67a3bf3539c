"""Setup script of the cone_manipulator ament_python package."""

from glob import glob

from setuptools import find_namespace_packages, setup

PACKAGE = "cone_manipulator"

setup(
    name=PACKAGE,
    version="0.1.0",
    # All of cone_manipulator's folders, with or without an __init__.py
    # (find_packages would silently leave out a subpackage that lacks one);
    # never the tests.
    packages=find_namespace_packages(include=[PACKAGE, PACKAGE + ".*"], exclude=["*.__pycache__", "test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", sorted(glob("config/*.yaml"))),
    ],
    include_package_data=True,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Cone manipulator maintainers",
    maintainer_email="maintainers@cone-manipulator.dev",
    description="Planner, simulator and ROS 2 nodes for a two-palm cone parts manipulator.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "cone-manipulator = cone_manipulator.cli:main",
            "cone_planner = cone_manipulator.ros.process:planner",
            "cone_driver = cone_manipulator.ros.process:driver",
        ],
    },
)
