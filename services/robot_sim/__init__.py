"""The robot_sim service."""
