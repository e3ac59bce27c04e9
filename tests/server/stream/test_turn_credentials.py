"""Time-limited TURN credentials (server/stream/turn_credentials.py), their configuration, and the welcome that
hands them out: the TURN REST scheme coturn implements (username = EXPIRY:SESSION, password =
base64(HMAC-SHA1(secret, username)))."""

from __future__ import annotations

import argparse
import asyncio
import base64
import logging
import secrets
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from needs import require
from server_testkit import Peer, running_server

from server.config import ConfigError, IceServer, ServerConfig, from_env
from server.stream.turn_credentials import mint, needs_credential, session_ice_servers, turn_password
from server.web import serve_cli

SECRET = b"north-wind-secret-1234"
TURN = IceServer(("turn:turn.example.org:3478?transport=udp", "turn:turn.example.org:3478?transport=tcp"))
STUN = IceServer(("stun:stun.example.org:3478",))
STATIC = IceServer(("turn:other.example.org:3478",), "alice", "pw")


def test_password_is_base64_of_hmac_sha1_of_the_username_keyed_with_the_secret():
    # computed by hand: printf '%s' '1700000000:0123abcd' | openssl dgst -sha1 -hmac north-wind-secret-1234
    #   -binary | base64
    assert turn_password(SECRET, "1700000000:0123abcd") == "v564oTauDSXpI5srBGNB+4K6Pvo="


def test_password_matches_openssl_for_random_secrets():
    require(shutil.which("openssl"), "openssl")
    for _ in range(3):
        secret, username = secrets.token_hex(24), f"{int(time.time()) + 3600}:{secrets.token_hex(4)}"
        out = subprocess.run(
            ["openssl", "dgst", "-sha1", "-hmac", secret, "-binary"], input=username.encode(), capture_output=True
        )
        assert turn_password(secret.encode(), username) == base64.b64encode(out.stdout).decode()


def test_mint_names_the_expiry_and_the_session():
    username, password = mint(SECRET, "0123abcd", 3600, now_s=1_699_996_400.7)
    assert username == "1700000000:0123abcd" and password == "v564oTauDSXpI5srBGNB+4K6Pvo="
    now_user, _ = mint(SECRET, "s", 60)
    assert abs(int(now_user.split(":")[0]) - (time.time() + 60)) <= 2
    with pytest.raises(ValueError, match="no ':'"):
        mint(SECRET, "a:b", 60)


def _config(**changes) -> ServerConfig:
    return ServerConfig(ice_servers=(STUN, TURN, STATIC), turn_secret=SECRET.decode(), **changes)


def test_each_session_gets_its_own_credential_for_the_turn_entries_without_one():
    config = _config(turn_ttl_s=600)
    a = session_ice_servers(config, "aaaa0001", now_s=1_700_000_000)
    b = session_ice_servers(config, "bbbb0002", now_s=1_700_000_000)
    assert a[0] == STUN and a[2] == STATIC  # STUN and statically configured TURN: as they are
    assert a[1].urls == TURN.urls and a[1].username == "1700000600:aaaa0001"
    assert a[1].credential == turn_password(SECRET, "1700000600:aaaa0001")
    assert b[1].username == "1700000600:bbbb0002" and b[1].credential != a[1].credential
    assert needs_credential(TURN) and not needs_credential(STUN) and not needs_credential(STATIC)
    assert session_ice_servers(ServerConfig(ice_servers=(STUN,)), "x") == (STUN,)


def test_the_secret_file_is_read_for_each_session(tmp_path: Path):
    secret_file = tmp_path / "secret"
    secret_file.write_text(SECRET.decode() + "\n")
    config = ServerConfig(ice_servers=(TURN,), turn_secret_file=secret_file)
    (first,) = session_ice_servers(config, "s1", now_s=0)
    assert first.credential == turn_password(SECRET, first.username)
    secret_file.write_text("a-rotated-secret-0000")  # picked up without a restart
    (second,) = session_ice_servers(config, "s1", now_s=0)
    assert second.credential == turn_password(b"a-rotated-secret-0000", second.username)


