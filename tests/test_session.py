"""The shared session flags and environment variables turn into the right zenoh.Config."""

from __future__ import annotations

import argparse
import json

import pytest

from common.session import SessionOptions, add_session_args, options_from_args, zenoh_config


def parse(argv: list[str], env: dict[str, str] | None = None) -> SessionOptions:
    parser = argparse.ArgumentParser()
    add_session_args(parser)
    return options_from_args(parser.parse_args(argv), env or {})


def cfg(opts: SessionOptions, path: str):
    return json.loads(zenoh_config(opts).get_json(path))


def test_defaults_are_peer_default_rig_and_multicast_off():
    opts = parse([])
    assert opts == SessionOptions()
    assert cfg(opts, "mode") == "peer"
    assert cfg(opts, "scouting/multicast/enabled") is False


def test_flags_set_mode_endpoints_and_rig():
    opts = parse(
        [
            "--rig",
            "lab2",
            "--mode",
            "client",
            "--connect",
            "tcp/10.0.0.5:7447",
            "--connect",
            "tcp/10.0.0.6:7447",
            "--listen",
            "tcp/127.0.0.1:7500",
            "--multicast",
        ]
    )
    assert opts.rig == "lab2"
    assert cfg(opts, "mode") == "client"
    assert cfg(opts, "connect/endpoints") == ["tcp/10.0.0.5:7447", "tcp/10.0.0.6:7447"]
    assert cfg(opts, "listen/endpoints") == ["tcp/127.0.0.1:7500"]
    assert cfg(opts, "scouting/multicast/enabled") is True


def test_environment_variables_apply_and_flags_win():
    env = {
        "SC_RIG": "envrig",
        "SC_MODE": "router",
        "SC_CONNECT": "tcp/127.0.0.1:1, tcp/127.0.0.1:2",
        "SC_MULTICAST": "1",
    }
    opts = parse([], env)
    assert (opts.rig, opts.mode, opts.connect, opts.multicast) == (
        "envrig",
        "router",
        ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2"),
        True,
    )
    assert parse(["--rig", "flag", "--mode", "peer"], env).rig == "flag"
    assert parse(["--mode", "peer"], env).mode == "peer"


def test_config_file_is_loaded_and_flags_apply_on_top(tmp_path):
    f = tmp_path / "zenoh.json5"
    f.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] }, transport: { unicast: { max_sessions: 77 } } }'
    )
    opts = parse(["--config", str(f), "--mode", "peer"])
    assert cfg(opts, "mode") == "peer"
    assert cfg(opts, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    assert cfg(opts, "transport/unicast/max_sessions") == 77


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"rig": "has/slash"}, "rig"),
        ({"mode": "broker"}, "mode"),
        ({"connect": ("127.0.0.1:7447",)}, "connect"),
        ({"config_file": "/nonexistent/zenoh.json5"}, "config"),
    ],
)
def test_bad_options_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        zenoh_config(SessionOptions(**kwargs))
