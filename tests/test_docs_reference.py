"""The manual's generated reference is complete: the message reference has every Struct of
common/messages.py with every field, the topics table every Topic, the flags page every flag of
every service and rig command (as their --help prints them, in a process of their own), and the
settings page every field of every config class with a range its constructor really enforces."""

from __future__ import annotations

import dataclasses
import inspect
import re
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from common import messages
from common.keys import TOPIC_TYPES, Topic
from docs.gen import flags, settings
from docs.gen import messages as message_page

ROOT = Path(__file__).resolve().parents[1]
TOPICS = message_page.page()
FLAGS = flags.page()
SETTINGS = settings.page()


def _sections(page: str, level: str) -> dict[str, str]:
    """heading -> its text, for the headings of one level (``##`` or ``###``)."""
    parts = re.split(rf"^{level} (.+)$", page, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2]))


def test_every_message_type_and_field_is_in_the_reference():
    structs = {
        name: cls
        for name, cls in vars(messages).items()
        if isinstance(cls, type) and issubclass(cls, msgspec.Struct) and cls.__module__ == messages.__name__
    }
    assert len(structs) > 25
    sections = _sections(TOPICS, "###")
    for name, cls in structs.items():
        assert name in sections, f"{name} is not in the message reference"
        rows = re.findall(r"^\| `(\w+)` \|", sections[name], flags=re.M)
        assert rows == [f.name for f in msgspec.structs.fields(cls)], name


def test_every_topic_is_in_the_keys_table_with_its_message():
    for topic in Topic:
        row = next((line for line in TOPICS.splitlines() if line.startswith(f"| `{topic.value}` |")), None)
        assert row is not None, topic
        assert f"[{TOPIC_TYPES[topic].__name__}]" in row, topic


def test_every_documented_field_has_a_doc_from_the_code():
    # the header fields come from Message's docstring, the rest from their class's
    rows = [line for line in TOPICS.splitlines() if line.startswith("| `stamp_ns` |")]
    assert rows and all("message time" in row for row in rows)


def _help_flags(*command: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-m", *command, "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={"PYTHONPATH": str(ROOT), "PATH": ""},
    )
    assert out.returncode == 0, out.stderr
    return set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]+)", out.stdout)) - {"--help"}


def _listed(section: str) -> set[str]:
    """The flags named in the first cell of the section's table rows."""
    cells = [line.split(" | ")[0] for line in section.splitlines() if line.startswith("| `--")]
    return {flag for cell in cells for flag in re.findall(r"`(--[a-z][a-z0-9-]+)`", cell)}


@pytest.mark.parametrize("service", [*flags.SERVICES, *flags.OWN_PARSERS])
def test_every_flag_of_every_service_is_on_the_flags_page(service):
    sections = _sections(FLAGS, "##")
    listed = _listed(sections[f"services.{service}"])
    if service in flags.SERVICES:
        listed |= _listed(sections["Session flags (every service)"])
    missing = sorted(_help_flags(f"services.{service}") - listed)
    assert missing == [], f"the flags page lacks services.{service}'s {missing}"


@pytest.mark.parametrize("module", flags.TOOLS)
def test_every_flag_of_the_tools_is_on_the_flags_page(module):
    missing = sorted(_help_flags(module) - _listed(_sections(FLAGS, "##")[module]))
    assert missing == [], f"the flags page lacks {module}'s {missing}"


@pytest.mark.parametrize("command", flags.RIG_COMMANDS)
def test_every_flag_of_every_rig_command_is_on_the_flags_page(command):
    missing = sorted(_help_flags("rig", command) - _listed(_sections(FLAGS, "##")[f"rig {command}"]))
    assert missing == [], f"the flags page lacks rig {command}'s {missing}"


def test_the_flags_page_has_every_rig_command():
    assert set(flags.RIG_COMMANDS) == set(flags.rig_parsers())


@pytest.mark.parametrize("path", settings.CONFIGS)
def test_every_setting_is_on_the_settings_page_with_an_enforced_range(path):
    cls = settings.load(path)
    section = _sections(SETTINGS, "##")[cls.__name__]
    rows = dict(re.findall(r"^\| `(\w+)` \| .*? \| .*? \| (.*?) \|", section, flags=re.M))
    names = [f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")]
    assert list(rows) == names
    ranged = [name for name, rng in rows.items() if rng]
    assert ranged, f"{cls.__name__}: no range found"
    for name in ranged:  # far above any range: the constructor must refuse it, naming the field
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            dataclasses.replace(cls(), **{name: 1e300})


def test_field_docs_come_from_the_comments_above_the_fields():
    from services.robot_sim.config import SimConfig

    source = inspect.getsource(SimConfig)
    row = next(line for line in SETTINGS.splitlines() if line.startswith("| `max_linear_speed` |"))
    assert "scaled down as a whole" in row and "scaled down as a whole" in source


def test_every_message_field_has_its_doc_in_the_code():
    """Each field's doc comes from its class's docstring (``field``: text) or a comment on its line."""
    from docs.gen.docstrings import struct_field_docs

    undocumented = [
        f"{cls.__name__}.{name}"
        for cls in message_page.struct_types()
        for name, doc in struct_field_docs(cls).items()
        if not doc
    ]
    assert undocumented == []
