"""The rig's wire protocol: every message that crosses zenoh, as msgspec Structs.

Conventions (see the manual, docs/system.md, "Topics and messages"):

- Frames: everything is in the robot's ``base_link`` (x forward, y left, z up), metres,
  radians; quaternions are (x, y, z, w). The tool frame is ``gripper_link``.
- Twists are (vx, vy, vz, wx, wy, wz): the velocity of ``gripper_link``'s origin and the
  angular velocity of the gripper, both expressed in ``base_link`` (m/s, rad/s).
- Every message carries ``schema`` (this module's ``SCHEMA_VERSION``), ``seq`` (per
  publisher, starting at 1) and ``stamp_ns`` (message time in nanoseconds: robot_sim is the
  rig's clock, so nodes copy the stamp of the state they answer).
- Structs are frozen and tagged: the MessagePack payload names its type, so a payload sent
  to the wrong key fails to decode instead of being misread.
- Every float that must be finite is a ``Finite`` (a bounded float), so NaN and +/-inf are
  rejected by the decoder with an error naming the field; nothing past the decoder ever
  sees a non-finite number.
- On the wire every field is required, the tag too, and ``schema`` must equal
  ``SCHEMA_VERSION`` (``common.codec`` decodes with strict mirrors of these Structs); the
  defaults below are for Python constructors only.
- Every list, dict and string is bounded (``msgspec.Meta(max_length=...)``), so a hostile
  payload cannot make a consumer allocate or loop without bound. The bounds are generous
  multiples of what the rig needs (the default scene: 4 objects, 2-3 grasps of 2-3 keypoints
  each, 7 joints, about 12 drawn links):

  ======================  =====  ==========================================================
  bound                   value  what it bounds
  ======================  =====  ==========================================================
  ``MAX_ID``                 64  ids and names: objects, grasps (``A/front``), links, services,
                                 sources, participants, frames, commands, counters
  ``MAX_NAME``              128  human-readable names (scene, objects)
  ``MAX_TEXT``             1000  free text (survey statements, hologram text, fallback reasons;
                                 a control reply's detail: 16 times that)
  ``MAX_JOINTS``             32  ``q``, ``dq`` (Fetch's arm: 7)
  ``MAX_LINKS``              64  ``link_poses``
  ``MAX_OBJECTS``            64  scene objects, ``object_poses``, goal lists
  ``MAX_GRASPS``             16  grasps per object (a plan's grasp distribution)
  ``MAX_GRASP_STATES``     1024  the HMM's states (``MAX_OBJECTS * MAX_GRASPS``)
  ``MAX_KEYPOINTS``           8  keypoints per grasp (the paper's: 2-3)
  ``MAX_HOLOGRAMS``         256  items of one HologramScene
  ``MAX_ROUNDS``             16  a participant's rounds (the paper's: 4)
  ``MAX_ENTRIES``           256  topics, counters and reasons of a ServiceStats
  ======================  =====  ==========================================================

  ``common.codec.MAX_PAYLOAD`` (1 MiB) bounds the whole payload before it is decoded; the
  largest message the bounds allow, a full Scene, is about 0.7 MB.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

__all__ = [
    "SCHEMA_VERSION",
    "Finite",
    "Vec3",
    "Quat",
    "Twist",
    "RGBA",
    "Pose",
    "Message",
    "UserCommand",
    "PadState",
    "RobotState",
    "LinkPose",
    "RobotCommand",
    "GraspEvent",
    "Belief",
    "AssistPlan",
    "Hologram",
    "HologramScene",
    "AnchorTransform",
    "TrialEvent",
    "TrialAck",
    "ParticipantInfo",
    "SurveyResponse",
    "SurveyItem",
    "SurveyRequest",
    "SurveyAnswers",
    "ExperimenterAction",
    "SessionStatus",
    "Keypoint",
    "Grasp",
    "SceneObject",
    "Table",
    "Scene",
    "ControlRequest",
    "ControlReply",
    "TopicStats",
    "ServiceStats",
    "MESSAGE_TYPES",
]

SCHEMA_VERSION = 1

MAX_ID = 64
MAX_NAME = 128
MAX_TEXT = 1000
MAX_JOINTS = 32
MAX_LINKS = 64
MAX_OBJECTS = 64
MAX_GRASPS = 16
MAX_GRASP_STATES = MAX_OBJECTS * MAX_GRASPS
MAX_KEYPOINTS = 8
MAX_HOLOGRAMS = 256
MAX_ROUNDS = 16
MAX_ENTRIES = 256

#: A finite float. NaN fails both bounds, so it is rejected like +/-inf. 1e12 is far beyond any
#: physical quantity of the rig, and leaves room for nanosecond-scale values.
Finite = Annotated[float, msgspec.Meta(ge=-1e12, le=1e12)]
#: A probability in [0, 1].
Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=1e12)]
#: A count, sequence number, tick, id or nanosecond stamp: never negative, and within int64 so
#: numpy and zenoh's own integers hold it.
Count = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
#: An id or a short name, a human-readable name, free text (see the bounds above).
Id = Annotated[str, msgspec.Meta(max_length=MAX_ID)]
Name = Annotated[str, msgspec.Meta(max_length=MAX_NAME)]
Text = Annotated[str, msgspec.Meta(max_length=MAX_TEXT)]

Vec3 = tuple[Finite, Finite, Finite]
Quat = tuple[Finite, Finite, Finite, Finite]
Twist = tuple[Finite, Finite, Finite, Finite, Finite, Finite]
RGBA = tuple[Probability, Probability, Probability, Probability]

Mode = Literal["position", "angular"]
GripperRequest = Literal["open", "close", "none"]
Condition = Literal["none", "goal", "goal+trajectory"]

ZERO_TWIST: Twist = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Pose(msgspec.Struct, frozen=True, array_like=True):
    """A pose in ``base_link``: ``position`` in metres, ``orientation`` a unit quaternion
    (x, y, z, w). Encoded as a two-element array to keep states small."""

    position: Vec3
    orientation: Quat = (0.0, 0.0, 0.0, 1.0)


class Message(msgspec.Struct, frozen=True, tag=True, kw_only=True):
    """Header common to every message: schema version, per-publisher sequence number and
    message time. ``seq`` and ``stamp_ns`` are filled by the publisher when left at 0.

    ``schema``: the wire protocol's version, ``SCHEMA_VERSION`` (a payload with another is
    rejected). ``seq``: per publisher, from 1. ``stamp_ns``: message time (ns); robot_sim is
    the rig's clock, so a node copies the stamp of the state it answers."""

    schema: int = SCHEMA_VERSION
    seq: Count = 0
    stamp_ns: Count = 0


