"""The console commands of the services (``sc-rig-robot-sim``, ...; pyproject's [project.scripts]):
each runs ``python -m services.NAME`` in this process, so a command and ``-m`` are one program."""

from __future__ import annotations

import runpy


def _run(module: str) -> None:
    # alter_sys=False: sys.argv[0] stays the command's name, which argparse shows as the program.
    runpy.run_module(module, run_name="__main__", alter_sys=False)


def robot_sim() -> None:
    _run("services.robot_sim")


def inference() -> None:
    _run("services.inference")


def arbiter() -> None:
    _run("services.arbiter")


def input() -> None:  # noqa: A001 - the service's name
    _run("services.input")


def viz_bridge() -> None:
    _run("services.viz_bridge")


def recorder() -> None:
    _run("services.recorder")


def study() -> None:
    _run("services.study")


def router() -> None:
    _run("services.router")


def robot_ros() -> None:
    _run("services.robot_ros")
