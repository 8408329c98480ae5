"""rig/inprocess.py runs the viz bridge's core between the arbiter's plan and the operator: the
operator's headset view is, at every tick, exactly the set the bridge holds (what a viewer that
applied its HologramScenes holds), shows only its condition's holograms, and runs stay
deterministic."""

from __future__ import annotations

import pytest

import rig.inprocess as inprocess
from common.scene import load_scene
from services.input.display import GHOSTS, GOAL, INSTRUCTION
from services.input.simulated import SimulatedOperator
from services.viz_bridge.holograms import IntentHolograms

SCENE = load_scene()


def _watched(monkeypatch) -> list[set]:
    """Patch the cores so every operator command checks its view against the bridge's set and
    records the namespaces shown."""
    cores: list[IntentHolograms] = []
    seen: list[set] = []

    class Core(IntentHolograms):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            cores.append(self)

    class Operator(SimulatedOperator):
        def command(self, state):
            assert self.view.items == cores[-1].items
            seen.append({ns for ns, _ in self.view.items})
            return super().command(state)

    monkeypatch.setattr(inprocess, "IntentHolograms", Core)
    monkeypatch.setattr(inprocess, "SimulatedOperator", Operator)
    return seen


@pytest.mark.parametrize(
    "condition,shown",
    [("none", {INSTRUCTION}), ("goal", {INSTRUCTION, GOAL}), ("goal+trajectory", {INSTRUCTION, GOAL, GHOSTS})],
)
def test_the_operator_sees_exactly_the_bridges_holograms_of_its_condition(monkeypatch, condition, shown):
    seen = _watched(monkeypatch)
    m = inprocess.run_trial(SCENE, inprocess.TrialSettings("B", 0.5, 3, condition))
    assert m.success
    assert set().union(*seen) == shown
    assert seen[0] == {INSTRUCTION}  # the letter from the trial_start on; intent only once inferred


def test_in_process_trials_are_deterministic_with_the_headset_in_the_loop():
    settings = inprocess.TrialSettings("D", 0.99, 5, "goal+trajectory")
    assert inprocess.run_trial(SCENE, settings) == inprocess.run_trial(SCENE, settings)


def test_what_the_operator_sees_changes_what_it_does():
    """Same seed, same alpha: only the display differs, and so does the hand-over."""
    runs = {
        c: inprocess.run_trial(SCENE, inprocess.TrialSettings("A", 0.99, 2, c)) for c in ("none", "goal+trajectory")
    }
    assert runs["none"].acceptance_pct != runs["goal+trajectory"].acceptance_pct


def test_at_alpha_0_no_display_changes_what_the_operator_does():
    """Nothing moves the arm by itself at alpha 0, so the holograms (shown in every condition
    once inference names a goal) give no evidence to hand over on: bench/fit_population.py runs
    alpha 0 once for all three conditions on the strength of this."""
    from services.input.population import draw

    for seed in (0, 1):
        runs = [
            inprocess.run_trial(SCENE, inprocess.TrialSettings("C", 0.0, seed, c, operator=draw(seed)))
            for c in ("none", "goal", "goal+trajectory")
        ]
        assert runs[0] == runs[1] == runs[2]