# --- operator -------------------------------------------------------------------------------


class UserCommand(Message, frozen=True):
    """What the operator asks for this input tick (published by ``input`` at a fixed rate).

    ``twist``: requested gripper twist in ``base_link`` (m/s, rad/s), already scaled to the
    configured speed limits. ``mode``: the modal controller's current mode. ``gripper``: an
    edge-triggered request (``none`` on ticks without a press). ``active``: the operator is
    giving input this tick (any stick/button away from rest); inactive ticks carry a zero twist.
    ``source``: which backend produced it (gamepad, keyboard, simulated, replay).
    ``mode_switches``: running count of mode toggles since the source started.
    ``state_seq``: seq of the RobotState this command answers (the simulated operator sets
    it, which is what lockstep runs wait on; 0 for live sources).
    """

    twist: Twist = ZERO_TWIST
    mode: Mode = "position"
    gripper: GripperRequest = "none"
    active: bool = False
    source: Id = ""
    mode_switches: Count = 0
    state_seq: Count = 0


class PadState(Message, frozen=True):
    """One snapshot of the participant's pad as a web page reads it with the Gamepad API's
    "standard" mapping (published by ``viz_bridge`` for the page; ``input --source browser``
    turns the snapshots into UserCommands, services/input/browser.py). ``axes``: left x, left y,
    right x, right y, -1..1 (up and left negative); ``buttons``: the 17 standard buttons' values,
    0..1 (6 and 7 the analog triggers). ``timestamp_ms``: the Gamepad's own timestamp (the
    page's clock). ``page``: which page sent it (``participant`` or ``headset``)."""

    axes: Annotated[list[Annotated[float, msgspec.Meta(ge=-1.0, le=1.0)]], msgspec.Meta(min_length=4, max_length=4)]
    buttons: Annotated[list[Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]], msgspec.Meta(min_length=17, max_length=17)]
    timestamp_ms: Annotated[float, msgspec.Meta(ge=0.0, le=1e15)] = 0.0
    page: Id = ""


