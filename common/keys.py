"""Key expressions of the rig. Nothing else in the code spells a key by hand.

Every key lives under ``sc/<rig>/`` so that several rigs can share one router; each topic
has exactly one message type (``TOPIC_TYPES``), which is how typed decoders are chosen.

``BLOCKING``: the topics published with zenoh's ``CongestionControl.BLOCK`` (``Node.publisher``'s
default for them): low-rate control and event messages where one lost sample corrupts a study
(a trial that never starts or ends, a grasp that never happened, a survey answer missing, a web
survey's request or answers lost). On a congested link their publisher waits instead of
dropping the sample. Every other topic (states, commands, beliefs, plans, holograms: streams
where the next sample supersedes this one) drops on congestion, because a stale sample
delivered late is worse than a lost one.
"""

from __future__ import annotations

import re
from enum import Enum

from common import messages as m

__all__ = [
    "Topic",
    "TOPIC_TYPES",
    "BLOCKING",
    "key",
    "rig_wildcard",
    "alive_key",
    "alive_prefix",
    "service_of",
    "check_rig",
    "stats_key",
    "stats_prefix",
    "stats_service",
    "STATS_TYPE",
    "sender_key",
    "sender_prefix",
    "sender_of",
]

ROOT = "sc"
_RIG_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


class Topic(str, Enum):
    """The rig's topics (pub/sub) and queryables, as paths below ``sc/<rig>/``."""

    USER_COMMAND = "input/user_command"
    PAD_STATE = "input/pad_state"
    ROBOT_STATE = "robot/state"
    ROBOT_COMMAND = "robot/command"
    GRASP_EVENT = "robot/grasp_event"
    BELIEF = "inference/belief"
    ASSIST_PLAN = "arbiter/assist_plan"
    HOLOGRAMS = "viz/holograms"
    ANCHOR = "viz/anchor"
    TRIAL_EVENT = "study/trial_event"
    TRIAL_ACK = "study/trial_ack"
    PARTICIPANT = "study/participant"
    SURVEY = "study/survey"
    SURVEY_REQUEST = "study/survey_request"
    SURVEY_ANSWER = "study/survey_answer"
    EXPERIMENTER = "study/experimenter"
    SESSION = "study/session"
    # Queryables: a late joiner fetches the scene; control requests go to one service each.
    SCENE = "scene"
    SIM_CONTROL = "robot/control"
    ARBITER_CONTROL = "arbiter/control"
    # The raw zenoh ping-pong that bench/latency.py measures beside the rig's own latency.
    BENCH_PING = "bench/ping"
    BENCH_PONG = "bench/pong"


TOPIC_TYPES: dict[Topic, type[m.Message]] = {
    Topic.USER_COMMAND: m.UserCommand,
    Topic.PAD_STATE: m.PadState,
    Topic.ROBOT_STATE: m.RobotState,
    Topic.ROBOT_COMMAND: m.RobotCommand,
    Topic.GRASP_EVENT: m.GraspEvent,
    Topic.BELIEF: m.Belief,
    Topic.ASSIST_PLAN: m.AssistPlan,
    Topic.HOLOGRAMS: m.HologramScene,
    Topic.ANCHOR: m.AnchorTransform,
    Topic.TRIAL_EVENT: m.TrialEvent,
    Topic.TRIAL_ACK: m.TrialAck,
    Topic.PARTICIPANT: m.ParticipantInfo,
    Topic.SURVEY: m.SurveyResponse,
    Topic.SURVEY_REQUEST: m.SurveyRequest,
    Topic.SURVEY_ANSWER: m.SurveyAnswers,
    Topic.EXPERIMENTER: m.ExperimenterAction,
    Topic.SESSION: m.SessionStatus,
    Topic.SCENE: m.Scene,
    Topic.SIM_CONTROL: m.ControlRequest,
    Topic.ARBITER_CONTROL: m.ControlRequest,
    Topic.BENCH_PING: m.UserCommand,
    Topic.BENCH_PONG: m.UserCommand,
}


#: Topics whose publishers block rather than drop on congestion (see the module docstring).
BLOCKING: frozenset[Topic] = frozenset(
    {
        Topic.TRIAL_EVENT,
        Topic.TRIAL_ACK,
        Topic.GRASP_EVENT,
        Topic.PARTICIPANT,
        Topic.SURVEY,
        Topic.SURVEY_REQUEST,
        Topic.SURVEY_ANSWER,
        Topic.EXPERIMENTER,
    }
)


def check_rig(rig: str) -> str:
    """Return ``rig`` if it is a valid single key chunk, else raise ValueError naming it."""
    if not _RIG_RE.match(rig):
        raise ValueError(f"rig: {rig!r} must be letters, digits, '_' or '-' (one key chunk)")
    return rig


def key(rig: str, topic: Topic) -> str:
    """The key expression of ``topic`` on ``rig``: ``sc/<rig>/<topic>``."""
    return f"{ROOT}/{check_rig(rig)}/{topic.value}"


def rig_wildcard(rig: str) -> str:
    """Key expression matching every key of ``rig`` (topics, queryables, liveliness): ``sc/<rig>/**``."""
    return f"{ROOT}/{check_rig(rig)}/**"


def alive_key(rig: str, service: str) -> str:
    """The liveliness token of ``service`` on ``rig``: ``sc/<rig>/alive/<service>``."""
    return f"{ROOT}/{check_rig(rig)}/alive/{check_rig(service)}"


def alive_prefix(rig: str) -> str:
    """Key expression matching every liveliness token of ``rig``."""
    return f"{ROOT}/{check_rig(rig)}/alive/*"


#: The message on every stats key (one key per service, so not a ``Topic``).
STATS_TYPE: type[m.Message] = m.ServiceStats


def stats_key(rig: str, service: str) -> str:
    """Where ``service`` publishes its counters, about once a second: ``sc/<rig>/stats/<service>``."""
    return f"{ROOT}/{check_rig(rig)}/stats/{check_rig(service)}"


def stats_prefix(rig: str) -> str:
    """Key expression matching every service's stats key on ``rig``."""
    return f"{ROOT}/{check_rig(rig)}/stats/*"


def stats_service(rig: str, key_expr: str) -> str | None:
    """The service whose stats key ``key_expr`` is, or None when it is not a stats key of ``rig``."""
    prefix = f"{ROOT}/{rig}/stats/"
    if key_expr.startswith(prefix):
        service = key_expr[len(prefix) :]
        if _RIG_RE.match(service):
            return service
    return None


def service_of(alive: str) -> str:
    """The service name of a liveliness key (its last chunk)."""
    return alive.rsplit("/", 1)[-1]


def sender_key(rig: str, service: str, zid: str) -> str:
    """The registration token of ``service``'s zenoh session ``zid`` on ``rig``:
    ``sc/<rig>/alive/<service>/<zid>`` (beside its alive token; ``alive_prefix`` does not match it)."""
    return f"{alive_key(rig, service)}/{check_rig(zid)}"


def sender_prefix(rig: str, service: str = "*") -> str:
    """Key expression matching every registration token of ``rig`` (of ``service`` only, if given)."""
    return f"{ROOT}/{check_rig(rig)}/alive/{service if service == '*' else check_rig(service)}/*"


def sender_of(key: str) -> tuple[str, str]:
    """(service, zid) of a registration token's key."""
    service, zid = key.rsplit("/", 2)[-2:]
    return service, zid
