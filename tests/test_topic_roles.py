"""The declared data flow (common/topic_roles.py) is the code's: every topic has its row, the
publishers are the secured rig's puts, and every publisher/subscribe/queryable call in services/
and rig/ is by a service the table names."""

from __future__ import annotations

import ast
from pathlib import Path

from common.keys import Topic
from common.topic_roles import QUERYABLE, ROLES
from services.router.secure import PUTS, QUERIES, QUERYABLES

ROOT = Path(__file__).resolve().parents[1]
PUBLISHING = {"publisher"}
TAKING = {"subscribe", "subscribe_ordered", "latest", "get"}


def _account(path: Path) -> str | None:
    """The account a source file runs under; None for shared code and tooling."""
    parts = path.relative_to(ROOT).parts
    if parts[0] == "rig":
        return "study"  # the orchestrator runs under the study's account
    if parts[0] == "services" and len(parts) > 2:
        return {"robot_ros": "robot_sim", "router": None}.get(parts[1], parts[1])
    return None


def _uses() -> set[tuple[str, str, Topic]]:
    """(account, 'pub' | 'sub' | 'answer', topic) for every node call naming a Topic."""
    found = set()
    for path in [*ROOT.glob("services/**/*.py"), *ROOT.glob("rig/**/*.py")]:
        account = _account(path)
        if account is None:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.args):
                continue
            first = node.args[0]
            names = [k for k in first.keys] if isinstance(first, ast.Dict) else [first]
            topics = [
                Topic[n.attr]
                for n in names
                if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "Topic"
            ]
            verb = node.func.attr
            role = (
                "pub" if verb in PUBLISHING else "sub" if verb in TAKING else "answer" if verb == "queryable" else None
            )
            found |= {(account, role, t) for t in topics if role}
    return found


def test_every_topic_has_its_row():
    assert set(ROLES) == set(Topic)


def test_the_publishers_are_the_secured_rigs_puts_and_answers():
    for topic in Topic:
        if topic in (Topic.BENCH_PING, Topic.BENCH_PONG):
            continue
        table = PUTS if topic not in QUERYABLE else QUERYABLES
        allowed = {service for service, topics in table.items() if topic in topics}
        assert set(ROLES[topic].publishers) == allowed, topic


def test_the_askers_of_the_control_queryables_are_the_secured_rigs():
    for topic in (Topic.SIM_CONTROL, Topic.ARBITER_CONTROL):
        assert set(ROLES[topic].subscribers) == {s for s, topics in QUERIES.items() if topic in topics}


def test_every_call_in_the_code_is_in_the_table():
    uses = _uses()
    assert len(uses) > 30  # the scan sees the nodes' calls
    wrong = sorted(
        (a, r, t.name)
        for a, r, t in uses
        if a not in (ROLES[t].publishers if r in ("pub", "answer") else ROLES[t].subscribers)
    )
    assert wrong == [], f"calls the table does not declare: {wrong}"