def test_without_a_usable_secret_the_turn_entries_are_left_out_and_the_session_goes_on(tmp_path, caplog):
    secret_file = tmp_path / "secret"
    secret_file.write_text(SECRET.decode())
    config = ServerConfig(ice_servers=(STUN, TURN, STATIC), turn_secret_file=secret_file)
    secret_file.unlink()
    with caplog.at_level(logging.WARNING, logger="vvcast.turn"):
        assert session_ice_servers(config, "s2") == (STUN, STATIC)
        assert session_ice_servers(ServerConfig(ice_servers=(TURN,)), "s3") == ()
    assert "TURN left out of welcome, no secret" in caplog.text and "no turn secret" in caplog.text


def test_configuration_from_the_environment_and_its_errors(tmp_path: Path):
    secret_file = tmp_path / "secret"
    secret_file.write_text("x" * 48)
    c = from_env({"VVCAST_TURN_SECRET_FILE": str(secret_file), "VVCAST_TURN_TTL_S": "7200"})
    assert c.turn_secret_file == secret_file and c.turn_ttl_s == 7200 and c.turn_secret is None
    c = from_env({"VVCAST_TURN_SECRET": "s" * 20})
    assert c.turn_secret == "s" * 20 and "s" * 20 not in repr(c)  # never in a logged config
    assert ServerConfig().turn_ttl_s == 3600
    for env, words in [
        ({"VVCAST_TURN_SECRET": "x" * 20, "VVCAST_TURN_SECRET_FILE": str(secret_file)}, "not both"),
        ({"VVCAST_TURN_SECRET": "short"}, "at least 16 characters"),
        ({"VVCAST_TURN_SECRET_FILE": str(tmp_path / "missing")}, "missing cannot be read: No such file"),
        ({"VVCAST_TURN_TTL_S": "10"}, "VVCAST_TURN_TTL_S: 10 is not in 60..604800"),
    ]:
        with pytest.raises(ConfigError) as info:
            from_env(env)
        assert words in str(info.value), env


def test_the_secret_file_and_ttl_are_options_but_the_secret_itself_is_not(tmp_path: Path):
    secret_file = tmp_path / "secret"
    secret_file.write_text("x" * 48)
    parser = argparse.ArgumentParser()
    serve_cli.configure(parser)
    args = parser.parse_args(["--turn-secret-file", str(secret_file), "--turn-ttl-s", "900"])
    c = serve_cli.config_from_args(args, {})
    assert c.turn_secret_file == secret_file and c.turn_ttl_s == 900
    assert "turn_secret" not in vars(args)  # no option takes the secret itself


def test_welcome_hands_out_a_credential_minted_for_the_session(tmp_path: Path):
    secret_file = tmp_path / "secret"
    secret_file.write_text(SECRET.decode())
    config = ServerConfig(ice_servers=(TURN,), turn_secret_file=secret_file, turn_ttl_s=900)

    async def body():
        async with running_server(config) as (url, _):
            peers = [Peer(url), Peer(url)]
            try:
                welcomes = []
                for peer in peers:
                    await peer.connect()
                    welcomes.append(await peer.hello(width=160, height=120))
                return welcomes
            finally:
                for peer in peers:
                    await peer.close()

    started = time.time()
    welcomes = asyncio.run(body())
    users = []
    for welcome in welcomes:
        (entry,) = welcome["ice_servers"]
        assert entry["urls"] == list(TURN.urls)
        expiry, _, session = entry["username"].partition(":")
        assert session == welcome["session"] and started + 900 - 2 <= int(expiry) <= time.time() + 900
        assert entry["credential"] == turn_password(SECRET, entry["username"])
        users.append(entry["username"])
    assert users[0] != users[1]
