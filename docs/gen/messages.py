"""The topics and messages reference: every key of common/keys.py with its message type,
publishers and subscribers (common/topic_roles.py), and every Struct of common/messages.py
(and common/context.py) with each field's type (from msgspec's JSON Schema) and doc."""

from __future__ import annotations

import inspect

import msgspec

from common import context, messages
from common.keys import BLOCKING, TOPIC_TYPES, Topic
from common.topic_roles import OTHER_KEYS, QUERYABLE, ROLES
from docs.gen.docstrings import struct_field_docs

__all__ = ["struct_types", "page"]


def struct_types() -> list[type[msgspec.Struct]]:
    """Every Struct defined in common/messages.py, then the two of common/context.py."""
    own = [
        cls
        for _, cls in inspect.getmembers(messages, inspect.isclass)
        if issubclass(cls, msgspec.Struct) and cls.__module__ == messages.__name__
    ]
    own.sort(key=lambda cls: inspect.getsourcelines(cls)[1])  # the module's order
    return own + [context.StudyContext, context.RigFault]


def _type(prop: dict) -> str:
    """A JSON Schema property as a short type: ``integer 0..2^63-1``, ``array of Pose (at most 64)``."""
    if "$ref" in prop:
        name = prop["$ref"].rsplit("/", 1)[-1]
        return f"[{name}](#{name.lower()})"
    if "anyOf" in prop:
        return " or ".join(_type(p) for p in prop["anyOf"])
    if "enum" in prop:
        return "one of " + ", ".join(f"`{v}`" for v in prop["enum"])
    kind = prop.get("type", "any")
    if kind == "array" and "prefixItems" in prop:
        items = {_type(p) for p in prop["prefixItems"]}
        return (
            f"{len(prop['prefixItems'])} × {items.pop()}"
            if len(items) == 1
            else "[" + ", ".join(_type(p) for p in prop["prefixItems"]) + "]"
        )
    if kind == "array":
        return f"array of {_type(prop.get('items', {}))}{_bounds(prop, 'minItems', 'maxItems', ' items')}"
    if kind == "object":
        value = _type(prop.get("additionalProperties", {}))
        return f"map of string to {value}{_bounds(prop, 'minProperties', 'maxProperties', ' entries')}"
    if kind == "null":
        return "null"
    if kind == "string":
        return "string" + _bounds(prop, "minLength", "maxLength", " chars")
    return kind + _range(prop)


def _range(prop: dict) -> str:
    lo = prop.get("minimum", prop.get("exclusiveMinimum"))
    hi = prop.get("maximum", prop.get("exclusiveMaximum"))
    if lo is None and hi is None:
        return ""
    big = lambda v: "2^63-1" if v == 2**63 - 1 else "1e12" if v == 1e12 else "-1e12" if v == -1e12 else f"{v:g}"  # noqa: E731
    return f" {big(lo) if lo is not None else ''}..{big(hi) if hi is not None else ''}"


def _bounds(prop: dict, lo: str, hi: str, unit: str) -> str:
    if lo in prop and hi in prop:
        return f" ({prop[lo]}{unit})" if prop[lo] == prop[hi] else f" ({prop[lo]}..{prop[hi]}{unit})"
    return f" (at most {prop[hi]}{unit})" if hi in prop else ""


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _doc(field: str, doc: str) -> str:
    lead = f"``{field}``: "
    return doc[len(lead) :] if doc.startswith(lead) else doc


def _roles(names: tuple[str, ...]) -> str:
    return ", ".join(names) or "recorder only"


def topics_table() -> list[str]:
    rows = ["| key `sc/<rig>/...` | kind | message | from | to | what for |", "|---|---|---|---|---|---|"]
    for topic in Topic:
        roles, cls = ROLES[topic], TOPIC_TYPES[topic]
        kind = "queryable" if topic in QUERYABLE else "pub/sub, blocking" if topic in BLOCKING else "pub/sub"
        rows.append(
            f"| `{topic.value}` | {kind} | [{cls.__name__}](#{cls.__name__.lower()}) | "
            f"{_roles(roles.publishers)} | {_roles(roles.subscribers)} | {_cell(roles.why)} |"
        )
    for path, (type_name, roles, kind) in OTHER_KEYS.items():
        message = f"[{type_name}](#{type_name.lower()})" if type_name != "-" else "token"
        rows.append(
            f"| `{path}` | {kind} | {message} | {_roles(roles.publishers)} | "
            f"{_roles(roles.subscribers)} | {_cell(roles.why)} |"
        )
    return rows


def messages_section() -> list[str]:
    types = struct_types()
    _, components = msgspec.json.schema_components(types, ref_template="#/$defs/{name}")
    lines: list[str] = []
    for cls in types:
        schema = components[cls.__name__]
        summary = inspect.cleandoc(cls.__doc__ or "").split("\n\n")[0]
        lines += [f"### {cls.__name__}", "", f"`{cls.__module__}.{cls.__name__}`: {' '.join(summary.split())}", ""]
        docs = struct_field_docs(cls)
        props = schema.get("properties", {})
        if "prefixItems" in schema:  # array_like Structs (Pose, LinkPose): fields by position
            props = dict(zip(cls.__struct_fields__, schema["prefixItems"]))
        lines += ["| field | type | default | doc |", "|---|---|---|---|"]
        for field in cls.__struct_fields__:
            prop = props.get(field, {})
            default = f"`{msgspec.json.encode(prop['default']).decode()}`" if "default" in prop else "required"
            doc = _cell(_doc(field, docs.get(field, "")))
            lines.append(f"| `{field}` | {_cell(_type(prop))} | {_cell(default)} | {doc} |")
        lines.append("")
    return lines


def page() -> str:
    head = (
        f"# Topics and messages (generated)\n\nGenerated from `common/keys.py`, `common/topic_roles.py`, "
        f"`common/messages.py` and `common/context.py` when the site is built. Every key is below "
        f"`sc/<rig>/`; payloads are MessagePack of the Structs below, schema version "
        f"{messages.SCHEMA_VERSION}. *Blocking* topics are published with zenoh's "
        f"`CongestionControl.BLOCK` (`common.keys.BLOCKING`). The recorder records every key.\n"
    )
    return "\n".join([head, "## Keys", "", *topics_table(), "", "## Messages", "", *messages_section()])
