"""Field docs from the code's own prose: a Struct's docstring (``field``: text) and the ``#:``
comments above a dataclass field. The manual's reference pages quote them, so the docs are
written once, beside the code they describe."""

from __future__ import annotations

import fnmatch
import inspect
import re

_SENTENCE = re.compile(r"(?<=[.;])\s+(?=``)|(?<=\.)\s+(?=[A-Z(])")
_NAME = re.compile(r"``([A-Za-z_][A-Za-z0-9_*]*)``")


def struct_field_docs(cls: type) -> dict[str, str]:
    """field -> the sentences of ``cls``'s docstring that lead with it (``a``/``b``: text).

    A sentence that opens with backquoted field names before its colon starts that group; the
    sentences after it that open with no field name belong to it too."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    fields = set(getattr(cls, "__struct_fields__", ()))
    docs: dict[str, str] = {}
    current: list[str] = []
    for sentence in _SENTENCE.split(" ".join(doc.split())):
        lead = _leads(sentence, fields)
        if lead:
            current = lead
            for name in lead:
                docs.setdefault(name, "")
        if current:
            for name in current:
                docs[name] = f"{docs[name]} {sentence}".strip()
    for base in cls.__mro__[1:]:  # inherited fields (the header) are documented on their class
        if base.__doc__ and set(getattr(base, "__struct_fields__", ())) & (fields - set(docs)):
            docs.update({k: v for k, v in struct_field_docs(base).items() if k not in docs and v})
    comments = _trailing_comments(cls)
    for name in fields - set(docs):  # a comment on its line, else named only inside another sentence
        mention = next((s for s in _SENTENCE.split(" ".join(doc.split())) if f"``{name}``" in s), "")
        docs[name] = comments.get(name) or mention
    return docs


def _trailing_comments(cls: type) -> dict[str, str]:
    """field -> the ``# comment`` at the end of its line in the class body."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    found = re.findall(r"^    ([a-z_][a-z0-9_]*)\s*:[^#\n]*#\s*(.+)$", source, flags=re.M)
    return dict(found)


def _leads(sentence: str, fields: set[str]) -> list[str]:
    """The fields a sentence documents: the backquoted names before its first colon, if it opens with one."""
    if not sentence.startswith("``") or ":" not in sentence:
        return []
    names = _NAME.findall(sentence.split(":", 1)[0])
    return [f for n in names for f in sorted(fields) if fnmatch.fnmatchcase(f, n)]  # ``latency_*_us`` too


def dataclass_field_docs(cls: type) -> dict[str, str]:
    """field -> the ``#:`` comment block above it (a block covers the fields right below it)."""
    docs: dict[str, str] = {}
    block: list[str] = []
    last = ""
    for line in inspect.getsource(cls).splitlines():
        text = line.strip()
        if text.startswith("#:"):
            block.append(text[2:].strip())
            continue
        match = re.match(r"^    ([a-z_][a-z0-9_]*)\s*:", line)
        if match:
            if block:
                last, block = " ".join(block), []
            docs[match.group(1)] = last
        elif text and not text.startswith("#"):
            block = []
            if not line.startswith("    ") or line.startswith("    def") or line.startswith("    @"):
                last = ""
    return docs
