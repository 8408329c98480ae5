"""The input node: one source on the rig, publishing UserCommand on ``Topic.USER_COMMAND``.

- gamepad / keyboard: a fixed-rate loop (``--rate``, default 50 Hz) polls the source and
  publishes every tick, active or not, so a silent operator is visible as inactive commands.
- browser: a command as each pad snapshot arrives (``publish_on_arrival``; the page sends one
  every 16 ms, so 62.5 commands a second), and at ``--rate`` while none arrives: waiting for the
  next tick would add up to a period (20 ms at 50 Hz) to a change already 0-16 ms late from the
  page's own loop.
- replay: each recorded command is published once, at its recorded time offset; the node
  exits when the recording ends.
- simulated: the operator answers every RobotState with a UserCommand carrying that state's
  seq and stamp (the lockstep protocol); ``trial_start`` TrialEvents instruct it (each
  acknowledged, whatever the source: common.trials). It wears the headset: every
  HologramScene on ``viz/holograms`` (changes and keyframes, in arrival order) is applied to
  its view, and that view and the arm's motion are all it knows of the assistant (never the
  AssistPlan). With no viz bridge on the rig (``rig trial``, the tests' RigProcesses; ``rig
  demo`` starts one) nothing is shown: the operator has the "none" experience whatever the
  trial's condition says. It publishes inactive commands while it has no instruction.

``--record FILE`` writes every published command to a recording (see ``replay.py``).
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from typing import TYPE_CHECKING, Callable

from common.context import recover
from common.extras import needs
from common.keys import Topic
from common.messages import HologramScene, RobotState, TrialEvent, UserCommand
from common.runtime import RateLoop
from common.scene import DEFAULT_SCENE, fetch_scene, load_scene
from common.service import Node
from common.session import SessionOptions
from common.trials import TrialFollower
from services.input.keyboard import KeyboardSource
from services.input.mapping import BUILTIN, load_mapping
from services.input.population import FITTED, Population
from services.input.operator_config import OperatorConfig
from services.input.replay import RecordWriter, ReplaySource, read_recording
from services.input.simulated import SimulatedOperator, attempt_seed
from services.input.source import CommandSource

if TYPE_CHECKING:
    from services.input.browser import BrowserPadSource

__all__ = [
    "add_args",
    "run",
    "publish_live",
    "publish_on_arrival",
    "publish_replay",
    "OperatorNode",
    "follow_trials_live",
]

log = logging.getLogger("sc.input")
Sink = Callable[[UserCommand], None]


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--source",
        choices=("gamepad", "keyboard", "browser", "simulated", "replay"),
        default="gamepad",
        help="input backend (default gamepad; browser: the pad a web page reads, sent by the viz "
        "bridge on input/pad_state)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=50.0,
        help="publish rate of live sources, Hz (default 50; browser: while no pad snapshot arrives, "
        "else one command per snapshot)",
    )
    p.add_argument("--record", metavar="FILE", help="write every published UserCommand to FILE")
    g = p.add_argument_group("gamepad, browser and keyboard")
    g.add_argument(
        "--device",
        metavar="NAME_OR_PATH",
        help="evdev device path (/dev/input/eventN) or exact name (default: any known PlayStation pad)",
    )
    g.add_argument(
        "--mapping",
        metavar="FILE",
        help=f"gamepad mapping TOML or built-in name ({', '.join(BUILTIN)}; default: by device name)",
    )
    g.add_argument("--deadzone", type=float, help="stick deadzone, fraction of full deflection (default: mapping's)")
    g.add_argument("--linear-speed", type=float, help="m/s at full deflection (default 0.10)")
    g.add_argument("--angular-speed", type=float, help="rad/s at full deflection (default 0.5)")
    g = p.add_argument_group("replay")
    g.add_argument("--replay", metavar="FILE", help="recording to replay (with --source replay)")
    g = p.add_argument_group("simulated operator (defaults: services/input/operator_config.py)")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument(
        "--population",
        action="store_true",
        help="each trial's operator is the participant its trial_start names by seed, drawn from the "
        "fitted population (services/input/population.py)",
    )
    g.add_argument(
        "--population-file",
        metavar="FILE",
        help="with --population: draw the participants from this population file "
        "(services/input/population_file.py; rig fit writes one) instead of the fitted one",
    )
    g.add_argument(
        "--lockstep",
        action="store_true",
        help="lockstep rig: answer a state only once the headset shows the holograms of the plan "
        "before it (when the trial's condition shows any and a viz bridge is on the rig)",
    )
    g.add_argument(
        "--scene",
        default=str(DEFAULT_SCENE),
        help="scene TOML, or 'rig' to fetch it from the rig's scene queryable (default: shipped scene)",
    )
    g.add_argument("--beta", type=float, help="Boltzmann rationality (default 8)")
    g.add_argument("--decision-period", type=float, help="seconds between decisions (default 0.15)")
    g.add_argument("--reaction-delay", type=float, help="seconds of reaction delay (default 0.2)")


# --- live sources ---------------------------------------------------------------------------


def publish_live(
    node: Node,
    source: CommandSource,
    rate_hz: float,
    stop: threading.Event,
    sink: Sink | None = None,
    clock: Callable[[], int] = time.monotonic_ns,
) -> RateLoop:
    """Poll ``source`` at ``rate_hz`` and publish each command until ``stop`` is set."""
    pub = node.publisher(Topic.USER_COMMAND)
    loop = RateLoop(rate_hz, stop, log)

    def step() -> None:
        sent = pub.put(source.poll(clock()))
        if sink:
            sink(sent)

    loop.run(step)
    return loop


#: The least time between two commands of ``publish_on_arrival``: a page sending faster than
#: this (a hostile one, or several at once) gives at most 250 commands a second.
MIN_GAP_S = 0.004


def publish_on_arrival(
    node: Node,
    source: BrowserPadSource,
    rate_hz: float,
    stop: threading.Event,
    sink: Sink | None = None,
    min_gap_s: float = MIN_GAP_S,
) -> int:
    """Publish ``source``'s command as each pad snapshot arrives (at most one per ``min_gap_s``),
    and every 1 / ``rate_hz`` s while none does. Returns how many went out on an arrival.

    One command per snapshot, changed or not, keeps the commands evenly spaced in time (the
    page's loop is), which the measures need: acceptance is a fraction of input ticks, so
    commands bunched around changes would weigh moving ticks more than resting ones."""
    if not 0.0 < rate_hz <= 10_000.0:
        raise ValueError(f"rate_hz: {rate_hz} is outside (0, 10000]")
    pub = node.publisher(Topic.USER_COMMAND)
    period, gap = int(1e9 / rate_hz), int(min_gap_s * 1e9)
    last_ns, on_arrival = time.monotonic_ns() - period, 0
    while not stop.is_set():
        # In slices of at most 0.1 s, so a stop is seen whatever the period.
        arrived = source.arrived.wait(min(0.1, max(0.0, (last_ns + period - time.monotonic_ns()) / 1e9)))
        wait = last_ns + gap - time.monotonic_ns()
        if wait > 0 and stop.wait(wait / 1e9):
            break
        source.arrived.clear()  # before the poll: a snapshot arriving during it wakes the next wait
        if not arrived and time.monotonic_ns() - last_ns < period:
            continue  # a slice of the wait, or woken a hair early
        last_ns = time.monotonic_ns()
        sent = pub.put(source.poll(last_ns))
        on_arrival += arrived
        if sink:
            sink(sent)
    return on_arrival


def publish_replay(
    node: Node,
    source: ReplaySource,
    stop: threading.Event,
    sink: Sink | None = None,
    clock: Callable[[], int] = time.monotonic_ns,
) -> int:
    """Publish each recorded command once at its recorded offset; return how many."""
    pub = node.publisher(Topic.USER_COMMAND)
    count = 0
    while not stop.is_set():
        due = source.next_due_ns(clock())
        if due is None:
            break
        wait = (due - clock()) / 1e9
        if wait > 0 and stop.wait(wait):
            break
        sent = pub.put(source.poll(clock()))
        count += 1
        if sink:
            sink(sent)
    if source.finished:  # the operator lets go at the end of the recording
        pub.put(source.poll(clock()))
    return count


def follow_trials_live(node: Node, source: CommandSource | None = None) -> TrialFollower:
    """Acknowledge the trials for a person (or a recording) at the controls, and announce the
    node. The experimenter tells a person what to grasp; the log says it too. Each attempt's
    reset opens the gripper: ``source``'s toggle starts open again (``CommandSource.on_reset``)."""

    def on_start(event: TrialEvent) -> None:
        log.info("trial %d: the operator is to grasp %s", event.trial_id, event.object)
        if source is not None:
            source.on_reset()

    follower = TrialFollower(node, on_start)
    node.announce()
    return follower


# --- simulated operator ---------------------------------------------------------------------


class OperatorNode:
    """Wires a SimulatedOperator to the rig: answers RobotStates, follows TrialEvents, and
    applies every HologramScene to the operator's headset view (the latest-applied view is what
    its next decision sees; with no viz bridge on the rig it sees nothing: the "none" experience).

    Each trial_start instructs the operator for the attempt it announces, to begin at that
    trial's first RobotState (the simulator's reset into it), with the attempt's own seed
    (``attempt_seed`` of the event's participant seed, round, object and attempt) and, with
    ``population``, the parameters of that participant (``population.draw(event.seed)``): so an
    attempt's commands are a function of its seeds and the states and holograms it sees, never
    of when the announcement arrived.

    ``lockstep``: within a trial whose condition shows something and while a viz bridge is on the
    rig, state k is answered only once the headset holds the bridge's changes for the plan
    answering the state before it (``HologramScene.state_seq``): the holograms are applied by the
    state they belong to, not by when they arrive. Nothing blocks a zenoh thread for it: a state
    waits as the pending one and is answered from whichever callback completes it. A tick that
    robot_sim publishes again (a stalled loop) is answered at once: what it waited for may never
    come, and the orchestrator runs the trial again."""

    def __init__(
        self,
        node: Node,
        operator: SimulatedOperator,
        sink: Sink | None = None,
        population: bool | Population = False,
        lockstep: bool = False,
    ) -> None:
        self.operator = operator
        # True: the fitted population; a Population: that one (--population-file).
        self.population = FITTED if population is True else population
        self.lockstep = lockstep
        self._lock = threading.Lock()  # states, holograms and trial events arrive on different zenoh threads
        self._sink = sink
        self._pub = node.publisher(Topic.USER_COMMAND)
        self.answered = 0
        self.holograms = 0
        self._pending: RobotState | None = None  # lockstep: the state waiting for its holograms
        self._answered: RobotState | None = None  # the last state answered
        self._newest: RobotState | None = None  # the last state received
        self._again = False  # the pending state is robot_sim asking again for a tick (a stall)
        self._frame = 0  # state_seq of the newest HologramScene of a plan (lockstep)
        self.waited = 0  # states that had to wait for their holograms
        self.alive = node.watch_alive() if lockstep else None
        ctx = recover(node)  # restarted mid-study: the trial first (common/context.py)
        if ctx is not None and ctx.trial is not None:
            self.on_trial_start(ctx.trial)
        node.subscribe(Topic.HOLOGRAMS, self.on_holograms)
        node.subscribe(Topic.ROBOT_STATE, self.on_state)
        # Trial events are checked by the follower (sender, trial in force, object of the scene:
        # common.trials), so a stray round_end or an unknown object never reaches the operator.
        self.trials = TrialFollower(
            node, self.on_trial_start, self.on_trial_event, objects=[obj.id for obj in operator.scene.objects]
        )
        node.announce()  # last: the rig sees input only once it is wired

    def on_trial_start(self, event: TrialEvent) -> None:
        """Instruct the operator for the attempt (once per announcement; acknowledged by the follower)."""
        if not event.object:
            return
        seed = config = None
        if event.seed is not None:
            seed = attempt_seed(event.seed, event.round, event.object, event.attempt)
            if self.population:
                config = self.population.draw(event.seed)
        with self._lock:
            self.operator.instruct(event.object, event.condition, seed=seed, trial_id=event.trial_id, config=config)
        log.info(
            "trial %d: grasp %s (condition %s, attempt %d%s) from the trial's first state",
            event.trial_id,
            event.object,
            event.condition,
            event.attempt,
            "" if config is None else f", participant seed {event.seed} of the fitted population",
        )

    def on_trial_event(self, event: TrialEvent) -> None:
        """Every other trial event: the end of a trial or round lets the operator stop."""
        with self._lock:
            if event.kind in ("trial_end", "skip", "round_end"):
                self.operator.stop()

    def on_holograms(self, scene: HologramScene) -> None:
        """Changes and keyframes alike, in arrival order (Marker semantics: services/input/display.py)."""
        with self._lock:
            self.operator.see(scene)
            self.holograms += 1
            if scene.state_seq:
                self._frame = scene.state_seq
                self._answer_pending()

    def on_state(self, state: RobotState) -> None:
        with self._lock:
            newest = self._newest
            # robot_sim publishing a tick again (same trial and tick, a new seq) is asking again: the
            # loop stalled (a service died or a sample was lost, so the holograms awaited may never
            # come). It is answered at once; the orchestrator runs the trial again anyway.
            self._again = (
                newest is not None
                and (newest.trial_id, newest.tick) == (state.trial_id, state.tick)
                and state.seq > newest.seq
            )
            self._newest = state
            if self._pending is not None:
                self.waited += 1  # superseded before its holograms came (robot_sim asked again, or reset)
            self._pending = state
            self._answer_pending()

    def _waits(self, state: RobotState) -> bool:
        """Whether ``state`` must wait for the holograms of the plan answering the state before it."""
        before, op = self._answered, self.operator
        if (
            not self.lockstep
            or before is None
            or before.trial_id != state.trial_id
            or state.seq <= before.seq
            or self._again
        ):
            return False  # real time, the trial's first state (or a restarted simulator's), or asked again
        if op.object is None or op.condition == "none" or "viz_bridge" not in self.alive:  # type: ignore[operator]
            return False  # nothing of the assistant is shown
        return self._frame < before.seq

    def _answer_pending(self) -> None:
        state = self._pending
        if state is None or self._waits(state):
            return
        self._pending = None
        sent = self._pub.put(self.operator.command(state))
        self._answered = state
        self.answered += 1
        if self._sink:
            self._sink(sent)


# --- assembly -------------------------------------------------------------------------------


def _operator_config(args: argparse.Namespace) -> OperatorConfig:
    kw: dict = {}
    for flag, field in (
        ("beta", "beta"),
        ("decision_period", "decision_period_s"),
        ("reaction_delay", "reaction_delay_s"),
        ("linear_speed", "linear_speed"),
        ("angular_speed", "angular_speed"),
    ):
        if getattr(args, flag) is not None:
            kw[field] = getattr(args, flag)
    return OperatorConfig(**kw)


def _live_source(args: argparse.Namespace) -> CommandSource:
    if args.source == "keyboard":
        return KeyboardSource(linear_speed=args.linear_speed or 0.10, angular_speed=args.angular_speed or 0.5)
    with needs("gamepad", "--source gamepad"):  # evdev: not needed by the other sources
        from services.input.gamepad import GamepadSource, open_gamepad
    auto = args.mapping is None
    if auto:
        mapping = load_mapping("dualsense" if args.device and "dualsense" in args.device.lower() else "dualshock4")
    else:
        mapping = load_mapping(args.mapping)
    names = [n for name in BUILTIN for n in load_mapping(name).device_names] if auto else None
    return GamepadSource(
        mapping,
        lambda: open_gamepad(args.device, mapping, names),
        deadzone=args.deadzone,
        linear_speed=args.linear_speed,
        angular_speed=args.angular_speed,
        auto_mapping=auto,
    )


def _population(args: argparse.Namespace) -> bool | Population:
    """--population's participants: the fitted population, or --population-file's."""
    if args.population_file is None:
        return bool(args.population)
    if not args.population:
        raise ValueError("population-file: needs --population")
    from services.input.population_file import load_population

    return load_population(args.population_file)


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    if args.source == "replay" and not args.replay:
        raise ValueError("replay: --source replay needs --replay FILE")
    recorder = RecordWriter(args.record) if args.record else None
    sink = recorder.write if recorder else None
    try:
        with Node("input", opts) as node:
            if args.source == "simulated":
                scene = fetch_scene(node) if args.scene == "rig" else load_scene(args.scene)
                if scene is None:
                    raise ValueError("scene: no scene queryable answered on the rig (use --scene FILE)")
                OperatorNode(
                    node,
                    SimulatedOperator(scene, _operator_config(args), seed=args.seed),
                    sink,
                    population=_population(args),
                    lockstep=args.lockstep,
                )
                log.info("simulated operator (seed %d) answering robot states", args.seed)
                stop.wait()
            elif args.source == "replay":
                source = ReplaySource(read_recording(args.replay))
                follow_trials_live(node)
                n = publish_replay(node, source, stop, sink)
                log.info("replayed %d of %d commands from %s", n, len(source.commands), args.replay)
            elif args.source == "browser":
                with needs("gamepad", "--source browser"):  # evdev's events and codes
                    from services.input.browser import BrowserPadSource
                pad = BrowserPadSource(
                    load_mapping(args.mapping or "dualshock4"),
                    deadzone=args.deadzone,
                    linear_speed=args.linear_speed,
                    angular_speed=args.angular_speed,
                )
                # the bridge's snapshots only: a stranger's pad must not drive the arm (common.senders)
                node.subscribe(
                    Topic.PAD_STATE, lambda state: pad.offer(state, time.monotonic_ns()), only_from="viz_bridge"
                )
                follow_trials_live(node, pad)
                log.info("browser pad source publishing on each snapshot, and at %.0f Hz without", args.rate)
                publish_on_arrival(node, pad, args.rate, stop, sink)
            else:
                with _live_source(args) as live:
                    follow_trials_live(node, live)
                    log.info("%s source publishing at %.0f Hz", live.name, args.rate)
                    publish_live(node, live, args.rate, stop, sink)
    finally:
        if recorder:
            recorder.close()
            log.info("recorded %d commands to %s", recorder.count, recorder.path)
