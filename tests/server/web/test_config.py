"""ServerConfig from defaults, VVCAST_* environment variables and command-line options: one rule for every option,
the command line first, errors that name the option as it was given, warnings, and docs/server.md's table."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from server.config import ConfigError, IceServer, ServerConfig, doc_table, from_env, load, parse_ice_servers, specs
from server.config.sources import OTHER_VARIABLES, unknown_variables
from server.web import serve_cli


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vvcast serve")
    serve_cli.configure(p)
    return p


def parse(argv: list[str], environ: dict[str, str] | None = None) -> ServerConfig:
    return serve_cli.config_from_args(parser().parse_args(argv), environ or {})


def warnings(argv: list[str], environ: dict[str, str]) -> tuple[str, ...]:
    return serve_cli.load_args(parser().parse_args(argv), environ).warnings


def error(argv: list[str], environ: dict[str, str] | None = None) -> str:
    with pytest.raises(ConfigError) as info:
        parse(argv, environ)
    return str(info.value)


def test_defaults_bind_loopback():
    c = ServerConfig()
    assert c.host == "127.0.0.1" and c.is_loopback and c.token is None and c.fps == 30 and c.codec == "vp8"
    assert c.predictor == "kalman" and c.ice_servers == () and c.bitrate_bounds_kbps == (300, 50_000)


def test_environment_then_command_line():
    env = {
        "VVCAST_TOKEN": "s3cret",
        "VVCAST_PORT": "9000",
        "VVCAST_FPS": "24",
        "VVCAST_CODEC": "h264",
        "VVCAST_LAT_MS": "60",
        "VVCAST_ASSET": "/data/a.glb",
        "VVCAST_LOOPBACK_ICE": "false",
        "VVCAST_ICE_SERVER": "stun:stun.example.org:3478, turn:alice:pw@turn.example.org:3478?transport=udp",
    }
    c = from_env(env)
    assert c.token == "s3cret" and c.port == 9000 and c.fps == 24 and c.codec == "h264" and c.lat_ms == 60
    assert c.asset == Path("/data/a.glb") and c.loopback_ice is False
    assert c.ice_servers == (
        IceServer(("stun:stun.example.org:3478",)),
        IceServer(("turn:turn.example.org:3478?transport=udp",), "alice", "pw"),
    )
    del env["VVCAST_ASSET"]  # the command line's paths are checked: this one does not exist
    c = parse(["--port", "9100", "--ice-server", "stun:other:1"], env)
    assert c.port == 9100 and c.token == "s3cret" and c.ice_servers == (IceServer(("stun:other:1",)),)
    assert c.ice_servers[0].to_json() == {"urls": ["stun:other:1"]}


def test_the_command_line_wins_over_a_bad_environment_value():
    assert parse(["--port", "9000"], {"VVCAST_PORT": "eighty"}).port == 9000
    assert parse(["--codec", "vp8", "--lat-ms", "40"], {"VVCAST_CODEC": "av1", "VVCAST_LAT_MS": "x"}).lat_ms == 40
    assert parse([], {"VVCAST_PORT": ""}).port == 8080  # an empty variable is unset


def test_ice_servers_as_json():
    servers = parse_ice_servers('[{"urls": ["turn:t:3478"], "username": "u", "credential": "c"}]')
    assert servers[0].to_json() == {"urls": ["turn:t:3478"], "username": "u", "credential": "c"}


def test_list_options_repeat_on_the_command_line():
    c = parse(["--ice-server", "stun:a:1", "--ice-server", "stun:b:2,stun:c:3"])
    assert [s.urls[0] for s in c.ice_servers] == ["stun:a:1", "stun:b:2", "stun:c:3"]
    c = parse(["--allowed-origins", "https://a.example", "--allowed-origins", "https://b.example,http://c:8"])
    assert c.allowed_origins == ("https://a.example", "https://b.example", "http://c:8")
    assert from_env({"VVCAST_ALLOWED_ORIGINS": "https://a.example, https://b.example"}).allowed_origins == (
        "https://a.example",
        "https://b.example",
    )


def test_the_old_ice_servers_variable_still_works_with_a_deprecation_warning():
    said = warnings([], {"VVCAST_ICE_SERVERS": "stun:old:1"})
    assert parse([], {"VVCAST_ICE_SERVERS": "stun:old:1"}).ice_servers == (IceServer(("stun:old:1",)),)
    assert said == ("VVCAST_ICE_SERVERS is deprecated: use VVCAST_ICE_SERVER",)
    both = {"VVCAST_ICE_SERVERS": "stun:old:1", "VVCAST_ICE_SERVER": "stun:new:1"}
    assert parse([], both).ice_servers == (IceServer(("stun:new:1",)),)
    assert warnings([], both) == (
        "VVCAST_ICE_SERVERS is deprecated: use VVCAST_ICE_SERVER (VVCAST_ICE_SERVERS is ignored, VVCAST_ICE_SERVER is "
        "set)",
    )


@pytest.mark.parametrize("word", ["true", "1", "yes", "on", "TRUE", "false", "0", "no", "off", "False"])
def test_booleans_both_ways(word):
    expected = word.lower() in ("true", "1", "yes", "on")
    for name in ("foveation", "pose_sync", "adapt"):
        var, flag = specs()[name].env, specs()[name].flag
        assert getattr(from_env({var: word}), name) is expected
        # the command line wins, both ways
        assert getattr(parse([flag], {var: word}), name) is True
        assert getattr(parse([flag.replace("--", "--no-", 1)], {var: word}), name) is False


def test_every_choice_is_accepted_from_the_environment_and_the_command_line():
    tried = 0
    for spec in specs().values():
        for choice in spec.choices:
            from_env({spec.env: choice})
            parse([spec.flag, choice])
            tried += 1
    assert tried >= 10
    assert from_env({"VVCAST_LOOPBACK_ICE": "auto"}).loopback_ice is None
    assert parse(["--loopback-ice", "on"]).loopback_ice is True
    assert from_env({"VVCAST_LOOPBACK_ICE": "off"}).loopback_ice is False


@pytest.mark.parametrize(
    ("env", "words"),
    [
        ({"VVCAST_PORT": "eighty"}, "VVCAST_PORT: 'eighty' is not a whole number"),
        ({"VVCAST_FPS": "0"}, "VVCAST_FPS: 0 is not in 1..240"),
        ({"VVCAST_FPS": "nan"}, "VVCAST_FPS: 'nan' is not a number"),
        ({"VVCAST_CODEC": "av1"}, "VVCAST_CODEC: 'av1' is not one of vp8, h264"),
        ({"VVCAST_CERT": "/x.pem"}, "VVCAST_CERT needs --key"),
        ({"VVCAST_ICE_SERVER": "http://x"}, "VVCAST_ICE_SERVER: 'http://x' is not a stun:"),
        ({"VVCAST_ICE_SERVERS": "[{"}, "VVCAST_ICE_SERVERS: not valid JSON"),
        ({"VVCAST_LOOPBACK_ICE": "maybe"}, "VVCAST_LOOPBACK_ICE: 'maybe' is not one of auto, on, off"),
        ({"VVCAST_FOVEATION": "maybe"}, "VVCAST_FOVEATION: 'maybe' is not a boolean"),
        (
            {"VVCAST_LAT_MIN_MS": "100", "VVCAST_LAT_MAX_MS": "50"},
            "VVCAST_LAT_MIN_MS 100 is above VVCAST_LAT_MAX_MS 50",
        ),
        ({"VVCAST_BITRATE_MIN_KBPS": "5000"}, "VVCAST_BITRATE_MIN_KBPS 5000 is above --bitrate-kbps 2500"),
        ({"VVCAST_FRAME_CACHE_MB": "-5"}, "VVCAST_FRAME_CACHE_MB: -5 must be >= 0"),
        ({"VVCAST_WIDTH": "641"}, "VVCAST_WIDTH: 641 must be an even number >= 16"),
        ({"VVCAST_ALLOWED_ORIGINS": "example.org"}, "VVCAST_ALLOWED_ORIGINS: 'example.org' is not an origin"),
        ({"VVCAST_IDLE_TIMEOUT_S": "0.5"}, "VVCAST_IDLE_TIMEOUT_S 0.5 must be longer than --ping-interval-s 1"),
    ],
)
def test_bad_environment_values_name_the_variable(env, words):
    with pytest.raises(ConfigError) as info:
        from_env(env)
    assert words in str(info.value)


@pytest.mark.parametrize(
    ("argv", "env", "words"),
    [
        (["--port", "70000"], {}, "--port: 70000 is not in 0..65535"),
        (["--port", "x"], {}, "--port: 'x' is not a whole number"),
        (["--lat-min-ms", "100", "--lat-max-ms", "50"], {}, "--lat-min-ms 100 is above --lat-max-ms 50"),
        (["--lat-max-ms", "50"], {"VVCAST_LAT_MIN_MS": "100"}, "VVCAST_LAT_MIN_MS 100 is above --lat-max-ms 50"),
        (["--bitrate-max-kbps", "1000"], {}, "--bitrate-max-kbps 1000 is below --bitrate-kbps 2500"),
        (["--key", __file__], {}, "--key needs --cert"),
        (["--cert", "/nonexistent.pem"], {}, "--cert: /nonexistent.pem: no such file"),
        (["--static-dir", "/nonexistent"], {}, "--static-dir: /nonexistent: no such directory"),
        (["--token", ""], {}, "--token: '' is empty"),
        (["--vfov-deg", "180"], {}, "--vfov-deg: 180 is not in [1, 180)"),
        (["--turn-ttl-s", "10"], {}, "--turn-ttl-s: 10 is not in 60..604800"),
        (["--predictor", "nope"], {}, "--predictor: 'nope' is not a predictor that runs live; choose from"),
        ([], {"VVCAST_PREDICTOR": "nope"}, "VVCAST_PREDICTOR: 'nope' is not a predictor that runs live"),
    ],
)
def test_bad_values_name_the_option_as_it_was_given(argv, env, words):
    assert words in error(argv, env)


def test_an_unknown_predictor_names_those_that_run_live():
    said = error(["--predictor", "nope"])
    live = said.split("choose from ")[1].split(", ")
    assert "kalman" in live and "cv" in live
    assert "autoreg" not in live  # it needs a training trace


def test_a_secret_is_never_shown_in_an_error():
    said = error([], {"VVCAST_TURN_SECRET": "short-secret"})
    assert "VVCAST_TURN_SECRET" in said and "16 characters" in said and "short-secret" not in said


def test_direct_construction_names_the_flag():
    with pytest.raises(ConfigError, match=r"^--port: 70000 is not in 0\.\.65535$"):
        ServerConfig(port=70000)
    with pytest.raises(ConfigError, match="--codec: 'av1' is not one of vp8, h264"):
        ServerConfig(codec="av1")


def test_unknown_variables_are_warned_about_with_the_closest_name():
    said = unknown_variables({"VVCAST_PROT": "9000", "VVCAST_FOVIATION": "0", "VVCAST_QQQQQQQQQQQQ": "1", "HOME": "/"})
    assert said == [
        "VVCAST_FOVIATION is not a vvcast serve option and is ignored (did you mean VVCAST_FOVEATION?)",
        "VVCAST_PROT is not a vvcast serve option and is ignored (did you mean VVCAST_PORT?)",
        "VVCAST_QQQQQQQQQQQQ is not a vvcast serve option and is ignored",
    ]
    assert unknown_variables({"VVCAST_DATA_DIR": "/data", "VVCAST_TEST_BACKEND": "egl", "VVCAST_PORT": "1"}) == []
    assert "did you mean VVCAST_PORT?" in warnings([], {"VVCAST_PROT": "9000"})[0]


def test_serving_beyond_loopback_without_a_token_is_warned_about():
    assert any("beyond loopback, without a token" in w for w in warnings(["--host", "0.0.0.0"], {}))
    assert warnings(["--host", "0.0.0.0", "--token", "t"], {}) == ()
    for host in ("127.0.0.1", "::1", "localhost"):
        assert warnings(["--host", host], {}) == ()


def test_help_says_the_real_defaults():
    text = " ".join(parser().format_help().split())
    assert "--bitrate-min-kbps KBPS lowest bitrate a session's quality controller may set, kbit/s (default: 300" in text
    assert "(default: 50000 (or the target, if higher)" in text
    assert "--foveation, --no-foveation" in text and "(default: true)" in text
    assert "--port N TCP port; 0 picks a free one (printed on start) (default: 8080; 0..65535)" in text
    for action in parser()._actions[1:]:
        assert "(default: " in action.help, action.option_strings


def test_docs_table_is_the_options_table(repo_root):
    doc = (repo_root / "docs" / "server.md").read_text()
    expected = doc_table.table()
    assert doc_table.in_doc(doc) == expected, (
        "docs/server.md's options table differs from server/config/server_config.py: run "
        "`python -m server.config.doc_table --write`, or paste:\n\n" + expected
    )


def test_every_variable_docker_sets_is_accepted(repo_root):
    """compose*.yaml, docker/entrypoint.sh and docker/k8s set VVCAST_* variables: each is a serve option's (or
    an alias), or read by another part of the image (the entrypoint, the TURN relay, the front door)."""
    files = [*repo_root.glob("compose*.yaml"), *(repo_root / "docker").rglob("*")]
    names = set()
    for path in files:
        if path.is_file() and path.suffix in ("", ".sh", ".yaml", ".yml", ".cfg", ".py"):
            names |= set(re.findall(r"\bVVCAST_[A-Z0-9_]*[A-Z0-9]\b", path.read_text(errors="replace")))
    assert {"VVCAST_TOKEN", "VVCAST_TLS", "VVCAST_TURN_PORT", "VVCAST_MAX_SESSIONS"} <= names
    assert unknown_variables(dict.fromkeys(names, "x")) == []
    serve_options = {s.env for s in specs().values()}
    assert not serve_options & set(OTHER_VARIABLES)


def test_load_tells_where_each_value_came_from():
    loaded = load({"port": "9000"}, {"VVCAST_FPS": "24"}, check_paths=False)
    assert (
        loaded.label("port") == "--port" and loaded.label("fps") == "VVCAST_FPS" and loaded.label("codec") == "--codec"
    )
