"""The flags reference: every service's and every ``python -m rig`` command's flags, read from
the argparse parsers the commands themselves build (in process: no subprocess per command)."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from common.session import add_session_args

ROOT = Path(__file__).resolve().parents[2]
__all__ = ["SERVICES", "RIG_COMMANDS", "TOOLS", "service_parser", "rig_parsers", "page"]

#: Services that start through common.runtime.service_main, by module below services/.
SERVICES = ("robot_sim", "robot_ros", "inference", "arbiter", "input", "viz_bridge", "recorder", "study")
#: Commands with a parser of their own: module -> the function that builds it.
OWN_PARSERS = {"router": "services.router.__main__:parser", "router.secure": "services.router.secure:build_parser"}
RIG_COMMANDS = ("demo", "trial", "check", "attach", "study", "session", "health", "power", "fit")
#: Other commands whose parser is built by a function: module run with -m -> that function.
TOOLS = {"analysis": "analysis.__main__:_parser"}


def service_parser(service: str) -> argparse.ArgumentParser:
    """The parser ``python -m services.<service>`` parses with: service_main's, from the module's add_args."""
    if service in OWN_PARSERS:
        module, function = OWN_PARSERS[service].split(":")
        return getattr(importlib.import_module(module), function)()
    main = importlib.import_module(f"services.{service}.__main__")
    parser = argparse.ArgumentParser(prog=f"python -m services.{service}", description=main.__doc__)
    main.add_args(parser)  # what service_main adds, in its order (common/runtime.py)
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    add_session_args(parser)
    return parser


def rig_parsers() -> dict[str, argparse.ArgumentParser]:
    from rig.__main__ import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def flags(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]


def _row(action: argparse.Action) -> str:
    names = ", ".join(f"`{o}`" for o in action.option_strings)
    if action.nargs != 0:
        metavar = action.metavar or (
            ("{" + ",".join(map(str, action.choices)) + "}") if action.choices else action.dest.upper()
        )
        names += f" `{metavar}`"
    if isinstance(action, argparse._AppendAction):
        names += " (repeatable)"
    value = str(action.default).replace(f"{ROOT}/", "")  # the checkout's own files, as relative paths
    default = "" if action.default in (None, argparse.SUPPRESS, False, []) or action.nargs == 0 else f"`{value}`"
    if action.required:
        default = "required"
    text = (action.help or "").replace("%(default)s", str(action.default)).replace("|", "\\|")
    return f"| {names} | {default} | {' '.join(text.split())} |"


def _table(parser: argparse.ArgumentParser, skip_session: bool) -> list[str]:
    rows = ["| flag | default | meaning |", "|---|---|---|"]
    for action in parser._actions:  # positional arguments first, as --help lists them
        if not action.option_strings and not isinstance(action, argparse._SubParsersAction):
            help_text = " ".join((action.help or "").split()).replace("|", "\\|")
            rows.append(f"| `{action.metavar or action.dest}` (positional) | required | {help_text} |")
    session = {"--rig", "--mode", "--connect", "--listen", "--config", "--multicast", "--log-level"}
    for action in flags(parser):
        if skip_session and set(action.option_strings) & session:
            continue
        rows.append(_row(action))
    return rows


def page() -> str:
    lines = [
        "# Flags (generated)",
        "",
        "Generated from the commands' own argparse parsers when the site is built; "
        "`--help` on any command prints the same. Every service also takes the session flags "
        "below (`common/session.py`), each with an environment variable; flags win.",
        "",
    ]
    session = argparse.ArgumentParser(add_help=False)
    add_session_args(session)
    session.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    lines += ["## Session flags (every service)", "", *_table(session, skip_session=False), ""]
    for service in (*SERVICES, *OWN_PARSERS):
        parser = service_parser(service)
        lines += [f"## services.{service}", "", f"`python -m services.{service}`", "", *_first(parser), ""]
        lines += _table(parser, skip_session=service in SERVICES) + [""]
    for module, where in TOOLS.items():
        name, function = where.split(":")
        parser = getattr(importlib.import_module(name), function)()
        lines += [f"## {module}", "", f"`python -m {module}`", "", *_first(parser), ""]
        lines += _table(parser, skip_session=False) + [""]
    for name, parser in rig_parsers().items():
        lines += [f"## rig {name}", "", f"`python -m rig {name}`: {parser.description or ''}", ""]
        lines += _table(parser, skip_session=False) + [""]
    return "\n".join(lines)


def _first(parser: argparse.ArgumentParser) -> list[str]:
    """The command's description, first paragraph."""
    text = (parser.description or "").strip().split("\n\n")[0]
    return [" ".join(text.split())] if text else []
