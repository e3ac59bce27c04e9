"""The images' entrypoints (docker/entrypoint.sh, docker/turn/entrypoint.sh), run here without Docker.

Real sh, openssl and python3; only `vvcast` and `turnserver` at the end of the chain are replaced by small
scripts on PATH that print what they were given, since these tests are about what the entrypoints hand over.
"""

from __future__ import annotations

import json
import os
import shutil
import ssl
import stat
import subprocess
from pathlib import Path

import pytest
from needs import require

from server.config import from_env
from server.stream.turn_credentials import session_ice_servers, turn_password

REPO = Path(__file__).resolve().parents[2]
ENTRYPOINT = REPO / "docker" / "entrypoint.sh"
TURN_ENTRYPOINT = REPO / "docker" / "turn" / "entrypoint.sh"


@pytest.fixture(autouse=True)
def _openssl() -> None:
    require(shutil.which("openssl"), "openssl")  # the entrypoints make certificates and secrets with it


ECHO_ENV = """#!/bin/sh
echo "ARGS=$*"
env | grep -E '^(VVCAST_[A-Z_]+)=' | sort
"""


def _tool(bin_dir: Path, name: str, text: str) -> None:
    path = bin_dir / name
    path.write_text(text)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)


@pytest.fixture
def box(tmp_path: Path):
    """A data dir, and a PATH whose `vvcast`/`turnserver` print their arguments and VVCAST_* environment."""
    data = tmp_path / "data"
    data.mkdir()
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _tool(bin_dir, "vvcast", ECHO_ENV)
    _tool(bin_dir, "turnserver", ECHO_ENV)
    base = {k: v for k, v in os.environ.items() if not k.startswith("VVCAST_")}
    base.update(
        PATH=f"{bin_dir}:{os.environ['PATH']}",
        VVCAST_DATA_DIR=str(data),
        VVCAST_PORT="18443",
        VVCAST_HEALTHZ_URL_FILE=str(tmp_path / "healthz-url"),
    )

    def run(script: Path, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["sh", str(script), *args], env={**base, **env}, capture_output=True, text=True, timeout=60
        )

    return data, run


def _env(stdout: str) -> dict[str, str]:
    return dict(line.split("=", 1) for line in stdout.splitlines() if "=" in line)


def test_first_start_makes_a_certificate_and_a_token_and_logs_the_token_once(box) -> None:
    data, run = box
    first = run(ENTRYPOINT)
    assert first.returncode == 0, first.stderr
    env = _env(first.stdout)
    assert env["ARGS"] == "serve"
    assert (data / "assets").is_dir() and (data / "traces").is_dir()
    token = env["VVCAST_TOKEN"]
    assert len(token) >= 24 and (data / "token").read_text().strip() == token
    assert oct((data / "token").stat().st_mode & 0o777) == "0o600"
    # the log says where the token is, never the token itself (logs are shipped and kept)
    assert token not in first.stderr and token not in first.stdout.replace(f"VVCAST_TOKEN={token}", "")
    assert f"token: generated one, kept in {data}/token" in first.stderr
    assert f"docker compose exec vvcast cat {data}/token" in first.stderr
    assert "https://localhost:18443/?token=TOKEN" in first.stderr
    assert env["VVCAST_CERT"] == str(data / "tls" / "cert.pem") and env["VVCAST_KEY"] == str(data / "tls/key.pem")
    assert oct((data / "tls" / "key.pem").stat().st_mode & 0o777) == "0o600"
    # a certificate Python's TLS accepts as a trust anchor for 127.0.0.1 and localhost
    context = ssl.create_default_context(cafile=env["VVCAST_CERT"])
    context.load_cert_chain(env["VVCAST_CERT"], env["VVCAST_KEY"])
    text = subprocess.run(
        ["openssl", "x509", "-in", env["VVCAST_CERT"], "-noout", "-text"], capture_output=True, text=True, check=True
    ).stdout
    assert "DNS:localhost" in text and "IP Address:127.0.0.1" in text
    assert (data.parent / "healthz-url").read_text().strip() == "https://127.0.0.1:18443/healthz"

    cert_pem = (data / "tls" / "cert.pem").read_text()
    second = run(ENTRYPOINT, "--fps", "60")
    assert second.returncode == 0, second.stderr
    assert _env(second.stdout)["VVCAST_TOKEN"] == token
    assert _env(second.stdout)["ARGS"] == "serve --fps 60"
    assert token not in second.stderr and "using the one generated on first start" in second.stderr
    assert f"docker compose exec vvcast cat {data}/token" in second.stderr
    assert "using the certificate made earlier" in second.stderr
    assert (data / "tls" / "cert.pem").read_text() == cert_pem


