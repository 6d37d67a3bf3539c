cmake_minimum_required(VERSION 3.16)
project(cone_manipulator_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RestState.msg"
  "msg/PartGeometry.msg"
  "msg/ObjectState.msg"
  "msg/ConeConfiguration.msg"
  "msg/PlanStep.msg"
  "msg/DeviceLimits.msg"
  "msg/TransitionArc.msg"
  "srv/Reorient.srv"
  "srv/GetTransitionGraph.srv"
  "srv/ResetSimulation.srv"
  "action/ReorientPart.action"
  DEPENDENCIES std_msgs geometry_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
