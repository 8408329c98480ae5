"""The benchmark suite (issue 13): ``python -m bench --quick`` as a process prints the one table
with every row, its numbers parse and are sane; robot_sim counts the slots its real-time clock
missed; the table's rows and the rigs count behave. The quick suite checks that everything runs,
not the figures (a loaded CI machine gives other numbers than the README's quiet one)."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bench.rigs import Step, sustained
from bench.table import COLUMNS, Row, format_table, number
from common.messages import ControlReply, ControlRequest
from common.keys import Topic
from common.scene import load_scene
from services.robot_sim.config import SimConfig
from services.robot_sim.node import SimNode, missed_ticks
from services.robot_sim.sim import ArmSim
from tests.conftest import ROOT, wait_for

#: bench/browser_input.py's rows, there when chromium is (the part is skipped without it).
BROWSER_STEMS = (
    [
        f"page axis change -> UserCommand, {where}"
        for where in ("the headset page (three.js on swiftshader)", "a page with the pad loop only")
    ]
    if (shutil.which("chromium") or Path("/usr/bin/chromium").exists())
    else []
)
#: Every measure the suite prints (flood's rows come from bench/flood.py when it has run()).
EXPECTED = [
    "inference: GoalEstimator.observe, default scene (N = 8)",
    "inference: one update, N = 12",
    "inference: one update, N = 1000",
    "inference: one update, N = 10000",
    "robot_sim: one tick, median",
    "robot_sim: one tick, p99",
    "robot_sim: a tick cut at the table, median",
    "robot_sim: a tick cut at the table, p99",
    "UserCommand -> RobotCommand, p50",
    "UserCommand -> RobotCommand, p99",
    "Belief crossing 0.5 -> goal sphere, HologramScene on zenoh, p50",
    "Belief crossing 0.5 -> goal sphere, HologramScene on zenoh, p99",
    "Belief crossing 0.5 -> goal sphere, the headset's wss frame, p50",
    "Belief crossing 0.5 -> goal sphere, the headset's wss frame, p99",
    *(f"{stem}, {q}" for stem in BROWSER_STEMS for q in ("p50", "p99")),
    "in-process study",
    "lockstep study throughput",
    "real-time rigs sustained at 100 Hz with < 1 % missed ticks",
    "robot_sim missed ticks, one real-time rig",
]


def parse_table(text: str) -> dict[str, dict[str, str]]:
    """measure -> {column: cell} of the Markdown table in ``text`` (other lines ignored)."""
    lines = [line for line in text.splitlines() if line.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split(" | ")]
    assert tuple(header) == COLUMNS
    rows = {}
    for line in lines[1:]:
        cells = [c.strip() for c in re.split(r"(?<!\\) \| ", line.strip()[2:-2])]
        assert len(cells) == len(COLUMNS), line
        assert cells[0] not in rows, f"measure {cells[0]!r} twice"
        rows[cells[0]] = dict(zip(COLUMNS, cells))
    return rows


def value(cell: str) -> float:
    return float(cell.split()[0])


@pytest.mark.timeout(480)
def test_quick_suite_prints_every_row_with_numbers_that_parse() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "--quick"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=450,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr[-4000:]}"
    rows = parse_table(proc.stdout)
    missing = [m for m in EXPECTED if m not in rows]
    assert not missing, f"rows missing: {missing}\n{proc.stdout}"
    for measure, row in rows.items():
        v = value(row["measured"])
        assert math.isfinite(v) and v >= 0.0, (measure, row)
        if row["target"] != "-":
            assert re.fullmatch(r"(<=|>=) [0-9.]+ .+ \((met|NOT met)\)", row["target"]), row
    for stem in (
        "UserCommand -> RobotCommand",
        "Belief crossing 0.5 -> goal sphere, HologramScene on zenoh",
        "Belief crossing 0.5 -> goal sphere, the headset's wss frame",
    ):
        assert value(rows[f"{stem}, p99"]["measured"]) >= value(rows[f"{stem}, p50"]["measured"]) > 0.0
        assert "raw zenoh" in rows[f"{stem}, p50"]["baseline/ratio"]  # measured beside it, in the same run
    for stem in BROWSER_STEMS:
        assert value(rows[f"{stem}, p99"]["measured"]) >= value(rows[f"{stem}, p50"]["measured"]) > 0.0
        assert "PadState on input/pad_state" in rows[f"{stem}, p50"]["baseline/ratio"]
    for stem in ("robot_sim: one tick", "robot_sim: a tick cut at the table"):
        assert value(rows[f"{stem}, p99"]["measured"]) >= value(rows[f"{stem}, median"]["measured"]) > 0.0
    assert value(rows["lockstep study throughput"]["measured"]) > 0.0
    assert "the same tables" in rows["in-process study"]["baseline/ratio"]  # the rig and the cores agree
    rigs = value(rows["real-time rigs sustained at 100 Hz with < 1 % missed ticks"]["measured"])
    assert rigs == int(rigs) and 0 <= rigs <= 2  # --quick tries at most 2
    flood = ROOT / "bench" / "flood.py"
    if flood.exists() and "def run(" in flood.read_text():
        assert "flood skipped" not in proc.stderr
        assert len(rows) > len(EXPECTED), "bench/flood.py has run() but added no row"


def test_missed_ticks_counts_the_slots_a_clock_lost() -> None:
    # On time (a tick at the start of every 10 ms slot, a little late within its slot): none.
    assert missed_ticks(0.0, 1, 100.0) == 0
    assert missed_ticks(0.999, 100, 100.0) == 0
    assert missed_ticks(0.9955, 100, 100.0) == 0
    # A tick is due at the start of each slot: 1.0 s after the first tick, slot 101 has begun.
    assert missed_ticks(1.0, 100, 100.0) == 1
    assert missed_ticks(1.0, 101, 100.0) == 0
    # A stall of 50 ms: 5 slots lost, for good (the loop restarts its schedule, never bursts).
    assert missed_ticks(1.05, 101, 100.0) == 5
    # Never negative, whatever the caller's count.
    assert missed_ticks(0.5, 1000, 100.0) == 0
    # Other rates: at 50 Hz, 20 ticks in 0.99 s is 30 slots begun less 20 made.
    assert missed_ticks(0.99, 20, 50.0) == 30


def test_robot_sim_counts_missed_ticks_of_a_stalled_real_time_loop(make_node) -> None:
    node = make_node("robot_sim", announce=False)
    peer = make_node("study")
    sim_node = SimNode(node, ArmSim(load_scene(), SimConfig(rate_hz=100.0)))
    stop = threading.Event()
    thread = threading.Thread(target=sim_node.run, args=(stop,), daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: sim_node.sim.tick >= 20, 5.0)
        before = sim_node.node.counters["missed_ticks"]
        ticks = sim_node.sim.tick
        with sim_node._lock:  # a tick that cannot run for 0.3 s (the core's lock held, as a long reset would)
            time.sleep(0.3)
        assert wait_for(lambda: sim_node.sim.tick >= ticks + 5, 5.0)
        lost = sim_node.node.counters["missed_ticks"] - before
        assert lost >= 25, lost  # 30 slots of 10 ms went by; the loop does not catch up
        [reply] = peer.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="get"))
        reported = int(re.search(r"\bmissed_ticks (\d+)\b", reply.detail).group(1))
        assert reported >= before + lost
    finally:
        stop.set()
        thread.join(5.0)
    assert not thread.is_alive()


def test_lockstep_counts_no_missed_ticks(make_node) -> None:
    node = make_node("robot_sim", announce=False)
    sim_node = SimNode(node, ArmSim(load_scene(), SimConfig(lockstep=True, lockstep_timeout_s=0.01)))
    stop = threading.Event()
    thread = threading.Thread(target=sim_node.run, args=(stop,), daemon=True)
    thread.start()
    try:
        # No commands: it asks again (the same state, a new seq), never steps without one.
        assert wait_for(lambda: sim_node.published_seq >= 10, 5.0)
    finally:
        stop.set()
        thread.join(5.0)
    assert sim_node.sim.tick == 1  # the first state's tick: no step was taken
    assert sim_node.node.counters["missed_ticks"] == 0  # lockstep has no clock to miss


def test_rows_format_as_one_markdown_table_that_parses() -> None:
    rows = [
        Row("a, p50", 652.4, "us", target=10_000.0, baseline="raw zenoh 265 us; x2.46", note="n = 10"),
        Row("throughput", 4.123, "sim s / wall s", target=5.16, at_least=True),
        Row("a | piped", 0.000123, "s"),
        Row("failed part", math.nan, ""),
    ]
    assert [r.met for r in rows] == [True, False, None, None]
    parsed = parse_table(format_table(rows))
    assert list(parsed) == ["a, p50", "throughput", "a \\| piped", "failed part"]
    assert parsed["a, p50"]["target"] == "<= 10000 us (met)"
    assert parsed["a, p50"]["measured"] == "652 us"
    assert parsed["throughput"]["target"] == ">= 5.16 sim s / wall s (NOT met)"
    assert value(parsed["throughput"]["measured"]) == pytest.approx(4.12)
    assert value(parsed["a \\| piped"]["measured"]) == pytest.approx(0.000123)
    assert parsed["failed part"]["measured"] == "nan"
    assert [number(x) for x in (1234.5, 12.34, 1.234, 0.01234, 3.0)] == ["1234", "12.3", "1.23", "0.0123", "3"]


def test_sustained_is_the_last_count_under_the_limit() -> None:
    steps = [Step(1, [0.0]), Step(2, [0.002, 0.009]), Step(3, [0.004, 0.02, 0.0])]
    assert sustained(steps, 0.01) == 2
    assert sustained(steps[:2], 0.01) == 2  # stopped by the budget: at least 2
    assert sustained([Step(1, [0.01])], 0.01) == 0


@pytest.mark.parametrize(
    "script, args",
    [
        ("robot_sim.py", ["--ticks", "50"]),
        ("inference.py", ["--repeats", "5"]),
        ("latency.py", ["--samples", "20"]),
        ("viz_latency.py", ["--samples", "5"]),
    ],
)
@pytest.mark.timeout(180)
def test_bench_scripts_keep_their_command_lines(script: str, args: list[str]) -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=150,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert re.search(r"\d+(\.\d+)? (us|ms)", proc.stdout), proc.stdout
