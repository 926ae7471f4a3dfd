cmake_minimum_required(VERSION 3.16)
project(kw_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/WalkerState.msg"
  "msg/GaitEvent.msg"
  "msg/SwitchEvent.msg"
  "msg/ClutchCommand.msg"
  "msg/ClutchState.msg"
  "msg/ControllerState.msg"
  "msg/PlanarKinematics.msg"
  "srv/SetWalkerState.srv"
  "srv/StepWalker.srv"
  "srv/EstimateParameters.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