# --- robot ----------------------------------------------------------------------------------


class LinkPose(msgspec.Struct, frozen=True, array_like=True):
    """World (``base_link``) pose of one named link of the arm, for drawing it."""

    name: Id  # the link's name (e.g. ``shoulder_pan_link``)
    pose: Pose  # its pose in ``base_link``


class RobotState(Message, frozen=True):
    """The arm after one simulator tick (published by ``robot_sim`` every tick).

    ``tick``: simulator tick count since start (message time is ``stamp_ns``).
    ``q``: the 7 arm joint angles, shoulder_pan ... wrist_roll (rad). ``dq``: their
    velocities (rad/s). ``gripper_pose``: ``gripper_link`` in ``base_link``.
    ``gripper_aperture``: distance between the fingers (m). ``held_object``: id of the
    attached object, if any. ``object_poses``: current pose of every scene object by id.
    ``link_poses``: world poses of the arm's links. ``applied_twist``: the gripper twist the
    simulator actually produced after limits (m/s, rad/s). ``command_seq``: seq of the
    RobotCommand applied this tick (0 when none or stale). ``trial_id``: the trial the
    simulator was last reset into.
    """

    tick: Count = 0
    q: Annotated[list[Finite], msgspec.Meta(max_length=MAX_JOINTS)] = []
    dq: Annotated[list[Finite], msgspec.Meta(max_length=MAX_JOINTS)] = []
    gripper_pose: Pose = Pose((0.0, 0.0, 0.0))
    gripper_aperture: NonNegative = 0.0
    held_object: Id | None = None
    object_poses: Annotated[dict[Id, Pose], msgspec.Meta(max_length=MAX_OBJECTS)] = {}
    link_poses: Annotated[list[LinkPose], msgspec.Meta(max_length=MAX_LINKS)] = []
    applied_twist: Twist = ZERO_TWIST
    command_seq: Count = 0
    trial_id: Count = 0


class RobotCommand(Message, frozen=True):
    """The blended command u* the arbiter sends to the robot.

    ``twist``: gripper twist in ``base_link`` (m/s, rad/s). ``gripper``: passed through from
    the user. ``state_seq``: seq of the RobotState this command answers (lockstep uses it).
    ``user_seq``: seq of the UserCommand it was computed from (latency tracing). ``alpha``:
    the arbitration factor used.
    """

    twist: Twist = ZERO_TWIST
    gripper: GripperRequest = "none"
    state_seq: Count = 0
    user_seq: Count = 0
    alpha: Probability = 0.0


class GraspEvent(Message, frozen=True, kw_only=True):
    """A gripper close or open and its outcome (published by ``robot_sim``).

    ``outcome``: ``success`` (the object is now attached), ``failure`` (closed away from every
    grasp), ``release`` (opened while holding). ``object``: the object grasped, or the nearest
    one on failure. ``grasp``: the grasp id that matched, if any. ``position_error`` (m) and
    ``angle_error`` (rad): distance from ``gripper_link`` to the nearest grasp keypoint.
    ``trial_id``: the trial robot_sim was last reset into.
    """

    outcome: Literal["success", "failure", "release"]
    object: Id
    grasp: Id | None = None
    position_error: NonNegative = 0.0
    angle_error: NonNegative = 0.0
    trial_id: Count = 0


