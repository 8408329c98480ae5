"""``rig fit`` on a real-time recording (rig/fit_realtime.py, ``RealtimeReplay``): a participant of
known parameters (a Pilot: the simulated operator through a pad, tests/realtime_recording.py) runs
three assisted goal+trajectory trials on the real-time rig, its pad read by the browser source
through the viz bridge's WebSocket, recorded by the real recorder; then fitted from the recording.

What a real-time recording identifies (docs/fit.md): the action choice and the hand-over; not the
timing, which stays at its defaults (the Pilot's are the defaults). Tolerances as for lockstep
recordings (tests/test_fit_recovery.py): within 3 SE on the log scale and a factor 2, for beta and
the hand-over rate; the switch cost and the trajectory gain are fitted but not checked (the switch
cost is near the identification limit from three trials: docs/fit.md's real-time table).
Cost: 25-28 s wall (real time: three trials of 5-11 s and the rig's start) and 15-17 s of CPU.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from rig.fit import main_fit
from rig.fit_recording import read_participants
from services.input.operator_config import OperatorConfig
from tests.realtime_recording import record_realtime

pytestmark = pytest.mark.timeout(300)

#: The participant: beta, the switch cost and the hand-over rate away from the fit's starting point.
TRUTH = replace(OperatorConfig(), beta=4.0, switch_cost=0.2, evidence_rate=1.5)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit_realtime")
    recordings = record_realtime(out, TRUTH, ["A", "B", "C"], alpha=0.5, condition="goal+trajectory")
    return recordings, main_fit([str(recordings)], str(out / "population.toml"))[0]


def test_a_real_time_recording_takes_the_real_time_path(recorded):
    recordings, fit = recorded
    (participant,) = read_participants([recordings])
    assert len(participant.attempts) >= 3 and all(a.realtime for a in participant.attempts)  # a retry is one more
    # The timing is not identified from it: reported so, at the defaults, out of the population.
    assert {"decision_period_s", "reaction_delay_s"} <= set(fit.not_identified)
    assert fit.estimates["decision_period_s"] == OperatorConfig().decision_period_s
    assert fit.se["reaction_delay_s"] == -1.0


def test_the_fit_recovers_the_choice_and_hand_over_parameters(recorded):
    _, fit = recorded
    assert fit.condition == "goal+trajectory"
    for name in ("beta", "evidence_rate"):
        assert name not in fit.not_identified, (name, fit.estimates, fit.se)
        true, est, se = getattr(TRUTH, name), fit.estimates[name], fit.se[name]
        assert se > 0, name
        assert abs(math.log(est / true)) <= 3 * se / est, (name, true, est, se)
        assert 0.5 <= est / true <= 2.0, (name, true, est, se)
    # Fitted, but three real-time trials leave them near the identification limit (log-scale SE
    # about 1; docs/fit.md's table): reported with their SE, not checked against the truth.
    assert {"switch_cost", "trajectory_gain"} <= set(fit.estimates) <= set(fit.se)


def test_a_wrong_condition_label_lowers_the_likelihood(recorded):
    _, fit = recorded
    # The display removed (the null model), it explains far less. ("goal", the ghosts removed, can
    # come close: goal_gain, refitted, stands in for them.)
    assert fit.labels["goal+trajectory"] > fit.labels["none"] + 5.0, fit.labels
