"""python -m services.robot_sim: the kinematic Fetch arm, grasp detection and the rig's clock.

Settings come from the SimConfig defaults, then ``--sim-config FILE`` (TOML of SimConfig
fields), then the flags below. Stops cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading

from common.scene import DEFAULT_SCENE, load_scene
from common.session import SessionOptions
from services.robot_sim.config import SimConfig

__all__ = ["add_args", "config_from_args", "run"]

DESCRIPTION = (
    "Kinematic Fetch arm (pinocchio) driven by RobotCommand twists: publishes RobotState every "
    "tick and GraspEvents, serves the scene, answers reset on the control queryable. "
    "Real time at --rate, or --lockstep with the command pipeline."
)


def add_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("robot_sim")
    g.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene TOML file (default: the project's default scene)")
    g.add_argument("--sim-config", metavar="FILE", help="TOML file of SimConfig fields; flags below override it")
    g.add_argument("--rate", type=float, dest="rate_hz", help="tick rate in Hz (default 100)")
    g.add_argument(
        "--lockstep",
        action="store_true",
        default=None,
        help="advance a tick only when the command answering the last state arrived",
    )
    g.add_argument(
        "--lockstep-timeout",
        type=float,
        dest="lockstep_timeout_s",
        help="lockstep: wall seconds to wait for that command before publishing the state again "
        "(never stepping without it; default 2)",
    )
    g.add_argument(
        "--command-timeout",
        type=float,
        dest="command_timeout_s",
        help="commands older than this many seconds of message time stop the arm (default 0.1)",
    )
    g.add_argument("--torso-height", type=float, dest="torso_height", help="fixed torso lift in m (default 0.35)")
    g.add_argument(
        "--grasp-position-tol",
        type=float,
        dest="grasp_position_tol",
        help="grasp succeeds within this distance (m) of a grasp keypoint (default 0.02)",
    )
    g.add_argument(
        "--grasp-angle-tol-deg",
        type=float,
        dest="grasp_angle_tol_deg",
        help="...and within this angle in degrees (default 15)",
    )


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """SimConfig from defaults, the --sim-config file, then flags (ValueError names the field)."""
    config = SimConfig.from_toml(args.sim_config) if args.sim_config else SimConfig()
    angle = None if args.grasp_angle_tol_deg is None else math.radians(args.grasp_angle_tol_deg)
    return config.with_overrides(
        rate_hz=args.rate_hz,
        lockstep=args.lockstep,
        lockstep_timeout_s=args.lockstep_timeout_s,
        command_timeout_s=args.command_timeout_s,
        torso_height=args.torso_height,
        grasp_position_tol=args.grasp_position_tol,
        grasp_angle_tol=angle,
    )


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    from common.service import Node  # late imports: --help must not need zenoh or pinocchio
    from services.robot_sim.node import SimNode
    from services.robot_sim.sim import ArmSim

    config = config_from_args(args)
    sim = ArmSim(load_scene(args.scene), config)
    with Node("robot_sim", opts) as node:
        sim_node = SimNode(node, sim)
        node.log.info(
            "robot_sim up: %s, %.0f Hz, torso %.3f m, scene %s",
            "lockstep" if config.lockstep else "real time",
            config.rate_hz,
            config.torso_height,
            args.scene,
        )
        sim_node.run(stop)
        counts = ", ".join(f"{name} {count}" for name, count in sim.counters().items())
        node.log.info(
            "robot_sim stopping after %d ticks (%s, lockstep_timeouts %d)", sim.tick, counts, sim_node.lockstep_timeouts
        )


if __name__ == "__main__":
    from common.runtime import service_main

    sys.exit(service_main("robot_sim", DESCRIPTION, add_args, run))