# --- assistance -----------------------------------------------------------------------------


class Belief(Message, frozen=True, kw_only=True):
    """The HMM's belief after one update (published by ``inference``).

    ``grasp_ids``/``grasp_probabilities``: one entry per hidden state (goal, grasp), ids as
    ``"<object>/<grasp>"``, ordered goal by goal. ``goal_ids``/``goal_probabilities``: Eq. 1.
    ``most_likely_goal``: argmax goal. ``inferred_goal``: the goal above 0.5, if any.
    ``entropy``: of the grasp distribution (nats). ``observed_action``: index into the action
    set U of the matched user action, or None for a transition-only step. ``latency_us``: cost
    of this update. ``user_seq``: the UserCommand it observed; ``state_seq``: that command's
    ``state_seq`` (lockstep runs wait on it). ``trial_id``: the trial in force when it was computed.
    """

    grasp_ids: Annotated[list[Id], msgspec.Meta(max_length=MAX_GRASP_STATES)]
    grasp_probabilities: Annotated[list[Probability], msgspec.Meta(max_length=MAX_GRASP_STATES)]
    goal_ids: Annotated[list[Id], msgspec.Meta(max_length=MAX_OBJECTS)]
    goal_probabilities: Annotated[list[Probability], msgspec.Meta(max_length=MAX_OBJECTS)]
    most_likely_goal: Id
    inferred_goal: Id | None = None
    entropy: NonNegative = 0.0
    observed_action: Count | None = None
    latency_us: NonNegative = 0.0
    user_seq: Count = 0
    state_seq: Count = 0
    trial_id: Count = 0


class AssistPlan(Message, frozen=True):
    """What the assistant intends (published by ``arbiter`` each tick, for the viz bridge).

    ``target_goal``: the goal being assisted toward, or None. ``grasp_ids`` and
    ``grasp_distribution``: p(grasp | target goal). ``remaining_keypoints``: the unreached
    keypoints of the most likely grasp, in order. ``u_r``: the assistive command (None when
    there is no target). ``u_h``: the user's command. ``u_star``: the blended command.
    ``fallback``: assistance disabled (pure teleoperation) because of ``fallback_reason``.
    ``state_seq``: the RobotState this plan answers (its RobotCommand's ``state_seq``).
    ``most_likely_grasp``: the target goal's grasp whose keypoints u_r heads for. ``alpha``: the
    arbitration factor of the blend. ``trial_id``: the trial in force.
    """

    target_goal: Id | None = None
    grasp_ids: Annotated[list[Id], msgspec.Meta(max_length=MAX_GRASPS)] = []
    grasp_distribution: Annotated[list[Probability], msgspec.Meta(max_length=MAX_GRASPS)] = []
    most_likely_grasp: Id | None = None
    remaining_keypoints: Annotated[list[Pose], msgspec.Meta(max_length=MAX_KEYPOINTS)] = []
    u_r: Twist | None = None
    u_h: Twist = ZERO_TWIST
    u_star: Twist = ZERO_TWIST
    alpha: Probability = 0.0
    fallback: bool = False
    fallback_reason: Text | None = None
    trial_id: Count = 0
    state_seq: Count = 0


# --- visualization --------------------------------------------------------------------------


