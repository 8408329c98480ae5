"""The simulated operator draws its participants from a population file (``--population-file``,
what ``rig study --population FILE`` passes to the input service): real zenoh sessions on loopback."""

from __future__ import annotations

import argparse

import pytest

from common.keys import Topic
from common.messages import RobotState, TrialEvent
from common.scene import load_scene
from services.input.node import OperatorNode, _population, add_args
from services.input.population import FITTED, Lognormal, Population
from services.input.population_file import PopulationFileError, write_population
from services.input.simulated import SimulatedOperator
from tests.conftest import wait_for

KNOWN = Population(beta=Lognormal(6.0, 0.0, 6.0, 6.0), more=(("switch_cost", Lognormal(0.9, 0.0, 0.9, 0.9)),))


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_args(p)
    return p.parse_args(list(argv))


def test_a_population_file_gives_the_operator_its_participants(make_node, tmp_path):
    path = tmp_path / "population.toml"
    write_population(path, KNOWN)
    people = _population(_args("--source", "simulated", "--population", "--population-file", str(path)))
    assert people == KNOWN
    study = make_node("study")
    node = make_node("input", announce=False)
    op = OperatorNode(node, SimulatedOperator(load_scene(), seed=0), population=people)
    trials, states = study.publisher(Topic.TRIAL_EVENT), study.publisher(Topic.ROBOT_STATE)
    assert trials.wait_matched() and states.wait_matched()
    trials.put(TrialEvent(kind="trial_start", trial_id=4, round=0, object="A", condition="none", attempt=0, seed=77))
    assert wait_for(lambda: op.operator._pending is not None)
    states.put(RobotState(trial_id=4, tick=9, stamp_ns=90_000_000, gripper_pose=load_scene().start_pose))
    assert wait_for(lambda: op.answered == 1)
    assert op.operator.config == KNOWN.draw(77) != FITTED.draw(77)
    assert (op.operator.config.beta, op.operator.config.switch_cost) == (6.0, 0.9)


def test_population_file_needs_population_and_a_readable_file(tmp_path):
    assert _population(_args("--source", "simulated", "--population")) is True
    with pytest.raises(ValueError, match="population-file: needs --population"):
        _population(_args("--source", "simulated", "--population-file", str(tmp_path / "p.toml")))
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters.beta]\nmedian = 2.0\n")
    with pytest.raises(PopulationFileError, match="bad.toml"):
        _population(_args("--source", "simulated", "--population", "--population-file", str(bad)))
