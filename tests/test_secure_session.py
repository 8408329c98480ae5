"""common.session with the config files of a secured network: the file's mode holds unless a
flag or SC_MODE says otherwise, and a file or a session zenoh refuses is a ValueError naming it
(a service exits 2 with one line)."""

from __future__ import annotations

import argparse
import json

import pytest

from common.session import SessionOptions, add_session_args, open_session, options_from_args, zenoh_config
from tests.conftest import free_port


def parse(argv: list[str], env: dict[str, str] | None = None) -> SessionOptions:
    parser = argparse.ArgumentParser()
    add_session_args(parser)
    return options_from_args(parser.parse_args(argv), env or {})


def mode(opts: SessionOptions) -> str:
    return json.loads(zenoh_config(opts).get_json("mode"))


def test_the_files_mode_holds_unless_a_flag_or_the_environment_sets_one(tmp_path):
    f = tmp_path / "client.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] } }')
    assert mode(parse(["--config", str(f)])) == "client"
    assert mode(parse(["--config", str(f), "--mode", "peer"])) == "peer"
    assert mode(parse(["--config", str(f)], {"SC_MODE": "router"})) == "router"
    assert mode(parse([])) == "peer"  # no file: peer, as before
    assert parse([]).mode is None and SessionOptions().mode is None


def test_a_file_zenoh_rejects_names_the_config_flag(tmp_path):
    f = tmp_path / "bad.json5"
    f.write_text("{ mode: 7 }")
    with pytest.raises(ValueError, match=f"config: {f}"):
        zenoh_config(SessionOptions(config_file=str(f)))


def test_a_client_with_no_router_is_a_value_error_naming_connect():
    ep = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(ValueError, match=f"connect: no zenoh session with {ep}"):
        open_session(SessionOptions(mode="client", connect=(ep,)))
