"""ROS 2 nodes and interfaces of the cone manipulator."""
