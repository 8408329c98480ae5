"""The experimenter's controls on a real-time rig (separate processes, the simulated operator at
the controls): the session waits for the console before the practice and each round, pause holds
the arm and stops the attempt's clock, redo runs the trial again as a rig fault with the reason,
skip ends the object as the experimenter's skip (not as four failures), end session stops it
resumably. The console is a stand-in here: a zenoh session registered as the viz bridge."""

from __future__ import annotations

import json
import threading

import pytest

from common import codec
from common.context import RigFault, fault_key
from common.keys import Topic
from common.measures import MAX_FAILURES
from common.messages import ExperimenterAction, GraspEvent, RobotState, SessionStatus, TrialEvent
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from services.study.experimenter import Experimenter
from services.study.orchestrator import Orchestrator
from services.study.protocol import ParticipantPlan, Round, plan_participant
from services.study.session import StudySession
from services.study.status import StatusBoard
from tests.stand_in_console import StandInConsole
from tests.conftest import wait_for


@pytest.mark.timeout(300)
def test_the_console_paces_pauses_redoes_skips_and_ends_a_session(rig, tmp_path):
    base = plan_participant(0, 0, objects=("A", "B"))
    # Round 0 (teleoperation) of two objects, then a second round the test never starts.
    plan = ParticipantPlan(
        base.participant,
        base.index,
        base.condition,
        base.seed,
        base.study_seed,
        (Round(0, 0.0, ("A", "B")), Round(1, 0.99, ("A", "B"))),
    )
    (tmp_path / "logs").mkdir()
    with RigProcesses(rig=rig, log_dir=tmp_path / "logs") as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with (
            Node("study", opts) as node,
            Node("viz_bridge", opts) as console,
            Node("observer", opts) as observer,
            Node("stranger", opts) as stranger,
        ):
            desk = StandInConsole(console)
            statuses: list[SessionStatus] = []
            events: list[TrialEvent] = []
            states: list[RobotState] = []
            grasps: list[GraspEvent] = []
            faults: list[RigFault] = []
            observer.subscribe(Topic.SESSION, statuses.append)
            observer.subscribe(Topic.TRIAL_EVENT, events.append)
            observer.subscribe(Topic.ROBOT_STATE, states.append)
            observer.subscribe(Topic.GRASP_EVENT, grasps.append)
            observer.session.declare_subscriber(
                fault_key(rig), lambda s: faults.append(codec.decode(s.payload.to_bytes(), RigFault))
            )
            observer.announce()

            stop = threading.Event()
            orch = Orchestrator(node, load_scene(), plan.condition, max_attempt_s=60.0)
            orch.wait_ready(60.0)
            experimenter = Experimenter(node, orch, stop)
            board = StatusBoard(
                node,
                SessionStatus(
                    participant=plan.participant,
                    condition=plan.condition,  # type: ignore[arg-type]
                    phase="starting",
                    trials_total=4,
                    pad="dualshock4",
                ),
            )
            session = StudySession(
                node, orch, plan, tmp_path / "progress", experimenter=experimenter, board=board, practice_s=30.0
            )
            result: list[bool] = []
            runner = threading.Thread(target=lambda: result.append(session.run(stop)), daemon=True)
            runner.start()
            try:
                last = lambda: statuses[-1] if statuses else None  # noqa: E731
                assert wait_for(lambda: last() and last().waiting_for == "start_practice", timeout=20.0)
                assert last().phase == "tutorial"
                desk.press("start_round")  # not what the session waits for: ignored
                desk.press("start_practice")
                assert wait_for(lambda: last().phase == "practice", timeout=10.0)
                desk.press("end_practice")  # ends the 30 s practice early
                assert wait_for(lambda: last().waiting_for == "start_round", timeout=10.0)
                kinds = [e.kind for e in events]
                assert "practice_start" in kinds and "practice_end" in kinds and "trial_start" not in kinds
                assert experimenter.ignored == 1

                desk.press("start_round")
                assert wait_for(lambda: any(e.kind == "trial_start" for e in events), timeout=10.0)
                first = next(e for e in events if e.kind == "trial_start")
                assert wait_for(lambda: sum(s.trial_id == first.trial_id for s in states) > 25, timeout=20.0)
                desk.press("pause")
                assert wait_for(lambda: last().phase == "paused", timeout=10.0)
                pause = next(e for e in events if e.kind == "pause")
                held_from = len(states)
                assert wait_for(lambda: states[-1].stamp_ns - pause.stamp_ns > 1.2e9, timeout=10.0)
                held = [s for s in states[held_from:] if s.stamp_ns > pause.stamp_ns]
                assert held and all(s.gripper_pose == held[0].gripper_pose and s.q == held[0].q for s in held)
                desk.press("resume")
                assert wait_for(lambda: any(e.kind == "resume" for e in events), timeout=10.0)
                resume = next(e for e in events if e.kind == "resume")
                assert resume.stamp_ns - pause.stamp_ns > 1e9
                assert wait_for(lambda: last().phase == "trial", timeout=10.0)
                assert wait_for(
                    lambda: any(
                        s.trial_id == first.trial_id
                        and s.stamp_ns > resume.stamp_ns
                        and s.gripper_pose != held[0].gripper_pose
                        for s in states
                    ),
                    timeout=20.0,
                )

                # The first object is grasped (the simulated operator); its time excludes the pause.
                assert wait_for(lambda: len(session.progress.trials) == 1, timeout=120.0)

                # The second object: redo once it is under way, then skip its run again.
                assert wait_for(
                    lambda: [e for e in events if e.kind == "trial_start"][-1].object != first.object, timeout=20.0
                )
                second = [e for e in events if e.kind == "trial_start"][-1]
                assert wait_for(lambda: sum(s.trial_id == second.trial_id for s in states) > 25, timeout=20.0)
                desk.press("redo_trial", "the headset slipped")
                assert wait_for(lambda: faults, timeout=20.0)
                assert faults[0].service == "experimenter" and "the headset slipped" in faults[0].reason
                assert faults[0].trial_ids == [second.trial_id]
                assert wait_for(
                    lambda: [e for e in events if e.kind == "trial_start"][-1].trial_id > second.trial_id, timeout=20.0
                )
                again = [e for e in events if e.kind == "trial_start"][-1]
                assert (again.object, again.attempt) == (second.object, 0)  # from its start
                assert wait_for(lambda: sum(s.trial_id == again.trial_id for s in states) > 10, timeout=20.0)
                desk.press("skip_object", "participant asked")
                assert wait_for(lambda: len(session.progress.trials) == 2, timeout=20.0)
                assert wait_for(lambda: last().waiting_for == "start_round", timeout=20.0)  # survey by the model
                stranger.publisher(Topic.EXPERIMENTER).put(ExperimenterAction(action="start_round", action_id="x1"))
                desk.press("end_session")
                runner.join(timeout=20.0)
                assert result == [False]  # stopped, resumable
                assert not any(
                    e.kind == "round_start" and e.round == 1 for e in events
                )  # the stranger's press did nothing
            finally:
                stop.set()
                runner.join(timeout=20.0)
                experimenter.close()
                board.close()

    rows = {
        (r["round"], r["object"]): r["measures"]
        for r in (
            json.loads(x)
            for x in (tmp_path / "progress" / f"{plan.participant}.progress.jsonl").read_text().splitlines()
        )
        if r["kind"] == "trial"
    }
    done, skipped = rows[(0, first.object)], rows[(0, second.object)]
    assert done["success"] and not skipped["success"] and skipped["failures"] < MAX_FAILURES
    assert (
        faults[1].service == "experimenter" and faults[1].reason == "skip object by the experimenter: participant asked"
    )
    assert [e.kind for e in events if e.kind in ("skip", "trial_end")] == ["trial_end", "skip"]
    # The first object's time: its attempts' spans (first state to grasp event) less the pause.
    ids = [e.trial_id for e in events if e.kind == "trial_start" and e.object == first.object]
    spans = 0
    for tid in ids:
        begin = min(s.stamp_ns for s in states if s.trial_id == tid)
        end = min(g.stamp_ns for g in grasps if g.trial_id == tid and g.outcome in ("success", "failure"))
        spans += end - begin
    assert done["time_to_grasp_s"] == round((spans - (resume.stamp_ns - pause.stamp_ns)) * 1e-9, 3)
