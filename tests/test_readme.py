"""The README stays true: it opens with the two commands, and documents every service's flags."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_opens_with_exactly_the_two_commands():
    first_block = re.search(r"```sh\n(.*?)```", README, re.S).group(1)
    commands = [line.split("#")[0].strip() for line in first_block.splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in ci


def _flags(module: str) -> set[str]:
    out = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert out.returncode == 0, out.stderr
    return set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]+)", out.stdout)) - {"--help"}


@pytest.mark.parametrize("service", ["input", "inference", "arbiter", "viz_bridge", "robot_sim", "robot_ros", "study", "recorder",
                                     "router", "router.secure"])
def test_every_flag_of_every_service_is_in_the_readme(service):
    missing = sorted(f for f in _flags(f"services.{service}") if f"`{f}" not in README)
    assert missing == [], f"README does not document {service}'s {missing}"


@pytest.mark.parametrize("command", ["demo", "trial", "check", "attach", "study", "session"])
def test_every_flag_of_the_rig_commands_is_in_the_readme(command):
    missing = sorted(f for f in _flags_of_rig(command) if f not in README)
    assert missing == [], f"README does not document rig {command}'s {missing}"


def _flags_of_rig(command: str) -> set[str]:
    out = subprocess.run([sys.executable, "-m", "rig", command, "--help"], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert out.returncode == 0, out.stderr
    return set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]+)", out.stdout)) - {"--help"}


def test_every_topic_is_in_the_readme_table():
    from common.keys import Topic

    for topic in Topic:
        assert f"`{topic.value}`" in README or topic.value in README, topic
