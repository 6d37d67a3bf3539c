"""Planner, simulator and ROS 2 nodes for a two-palm cone parts manipulator."""