class Hologram(msgspec.Struct, frozen=True, kw_only=True):
    """One drawable item for the headset, after visualization_msgs/Marker.

    ``ns``+``id`` identify it; ``action`` add (create or replace), delete, or deleteall (every
    item of ``ns``). ``kind``: sphere (goal), gripper (a ghost end effector at a keypoint),
    text (the instruction letter). ``frame``: the frame of ``pose``. ``scale``: extent (m)
    along the item's axes. ``rgba``: colour in [0, 1]; avoid dark colours (an optical
    see-through display shows black as transparent). ``lifetime_s``: 0 means until replaced.
    ``text``: what a text item shows (the instruction letter).
    """

    ns: Id
    id: Count
    action: Literal["add", "delete", "deleteall"] = "add"
    kind: Literal["sphere", "gripper", "text"] = "sphere"
    frame: Id = "base_link"
    pose: Pose = Pose((0.0, 0.0, 0.0))
    scale: Vec3 = (0.1, 0.1, 0.1)
    rgba: RGBA = (1.0, 1.0, 1.0, 0.6)
    lifetime_s: NonNegative = 0.0
    text: Text = ""


class HologramScene(Message, frozen=True):
    """Holograms for the current visualization ``condition``: the changes of one input, or a
    keyframe (a deleteall of every namespace, then the whole set). ``state_seq``: in lockstep, the
    changes of the AssistPlan answering that RobotState (published for every plan, empty when
    nothing changed), so the simulated operator knows the headset shows everything up to it; 0
    otherwise. ``items``: the changes (or the keyframe), in order. ``trial_id``: the trial in
    force."""

    condition: Condition = "none"
    items: Annotated[list[Hologram], msgspec.Meta(max_length=MAX_HOLOGRAMS)] = []
    trial_id: Count = 0
    state_seq: Count = 0


class AnchorTransform(Message, frozen=True):
    """``base_link`` expressed in the headset's anchor frame (calibration), its own stream."""

    parent: Id = "headset_anchor"  # the headset's anchor frame
    child: Id = "base_link"  # the robot's frame
    pose: Pose = Pose((0.0, 0.0, 0.0))  # ``child`` in ``parent``


# --- study ----------------------------------------------------------------------------------


class TrialEvent(Message, frozen=True, kw_only=True):
    """Study orchestration: a round or trial starts or ends.

    ``kind``: round_start, trial_start, trial_end, round_end, skip; practice_start and
    practice_end (the practice period before the rounds: teleoperation, no letter, never in the
    tables); pause and resume (the experimenter held the running attempt: its clock stops from
    the pause's ``stamp_ns`` to the resume's, message time). ``trial_id``: increases
    per trial. ``object``: the instructed object letter. ``alpha``: the round's arbitration
    factor (None: leave the arbiter's alpha as it is). ``condition``: the participant's visualization condition.
    ``attempt``: failed
    grasps so far on this object. ``success``: for trial_end. ``seed``: the participant's seed
    (``ParticipantInfo.seed``, or the trial's ``--seed``): a simulated operator draws this
    attempt's randomness from it with the round, object and attempt
    (``services.input.simulated.attempt_seed``), and, with ``--population``, its parameters
    (None: the operator keeps its own stream).
    """

    kind: Literal[
        "round_start",
        "trial_start",
        "trial_end",
        "round_end",
        "skip",
        "practice_start",
        "practice_end",
        "pause",
        "resume",
    ]
    trial_id: Count = 0
    round: Count = 0  # the round's index in the participant's order (from 0)
    object: Id | None = None
    alpha: Probability | None = None
    condition: Condition = "none"
    attempt: Count = 0
    success: bool | None = None
    seed: int | None = None


class TrialAck(Message, frozen=True, kw_only=True):
    """A service confirms that it received the trial_start of ``trial_id`` (and was
    instructed by it). The orchestrator starts an attempt only once every service it needs
    has acknowledged; until then it re-announces the trial, so a trial_start lost to a
    subscriber that was not yet matched can never become a failed grasp. ``service``: the
    acknowledging service's name (its liveliness name). ``trial_stamp_ns``: the stamp of the
    announcement acknowledged (an orchestrator stamps each announcement once and repeats it
    unchanged, so an acknowledgement names exactly one announcement).
    """

    service: Id
    trial_id: Count
    trial_stamp_ns: Count = 0


