cmake_minimum_required(VERSION 3.8)
project(maisac_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ComplexArray.msg"
  "msg/MAState.msg"
  "msg/Pulse.msg"
  "msg/MAStateCpi.msg"
  "msg/PulseCpi.msg"
  "msg/ProbingReference.msg"
  "msg/DlReference.msg"
  "msg/Observation.msg"
  "msg/ObservationCpi.msg"
  "msg/DDMap.msg"
  "msg/Detection.msg"
  "msg/Design.msg"
  "msg/LinkReport.msg"
  "msg/CpiStatus.msg"
  "msg/NodeActivity.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

# PyPI-wheel workaround (see /work/shared/ros2/RECIPES.md): the message wheels' exported CMake
# targets carry the wheel builders' include paths (/opt/python/...), which do not exist here and
# make generation fail. Point them at this machine's Python/NumPy headers. Harmless on a normal
# ROS install, where no imported target matches.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_t IN LISTS _imported)
  get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc AND "${_inc}" MATCHES "/opt/python/")
    set_target_properties(${_t} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
