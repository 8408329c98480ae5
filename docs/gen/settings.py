"""The settings reference: each service's config dataclass, every field with its type, default,
allowed range and doc. The range is what the class's own validation checks: the calls to
common.config.check_range its constructor makes, watched while it builds its defaults."""

from __future__ import annotations

import dataclasses
import importlib
import math
import sys
from typing import Any

from common import config
from docs.gen.docstrings import dataclass_field_docs

__all__ = ["CONFIGS", "checked_ranges", "page"]

#: class path -> how it is set (the flag or file that takes its fields).
CONFIGS = {
    "services.robot_sim.config:SimConfig": "robot_sim and robot_ros: `--sim-config FILE` (TOML of these "
    "fields); some have flags",
    "services.robot_ros.config:RosConfig": "robot_ros: `--ros-config FILE` (TOML of these fields); some have flags",
    "services.inference.config:InferenceConfig": "inference: its flags and `--preset`",
    "services.arbiter.config:ArbiterConfig": "arbiter: its flags",
    "services.viz_bridge.config:VizConfig": "viz_bridge: its flags",
    "services.input.operator_config:OperatorConfig": "input `--source simulated`: the simulated operator's parameters",
    "services.input.keyboard:KeyboardConfig": "input `--source keyboard`",
}


def load(path: str) -> type:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def checked_ranges(cls: type) -> dict[str, str]:
    """field -> the range its constructor checks, as "[lo, hi]" (or the class's own wording),
    recorded from the check_range calls made while the defaults are built."""
    seen: dict[str, str] = {}
    target = config.check_range.__code__

    def tracer(frame: Any, event: str, _arg: Any) -> None:
        if event == "call" and frame.f_code is target:
            f = frame.f_locals
            bracket = "(" if f.get("low_open") else "["
            seen.setdefault(f["name"], f.get("allowed") or f"{bracket}{_num(f['lo'])}, {_num(f['hi'])}]")
        return None

    previous = sys.getprofile()
    sys.setprofile(tracer)
    try:
        cls()
    finally:
        sys.setprofile(previous)
    return seen


def _num(value: float) -> str:
    if value == math.pi:
        return "pi"
    return f"{value:g}"


def _default(field: dataclasses.Field) -> str:
    if field.default is not dataclasses.MISSING:
        value: Any = field.default
    elif field.default_factory is not dataclasses.MISSING:
        value = field.default_factory()
    else:
        return "required"
    if isinstance(value, float):
        return f"`{value:.6g}`"
    return f"`{value!r}`".replace("|", "\\|")


def _type(field: dataclasses.Field) -> str:
    text = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
    return f"`{text}`".replace("|", "\\|")


def page() -> str:
    lines = [
        "# Settings (generated)",
        "",
        "Generated from the services' config dataclasses when the site is built: each field's type, "
        "default, the range its constructor checks (a bad value exits with status 2, naming the field "
        "and this range) and the comment above it in the code.",
        "",
    ]
    for path, how in CONFIGS.items():
        cls = load(path)
        docs, ranges = dataclass_field_docs(cls), checked_ranges(cls)
        module = path.split(":")[0].replace(".", "/") + ".py"
        summary = " ".join((cls.__doc__ or "").split())
        lines += [
            f"## {cls.__name__}",
            "",
            f"`{module}`: {summary} Set by {how}.",
            "",
            "| field | type | default | range | doc |",
            "|---|---|---|---|---|",
        ]
        for field in dataclasses.fields(cls):
            if field.name.startswith("_"):
                continue
            doc = " ".join(docs.get(field.name, "").split()).replace("|", "\\|")
            checked = ranges.get(field.name, "")
            lines.append(f"| `{field.name}` | {_type(field)} | {_default(field)} | {checked} | {doc} |")
        lines.append("")
    return "\n".join(lines)