class ParticipantInfo(Message, frozen=True, kw_only=True):
    """The study's assignment of one participant (published by the study runner when a session
    starts or resumes, so a recording names who it holds). ``alphas``: the round order (alpha 0
    first, the rest counterbalanced); ``seed``: the participant's seed (object orders, the
    simulated operator); ``study_seed``: the study's, from which all assignments follow.
    ``participant``: the participant's id (``P07``). ``condition``: their visualization
    condition. ``simulated``: a simulated participant, not a person."""

    participant: Id
    condition: Condition
    alphas: Annotated[list[Probability], msgspec.Meta(max_length=MAX_ROUNDS)]
    seed: int
    study_seed: int = 0
    simulated: bool = False


class SurveyResponse(Message, frozen=True, kw_only=True):
    """One answer of a post-round survey: ``item`` ``sus1``..``sus10`` (1-5) or ``pred1``,
    ``pred2`` (the paper's two predictability items, 1-5, rounds with alpha > 0 only).
    ``simulated``: given by the simulated participant's survey model, not by a person.
    ``participant``, ``condition``, ``alpha``, ``round``: whose answer, after which round.
    ``response``: 1 (strongly disagree) .. 5 (strongly agree)."""

    participant: Id
    condition: Condition
    alpha: Probability
    round: Count
    item: Id
    response: Annotated[int, msgspec.Meta(ge=1, le=5)]
    simulated: bool = False


