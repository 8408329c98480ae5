"""One valid instance of every wire message, for round-trip tests."""

from __future__ import annotations

from common import messages as m
from common.keys import Topic
from common.scene import load_scene

POSE = m.Pose((0.5, -0.1, 0.9), (0.0, 0.7071067811865476, 0.0, 0.7071067811865476))


def samples() -> dict[Topic, m.Message]:
    """A representative message for every topic (queryable topics included)."""
    return {
        Topic.USER_COMMAND: m.UserCommand(
            twist=(0.1, 0.0, -0.05, 0.0, 0.0, 0.2),
            mode="angular",
            gripper="close",
            active=True,
            source="test",
            mode_switches=3,
            state_seq=7,
        ),
        Topic.PAD_STATE: m.PadState(
            axes=[0.0, -1.0, 0.25, 0.0],
            buttons=[1.0] + [0.0] * 5 + [0.5, 0.0] + [0.0] * 9,
            timestamp_ms=1234.5,
            page="participant",
        ),
        Topic.ROBOT_STATE: m.RobotState(
            tick=12,
            q=[0.1] * 7,
            dq=[0.0] * 7,
            gripper_pose=POSE,
            gripper_aperture=0.1,
            held_object="B",
            object_poses={"B": POSE},
            link_poses=[m.LinkPose("wrist_roll_link", POSE)],
            applied_twist=(0.01, 0.0, 0.0, 0.0, 0.0, 0.0),
            command_seq=4,
            trial_id=2,
        ),
        Topic.ROBOT_COMMAND: m.RobotCommand(
            twist=(0.0, 0.05, 0.0, 0.0, 0.0, 0.0), gripper="open", state_seq=11, user_seq=9, alpha=0.5
        ),
        Topic.GRASP_EVENT: m.GraspEvent(
            outcome="success", object="A", grasp="top", position_error=0.004, angle_error=0.02, trial_id=1
        ),
        Topic.BELIEF: m.Belief(
            grasp_ids=["A/front", "A/top", "B/front"],
            grasp_probabilities=[0.5, 0.25, 0.25],
            goal_ids=["A", "B"],
            goal_probabilities=[0.75, 0.25],
            most_likely_goal="A",
            inferred_goal="A",
            entropy=1.04,
            observed_action=4,
            latency_us=12.5,
            user_seq=3,
        ),
        Topic.ASSIST_PLAN: m.AssistPlan(
            target_goal="A",
            grasp_ids=["A/front", "A/top"],
            grasp_distribution=[0.6, 0.4],
            most_likely_grasp="A/front",
            remaining_keypoints=[POSE, POSE],
            u_r=(0.1, 0.0, 0.0, 0.0, 0.0, 0.0),
            u_h=(0.0,) * 6,
            u_star=(0.05, 0.0, 0.0, 0.0, 0.0, 0.0),
            alpha=0.5,
        ),
        Topic.HOLOGRAMS: m.HologramScene(
            condition="goal+trajectory",
            items=[
                m.Hologram(ns="goal", id=0, kind="sphere", pose=POSE, scale=(0.3, 0.3, 0.3), rgba=(0.2, 0.9, 1.0, 0.4)),
                m.Hologram(ns="instruction", id=0, kind="text", text="B"),
            ],
        ),
        Topic.ANCHOR: m.AnchorTransform(pose=POSE),
        Topic.TRIAL_EVENT: m.TrialEvent(
            kind="trial_start", trial_id=5, round=2, object="C", alpha=0.99, condition="goal"
        ),
        Topic.TRIAL_ACK: m.TrialAck(service="input", trial_id=5),
        Topic.PARTICIPANT: m.ParticipantInfo(
            participant="P07", condition="goal", alphas=[0.0, 0.5, 0.99, 0.25], seed=7
        ),
        Topic.SURVEY: m.SurveyResponse(
            participant="P07", condition="goal", alpha=0.5, round=2, item="sus3", response=4
        ),
        Topic.SURVEY_REQUEST: m.SurveyRequest(
            request_id="P07-r2-0a1b2c3d",
            participant="P07",
            condition="goal",
            alpha=0.5,
            round=2,
            items=[
                m.SurveyItem(id="sus1", text="I think that I would like to use this system frequently."),
                m.SurveyItem(id="pred1", text="I understood why the robot moved the way it did."),
            ],
            scale=("strongly disagree", "disagree", "neutral", "agree", "strongly agree"),
        ),
        Topic.SURVEY_ANSWER: m.SurveyAnswers(
            request_id="P07-r2-0a1b2c3d", participant="P07", round=2, answers={"sus1": 4, "pred1": 5}
        ),
        Topic.EXPERIMENTER: m.ExperimenterAction(action="redo_trial", action_id="a1b2", reason="headset slipped"),
        Topic.SESSION: m.SessionStatus(
            participant="P01",
            condition="goal",
            phase="trial",
            round=1,
            alpha=0.25,
            object="C",
            attempt=1,
            elapsed_s=3.5,
            trials_done=5,
            trials_total=16,
            pad="dualshock4",
            last_action="a1b2",
        ),
        Topic.SCENE: load_scene(),
        Topic.SIM_CONTROL: m.ControlRequest(command="reset", trial_id=3),
        Topic.ARBITER_CONTROL: m.ControlRequest(command="set_alpha", alpha=0.25),
        Topic.BENCH_PING: m.UserCommand(source="bench"),
        Topic.BENCH_PONG: m.UserCommand(source="bench", active=True),
    }