def test_extra_certificate_names(box) -> None:
    data, run = box
    out = run(ENTRYPOINT, VVCAST_TLS_NAMES="vr.example.org,203.0.113.7,,2001:db8::1")
    assert out.returncode == 0, out.stderr
    text = subprocess.run(
        ["openssl", "x509", "-in", str(data / "tls" / "cert.pem"), "-noout", "-text"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "DNS:vr.example.org" in text and "IP Address:203.0.113.7" in text and "2001:DB8" in text.upper()


def test_a_given_token_and_mounted_certificate_are_used_as_they_are(box, tmp_path: Path) -> None:
    data, run = box
    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    subprocess.run(
        [
            "openssl",
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "1",
            "-subj",
            "/CN=x",
            "-keyout",
            str(key),
            "-out",
            str(cert),
        ],
        capture_output=True,
        check=True,
    )
    out = run(ENTRYPOINT, VVCAST_TOKEN="my-token", VVCAST_CERT=str(cert), VVCAST_KEY=str(key))
    assert out.returncode == 0, out.stderr
    env = _env(out.stdout)
    assert (env["VVCAST_TOKEN"], env["VVCAST_CERT"], env["VVCAST_KEY"]) == ("my-token", str(cert), str(key))
    assert not (data / "token").exists() and not (data / "tls").exists()
    assert "my-token" not in out.stderr


@pytest.mark.parametrize(
    ("env", "message"),
    [
        (
            {"VVCAST_CERT": "/nonexistent/cert.pem", "VVCAST_KEY": "/nonexistent/key.pem"},
            "VVCAST_CERT=/nonexistent/cert.pem: no such readable file",
        ),
        ({"VVCAST_CERT": "/etc/hostname"}, "set both VVCAST_CERT and VVCAST_KEY, or neither"),
        ({"VVCAST_TLS": "maybe"}, "VVCAST_TLS=maybe: expected auto or off"),
        ({"VVCAST_DATA_DIR": "/nonexistent/data"}, "data dir /nonexistent/data is missing or not writable"),
    ],
)
def test_bad_configuration_is_refused_with_the_reason(box, env: dict[str, str], message: str) -> None:
    _, run = box
    out = run(ENTRYPOINT, **env)
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert "ARGS=" not in out.stdout


def test_tls_off_serves_plain_http(box) -> None:
    data, run = box
    out = run(ENTRYPOINT, VVCAST_TLS="off", VVCAST_CERT="/x", VVCAST_KEY="/y")
    assert out.returncode == 0, out.stderr
    env = _env(out.stdout)
    assert "VVCAST_CERT" not in env and "VVCAST_KEY" not in env and not (data / "tls").exists()
    assert "http://localhost:18443/?token=" in out.stderr


def test_other_commands_run_as_they_are(box) -> None:
    data, run = box
    out = run(ENTRYPOINT, "sh", "-c", "echo hello")
    assert out.returncode == 0 and out.stdout.strip() == "hello"
    assert not (data / "token").exists()


def _turn_env(tmp: Path, **extra: str) -> dict[str, str]:
    return {
        "VVCAST_TURN_SECRET_FILE": str(tmp / "turn-secret" / "secret"),
        "VVCAST_TURN_CONFIG_FILE": str(tmp / "turnserver.conf"),
        "VVCAST_TURN_PORT": "13478",
        **extra,
    }


def _conf(path: Path) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        if line and not line.startswith("#"):
            key, _, value = line.partition("=")
            out.setdefault(key, []).append(value)
    return out


@pytest.mark.parametrize("first", ["turn", "vvcast"])
def test_the_turn_secret_is_shared_through_its_own_volume_and_never_on_a_command_line(
    box, tmp_path: Path, first: str
) -> None:
    """Whichever service starts first makes the secret; the other uses it. coturn gets it in a 0600 config file
    (`turnserver -c FILE`), the server as a file to mint per-session credentials from: never as an argument."""
    (tmp_path / "turn-secret").mkdir()
    data, run = box
    env = _turn_env(tmp_path)
    urls = "turn:vr.example.org:13478?transport=udp,turn:vr.example.org:13478?transport=tcp"
    order = [("turn", TURN_ENTRYPOINT, env), ("vvcast", ENTRYPOINT, {**env, "VVCAST_TURN_URLS": urls})]
    if first == "vvcast":
        order.reverse()
    out = {name: run(script, **e) for name, script, e in order}
    for name, result in out.items():
        assert result.returncode == 0, f"{name}: {result.stderr}"
    secret_file = tmp_path / "turn-secret" / "secret"
    secret = secret_file.read_text().strip()
    assert len(secret) == 48 and oct(secret_file.stat().st_mode & 0o777) == "0o600"
    assert list((tmp_path / "turn-secret").iterdir()) == [secret_file]  # the volume holds the secret only

    # coturn: `-c FILE` and nothing else; the file is 0600 and holds the secret and the hardening
    conf_file = tmp_path / "turnserver.conf"
    assert _env(out["turn"].stdout)["ARGS"] == f"-c {conf_file}"
    assert oct(conf_file.stat().st_mode & 0o777) == "0o600"
    conf = _conf(conf_file)
    assert conf["static-auth-secret"] == [secret] and "use-auth-secret" in conf and "lt-cred-mech" not in conf
    for flag in ("no-cli", "no-tcp-relay", "no-multicast-peers", "fingerprint", "no-software-attribute"):
        assert flag in conf, flag
    assert conf["listening-port"] == ["13478"] and conf["stale-nonce"] == ["600"]
    assert conf["user-quota"] == ["10"] and conf["total-quota"] == ["100"] and "allow-loopback-peers" not in conf
    denied = conf["denied-peer-ip"]
    assert "0.0.0.0-255.255.255.255" in denied and "169.254.0.0-169.254.255.255" in denied
    assert "::ffff:0:0-::ffff:ffff:ffff" in denied and "external-ip" not in conf

    # the server: the URLs without credentials, and the file to mint them from
    server_env = _env(out["vvcast"].stdout)
    assert json.loads(server_env["VVCAST_ICE_SERVER"]) == [{"urls": urls.split(",")}]
    assert server_env["VVCAST_TURN_SECRET_FILE"] == str(secret_file)
    for result in out.values():
        assert secret not in result.stdout.replace(f"static-auth-secret={secret}", "") + result.stderr
    config = from_env(server_env)  # what `vvcast serve` will make of it
    (server,) = session_ice_servers(config, "0123abcd", now_s=1_700_000_000)
    assert server.urls == tuple(urls.split(",")) and server.username == "1700003600:0123abcd"
    assert server.credential == turn_password(secret.encode(), "1700003600:0123abcd")

    given = run(ENTRYPOINT, **{**env, "VVCAST_TURN_URLS": urls, "VVCAST_ICE_SERVERS": "stun:stun.example.org:3478"})
    assert _env(given.stdout)["VVCAST_ICE_SERVERS"] == "stun:stun.example.org:3478"


def test_the_server_entrypoint_refuses_a_turn_secret_dir_it_cannot_write(box, tmp_path: Path) -> None:
    _, run = box
    env = _turn_env(tmp_path, VVCAST_TURN_URLS="turn:h:3478")
    out = run(ENTRYPOINT, **env)
    assert out.returncode == 2 and f"TURN secret dir {tmp_path}/turn-secret is missing" in out.stderr


def test_turn_entrypoint_refuses_bad_settings(box, tmp_path: Path) -> None:
    _, run = box
    env = _turn_env(tmp_path)
    out = run(TURN_ENTRYPOINT, **{**env, "VVCAST_TURN_PORT": "34x78"})
    assert out.returncode == 2 and "VVCAST_TURN_PORT='34x78': expected a whole number" in out.stderr
    assert not (tmp_path / "turnserver.conf").exists()
    out = run(TURN_ENTRYPOINT, **{**env, "VVCAST_TURN_PASSWORD": "pw"})
    assert out.returncode == 2 and "VVCAST_TURN_USER/VVCAST_TURN_PASSWORD are gone" in out.stderr
    out = run(TURN_ENTRYPOINT, **{**env, "VVCAST_TURN_PEERS": "everyone"})
    assert out.returncode == 2 and "VVCAST_TURN_PEERS='everyone'" in out.stderr
    out = run(TURN_ENTRYPOINT, **{**env, "VVCAST_TURN_ALLOWED_PEER_IPS": "10.0.0.5, nope"})
    assert out.returncode == 2 and "VVCAST_TURN_ALLOWED_PEER_IPS: 'nope' is not an IP address" in out.stderr
    out = run(
        TURN_ENTRYPOINT,
        **{**env, "VVCAST_TURN_EXTERNAL_IP": "203.0.113.7", "VVCAST_TURN_ALLOWED_PEER_IPS": "10.0.0.5,fd00::/64"},
    )
    assert out.returncode == 0, out.stderr
    conf = _conf(tmp_path / "turnserver.conf")
    assert conf["external-ip"] == ["203.0.113.7"]
    assert conf["allowed-peer-ip"] == ["10.0.0.5", "fd00::-fd00::ffff:ffff:ffff:ffff"]
