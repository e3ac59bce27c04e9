"""ServerConfig from defaults, VVCAST_* environment variables and command-line options, and its errors."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from server.config import ConfigError, IceServer, ServerConfig, from_env, parse_ice_servers
from server.web import serve_cli


def parse(argv, environ=None):
    parser = argparse.ArgumentParser()
    serve_cli.configure(parser)
    return serve_cli.config_from_args(parser.parse_args(argv), environ or {})


def test_defaults_bind_loopback():
    c = ServerConfig()
    assert c.host == "127.0.0.1" and c.is_loopback and c.token is None and c.fps == 30 and c.codec == "vp8"
    assert c.predictor == "kalman" and c.ice_servers == ()


def test_environment_then_command_line():
    env = {
        "VVCAST_TOKEN": "s3cret",
        "VVCAST_PORT": "9000",
        "VVCAST_FPS": "24",
        "VVCAST_CODEC": "h264",
        "VVCAST_LAT_MS": "60",
        "VVCAST_ASSET": "/data/a.glb",
        "VVCAST_LOOPBACK_ICE": "false",
        "VVCAST_ICE_SERVERS": "stun:stun.example.org:3478, turn:alice:pw@turn.example.org:3478?transport=udp",
    }
    c = from_env(env)
    assert c.token == "s3cret" and c.port == 9000 and c.fps == 24 and c.codec == "h264" and c.lat_ms == 60
    assert c.asset == Path("/data/a.glb") and c.loopback_ice is False
    assert c.ice_servers == (
        IceServer(("stun:stun.example.org:3478",)),
        IceServer(("turn:turn.example.org:3478?transport=udp",), "alice", "pw"),
    )
    c = parse(["--port", "9100", "--ice-server", "stun:other:1"], env)
    assert c.port == 9100 and c.token == "s3cret" and c.ice_servers == (IceServer(("stun:other:1",)),)
    assert c.ice_servers[0].to_json() == {"urls": ["stun:other:1"]}


def test_ice_servers_as_json():
    servers = parse_ice_servers('[{"urls": ["turn:t:3478"], "username": "u", "credential": "c"}]')
    assert servers[0].to_json() == {"urls": ["turn:t:3478"], "username": "u", "credential": "c"}


@pytest.mark.parametrize(
    ("env", "words"),
    [
        ({"VVCAST_PORT": "eighty"}, "VVCAST_PORT: 'eighty' is not a valid int"),
        ({"VVCAST_FPS": "0"}, "fps: 0.0 is not in 1..240"),
        ({"VVCAST_CODEC": "av1"}, "codec: 'av1'"),
        ({"VVCAST_CERT": "/x.pem"}, "cert/key"),
        ({"VVCAST_ICE_SERVERS": "http://x"}, "not a stun:"),
        ({"VVCAST_ICE_SERVERS": "[{"}, "not valid JSON"),
        ({"VVCAST_LOOPBACK_ICE": "maybe"}, "not a boolean"),
        ({"VVCAST_LAT_MIN_MS": "100", "VVCAST_LAT_MAX_MS": "50"}, "lat_min_ms"),
        ({"VVCAST_BITRATE_MIN_KBPS": "5000"}, "bitrate"),
        ({"VVCAST_FRAME_CACHE_MB": "-5"}, "frame_cache_mb: -5.0 must be a number >= 0"),
    ],
)
def test_bad_values_name_the_option(env, words):
    with pytest.raises(ConfigError, match=None) as info:
        from_env(env)
    assert words in str(info.value)


def test_every_option_has_an_environment_variable_documented(repo_root):
    doc = (repo_root / "docs" / "server.md").read_text()
    from server.config import env_name, option_names

    missing = [env_name(n) for n in option_names() if env_name(n) not in doc]
    assert not missing, f"docs/server.md does not document {missing}"
