"""Who publishes and who subscribes to each key of the rig: the data flow as a table.

Declared here, beside ``common.keys``, so that the manual's topic reference is generated from
the code (docs/gen/topics.py) rather than kept by hand. Names are the rig's accounts
(``services.router.secure.SERVICES``): ``study`` is the study runner and the orchestrator
(``python -m rig``), which run under the study's account; robot_ros registers as
``robot_sim``. The recorder records every key of its rig (a wildcard subscription), so it is
not listed. tests/test_topic_roles.py checks the table against the ACL's puts and against every
``publisher``/``subscribe``/``queryable`` call in services/ and rig/.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.keys import Topic

__all__ = ["Roles", "ROLES", "QUERYABLE", "OTHER_KEYS"]


@dataclass(frozen=True)
class Roles:
    """``publishers``: who puts on the key (for a queryable: who answers it). ``subscribers``:
    who takes it (for a queryable: who asks). ``why``: what the key is for, in a few words."""

    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    why: str


#: The topics that are queryables rather than pub/sub.
QUERYABLE: frozenset[Topic] = frozenset({Topic.SCENE, Topic.SIM_CONTROL, Topic.ARBITER_CONTROL})

_SERVICES_ACKING = ("input", "inference", "arbiter", "viz_bridge")

ROLES: dict[Topic, Roles] = {
    Topic.USER_COMMAND: Roles(("input",), ("inference", "arbiter", "study"), "the operator's command each input tick"),
    Topic.PAD_STATE: Roles(
        ("viz_bridge",), ("input",), "a web page's Gamepad API snapshot, for input --source browser"
    ),
    Topic.ROBOT_STATE: Roles(
        ("robot_sim",),
        ("inference", "arbiter", "input", "viz_bridge", "study"),
        "the arm after each tick; robot_sim is the rig's clock",
    ),
    Topic.ROBOT_COMMAND: Roles(("arbiter",), ("robot_sim",), "the blended twist u* and the gripper"),
    Topic.GRASP_EVENT: Roles(
        ("robot_sim",), ("inference", "arbiter", "viz_bridge", "study"), "a grasp's success or failure, a release"
    ),
    Topic.BELIEF: Roles(("inference",), ("arbiter", "viz_bridge", "study"), "the HMM's goal and grasp probabilities"),
    Topic.ASSIST_PLAN: Roles(
        ("arbiter",), ("viz_bridge",), "what the assistant intends: target, keypoints, u_r, u_h, u*"
    ),
    Topic.HOLOGRAMS: Roles(
        ("viz_bridge",), ("input",), "the intent holograms, for the headset and the simulated operator"
    ),
    Topic.ANCHOR: Roles(("viz_bridge",), (), "the headset's registration: base_link in its anchor frame"),
    Topic.TRIAL_EVENT: Roles(("study",), _SERVICES_ACKING, "round and trial starts and ends"),
    Topic.TRIAL_ACK: Roles(_SERVICES_ACKING, ("study",), '"I was instructed for this trial"'),
    Topic.PARTICIPANT: Roles(("study",), (), "the participant's condition, rounds and seeds"),
    Topic.SURVEY: Roles(("study",), (), "one survey answer"),
    Topic.SURVEY_REQUEST: Roles(("study",), ("viz_bridge",), "a round's surveys for the web page (--survey web)"),
    Topic.SURVEY_ANSWER: Roles(("viz_bridge",), ("study", "viz_bridge"), "the web page's answers to a request"),
    Topic.EXPERIMENTER: Roles(("viz_bridge",), ("study",), "a press on the experimenter's console"),
    Topic.SESSION: Roles(("study",), ("viz_bridge",), "a person's session status, for the console and pages"),
    Topic.SCENE: Roles(
        ("robot_sim",), ("inference", "arbiter", "input", "viz_bridge", "study"), "the scene, for late joiners"
    ),
    Topic.SIM_CONTROL: Roles(("robot_sim",), ("study",), "reset, hold, release, get (robot_ros: stop)"),
    Topic.ARBITER_CONTROL: Roles(("arbiter",), ("study",), "set_alpha, get, reset"),
    Topic.BENCH_PING: Roles(("bench",), ("bench",), "bench/latency.py's raw zenoh ping-pong only"),
    Topic.BENCH_PONG: Roles(("bench",), ("bench",), "bench/latency.py's raw zenoh ping-pong only"),
}

#: Keys that are not a ``Topic`` (path below ``sc/<rig>/`` -> (message type name, roles, kind)).
OTHER_KEYS: dict[str, tuple[str, Roles, str]] = {
    "study/context": (
        "StudyContext",
        Roles(
            ("study",), ("a restarted service",), "the trial in force, for a service that restarts (common/context.py)"
        ),
        "queryable",
    ),
    "study/rig_fault": (
        "RigFault",
        Roles(("study",), ("viz_bridge",), "a trial a dead service interrupted (common/context.py)"),
        "pub/sub",
    ),
    "stats/<service>": (
        "ServiceStats",
        Roles(("every service",), ("rig health",), "the service's counters, about once a second (common/stats.py)"),
        "pub/sub",
    ),
    "alive/<service>": (
        "-",
        Roles(("every service",), ("every service",), "liveliness token: the service is there and wired"),
        "liveliness",
    ),
    "alive/<service>/<zid>": (
        "-",
        Roles(
            ("every service",),
            ("every service",),
            "the service's session, to tell it from a stranger (common/senders.py)",
        ),
        "liveliness",
    ),
}
