# Build this folder in a ROS 2 workspace (colcon build) for `ros2 bag play` and `ros2 topic echo` of vchain's bags;
# Foxglove, PlotJuggler and rosbags read the definitions from the bag itself.
cmake_minimum_required(VERSION 3.8)
project(vchain_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Arrival.msg" "msg/TaskValues.msg" "msg/RobotStatus.msg" "msg/RobotEvent.msg"
  DEPENDENCIES std_msgs)
ament_package()