#: A survey item's id (``sus1``, ``pred2``, ...): one key chunk of letters, digits and ``_``.
SurveyItemId = Annotated[str, msgspec.Meta(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_]+$")]
#: A survey request's id: unique per request (a re-asked survey gets a new one).
RequestId = Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
#: A 5-point Likert answer: 1 (strongly disagree) .. 5 (strongly agree).
Likert = Annotated[int, msgspec.Meta(ge=1, le=5)]
ScaleLabel = Annotated[str, msgspec.Meta(min_length=1, max_length=100)]


class SurveyItem(msgspec.Struct, frozen=True, kw_only=True):
    """One statement of a survey: its ``id`` (the ``SurveyResponse.item`` it is recorded as) and
    the ``text`` the participant reads."""

    id: SurveyItemId
    text: Annotated[str, msgspec.Meta(min_length=1, max_length=1000)]


class SurveyRequest(Message, frozen=True, kw_only=True):
    """The study runner asks a round's surveys on a screen (``--survey web``; the viz bridge's
    ``/survey`` page shows it). Published with one stamp and repeated unchanged about every
    second until a ``SurveyAnswers`` with the same ``request_id`` arrives, so a bridge that
    starts late still gets it. ``items``: the statements, in the order asked (SUS ``sus1`` ..
    ``sus10``, then ``pred1``, ``pred2`` after an assisted round). ``scale``: the labels of
    answers 1..5. ``request_id``: new for every request, a resumed session's re-asked survey
    included. ``participant``, ``condition``, ``alpha``, ``round``: whose surveys, after which
    round."""

    request_id: RequestId
    participant: Id
    condition: Condition
    alpha: Probability
    round: Annotated[int, msgspec.Meta(ge=0)]
    items: Annotated[list[SurveyItem], msgspec.Meta(min_length=1, max_length=64)]
    scale: tuple[ScaleLabel, ScaleLabel, ScaleLabel, ScaleLabel, ScaleLabel]


class SurveyAnswers(Message, frozen=True, kw_only=True):
    """The answers to the ``SurveyRequest`` named by ``request_id`` (published by the viz bridge
    once its page's submission passed validation: every item answered once, 1..5), item id ->
    answer. The bridge publishes them again when the request is repeated, so a runner that missed
    them still gets them; the runner takes the first and ignores repeats. ``participant``,
    ``round``: the request's. ``answers``: item id -> answer, 1..5."""

    request_id: RequestId
    participant: Id
    round: Annotated[int, msgspec.Meta(ge=0)]
    answers: Annotated[dict[SurveyItemId, Likert], msgspec.Meta(min_length=1, max_length=64)]


ExperimenterActionKind = Literal[
    "start_practice",
    "end_practice",
    "start_round",
    "start_trial",
    "pause",
    "resume",
    "redo_trial",
    "skip_object",
    "reregister_headset",
    "end_session",
]


class ExperimenterAction(Message, frozen=True, kw_only=True):
    """A control pressed on the experimenter's console (``/experimenter`` on the viz bridge,
    which publishes it; the study runner takes them from the viz bridge's session only and
    records what it did with each as a fault or a trial event). ``action``: start_practice,
    end_practice, start_round (the runner waits for it before each round), start_trial (before
    each trial with ``--confirm-trials``), pause, resume, redo_trial (the running trial is a
    rig fault with ``reason`` and runs again), skip_object (the running object is skipped, as
    the experimenter's, not as failures), reregister_headset (the viz bridge puts the headset
    client into registration), end_session. ``action_id``: unique per press, so a repeat is
    not acted on twice. ``reason``: the experimenter's words (redo, skip)."""

    action: ExperimenterActionKind
    action_id: RequestId
    reason: Text = ""


Phase = Literal["starting", "tutorial", "practice", "waiting", "trial", "paused", "survey", "done"]


class SessionStatus(Message, frozen=True, kw_only=True):
    """What the study runner of a participant's session is doing (``study/session``, published
    on every change and about twice a second; the console and the participant's pages show it).
    ``phase``: starting, tutorial, practice, waiting (for the experimenter: ``waiting_for``
    names the control), trial, paused, survey, done. ``round`` and ``alpha``: the round in
    force (-1 and None before the first); ``object`` and ``attempt``: the running trial's
    (empty and 0 outside one); ``elapsed_s``: the running attempt's (or the practice's) time
    so far, pauses excluded; ``practice_left_s``: what is left of the practice period.
    ``trials_done`` of ``trials_total``. ``pad``: the participant's pad mapping (for the
    tutorial's drawing; empty: keyboard). ``last_action``: the action_id of the newest
    ExperimenterAction taken (so the console sees its press arrived). ``participant``,
    ``condition``: whose session."""

    participant: Id
    condition: Condition
    phase: Phase
    waiting_for: Literal["", "start_practice", "start_round", "start_trial"] = ""
    round: Annotated[int, msgspec.Meta(ge=-1, le=MAX_ROUNDS)] = -1
    alpha: Probability | None = None
    object: Id = ""
    attempt: Count = 0
    elapsed_s: NonNegative = 0.0
    practice_left_s: NonNegative = 0.0
    trials_done: Count = 0
    trials_total: Count = 0
    pad: Id = ""
    last_action: Annotated[str, msgspec.Meta(max_length=64)] = ""


class ControlRequest(Message, frozen=True, kw_only=True):
    """A request to a node's control queryable (e.g. set alpha, reset the simulator).

    ``command``: what to do (``set_alpha``, ``reset``, ``get``). ``alpha``: for set_alpha.
    ``trial_id``: for reset.
    """

    command: Id
    alpha: Probability | None = None
    trial_id: Count = 0


class ControlReply(Message, frozen=True, kw_only=True):
    """The answer to a ControlRequest: ``ok`` and a human-readable ``detail``."""

    ok: bool
    detail: Annotated[str, msgspec.Meta(max_length=16 * MAX_TEXT)] = ""


# --- scene ----------------------------------------------------------------------------------


class Keypoint(msgspec.Struct, frozen=True, kw_only=True):
    """One point of an expert-demonstrated grasp trajectory: a ``gripper_link`` pose in
    ``base_link`` and its role (approach, pre-grasp, grasp). The last keypoint is the grasp."""

    label: Literal["approach", "pre-grasp", "grasp"]  # its role
    pose: Pose  # ``gripper_link``'s pose there, in ``base_link``


class Grasp(msgspec.Struct, frozen=True, kw_only=True):
    """One way of grasping an object: 2-3 keypoints ending at the grasp pose."""

    id: Id  # the grasp's id within its object (``front``); the HMM's state is ``<object>/<id>``
    keypoints: Annotated[list[Keypoint], msgspec.Meta(max_length=MAX_KEYPOINTS)]  # in order


class SceneObject(msgspec.Struct, frozen=True, kw_only=True):
    """An object on the table, named by a letter. ``size``: bounding box (m) about ``pose``."""

    id: Id  # its letter (``A``)
    name: Name  # what it is, for people
    pose: Pose
    size: Vec3
    grasps: Annotated[list[Grasp], msgspec.Meta(max_length=MAX_GRASPS)]  # every way to grasp it


class Table(msgspec.Struct, frozen=True, kw_only=True):
    """The table: ``pose`` is the centre of its top surface, ``size`` its extent (m)."""

    pose: Pose
    size: Vec3


class Scene(Message, frozen=True, kw_only=True):
    """The task scene: the table, the objects with their grasps, the arm's start pose."""

    name: Name = "default"  # the scene's name
    table: Table  # the table
    objects: Annotated[list[SceneObject], msgspec.Meta(max_length=MAX_OBJECTS)]  # the objects, with their grasps
    start_pose: Pose  # ``gripper_link``'s pose at the start of every attempt


# --- operations -----------------------------------------------------------------------------


class TopicStats(msgspec.Struct, frozen=True, kw_only=True):
    """One key's traffic at one service since it started. ``key``: the key below ``sc/<rig>/``
    (``robot/state``). ``received``: samples that arrived (valid or not); ``sent``: samples
    published; ``rejected``: payloads dropped undecoded, by reason (``common.codec.REASONS``).
    ``received_hz``/``sent_hz``: rates over the last stats interval. ``latency_*_us``: how
    long this service's handler of the key took over the last interval (0 when none ran)."""

    key: Id
    received: Count = 0
    sent: Count = 0
    rejected: Annotated[dict[Id, Count], msgspec.Meta(max_length=MAX_ENTRIES)] = {}
    received_hz: NonNegative = 0.0
    sent_hz: NonNegative = 0.0
    latency_p50_us: NonNegative = 0.0
    latency_p99_us: NonNegative = 0.0
    latency_max_us: NonNegative = 0.0


class ServiceStats(Message, frozen=True, kw_only=True):
    """A service's counters, published about once a second on ``sc/<rig>/stats/<service>``
    (``common.stats``). ``topics``: per key, see TopicStats. ``counters``: the service's own
    (``Node.counters``: coalesced commands, rejected trial events, lockstep timeouts...).
    ``overruns``: fixed-rate loop steps that ended past their deadline. ``interval_s``: the time
    the rates and latencies cover; ``uptime_s``: since the node started. ``service``: who
    publishes it."""

    service: Id
    uptime_s: NonNegative = 0.0
    interval_s: NonNegative = 0.0
    topics: Annotated[list[TopicStats], msgspec.Meta(max_length=MAX_ENTRIES)] = []
    counters: Annotated[dict[Id, Count], msgspec.Meta(max_length=MAX_ENTRIES)] = {}
    overruns: Count = 0


MESSAGE_TYPES: tuple[type[Message], ...] = (
    UserCommand,
    RobotState,
    RobotCommand,
    GraspEvent,
    Belief,
    AssistPlan,
    HologramScene,
    AnchorTransform,
    TrialEvent,
    TrialAck,
    ParticipantInfo,
    SurveyResponse,
    SurveyRequest,
    SurveyAnswers,
    ExperimenterAction,
    SessionStatus,
    PadState,
    ControlRequest,
    ControlReply,
    Scene,
    ServiceStats,
)
