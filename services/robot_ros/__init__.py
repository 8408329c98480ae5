"""The robot_ros service: a real Fetch over ROS 1 in robot_sim's place on the rig."""
