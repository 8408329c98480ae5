"""The README stays a front door: it opens with the two commands, stays short, and its links
into the manual lead somewhere. (The flags and topics it used to list are the manual's generated
reference now: tests/test_docs_reference.py.)"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_opens_with_exactly_the_two_commands():
    first_block = re.search(r"```sh\n(.*?)```", README, re.S).group(1)
    commands = [line.split("#")[0].strip() for line in first_block.splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in ci


def test_readme_is_at_most_150_lines():
    assert len(README.splitlines()) <= 150


def test_every_link_of_the_readme_leads_to_a_file_of_the_repository():
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    assert len(links) >= 10  # the manual's pages
    missing = [link for link in links if not link.startswith("http") and not (ROOT / link).exists()]
    assert missing == []


def test_every_page_of_the_manual_is_linked_from_the_readme():
    pages = {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")} - {"docs/index.md", "docs/layers.md"}
    unlinked = sorted(p for p in pages if f"]({p}" not in README)
    assert unlinked == []
