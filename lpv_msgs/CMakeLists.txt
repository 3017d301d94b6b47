cmake_minimum_required(VERSION 3.8)
project(lpv_msgs)

if(CMAKE_COMPILER_IS_GNUCXX OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wall -Wextra -Wpedantic)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)

set(msg_files
  "msg/SchedulingParameter.msg"
  "msg/AgentState.msg"
  "msg/ControlInput.msg"
  "msg/AgentGains.msg"
  "msg/GainSchedule.msg"
  "msg/EndpointMatches.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
