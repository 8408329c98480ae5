# A real Fetch instead of the simulator: robot_ros (the ROS 1 bridge) takes robot_sim's place.
#
#   ROS_MASTER_URI=http://fetch:11311 ROS_IP=10.0.0.5 \
#     docker compose -f docker-compose.yml -f docker-compose.override.yml -f docker-compose.ros.yml up -d
#
# The bridge runs on the host's network (ROS nodes connect to each other directly: the robot's
# controllers open TCP connections back to ROS_IP) and reaches the rig's router on the port the
# override publishes on 127.0.0.1 (host networking everywhere: use docker-compose.host.yml
# instead of the override). It keeps robot_sim's name on the rig, so the study, the health
# checks and the recorder are unchanged. Its image is the project's built on a base with
# Debian's rospy (deploy/build-images.sh --ros builds both offline). Keep SC_LOCKSTEP unset: the
# bridge refuses lockstep (exit 2). Settings: ROS_MASTER_URI [http://localhost:11311],
# ROS_IP [127.0.0.1: this machine's address on the robot's network], SC_ROS_IMAGE
# [shared-control-rig-ros:latest], SC_ROS_BASE_IMAGE [python:3.11-slim], SC_ROBOT_ROS_ARGS
# (e.g. "--ros-config /data/ros.toml --reset-motion experimenter").
services:
  robot_sim:
    image: ${SC_ROS_IMAGE:-shared-control-rig-ros:latest}
    build:
      context: .
      args:
        BASE_IMAGE: ${SC_ROS_BASE_IMAGE:-python:3.11-slim}
        ROS_PACKAGES: python3-rospy python3-sensor-msgs python3-geometry-msgs python3-actionlib python3-genpy python3-trajectory-msgs
    command: ["sc-service", "robot_ros"]
    network_mode: host
    environment:
      SC_CONNECT: tcp/127.0.0.1:${SC_ROUTER_PORT:-7447}
      SC_ARGS: ${SC_ROBOT_ROS_ARGS:-}
      ROS_MASTER_URI: ${ROS_MASTER_URI:-http://localhost:11311}
      ROS_IP: ${ROS_IP:-127.0.0.1}
