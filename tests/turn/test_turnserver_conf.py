"""docker/turn/turnserver_conf.py without coturn: the ranges it denies, the peers it allows, the host addresses it
finds, and the secret and config files it writes."""

from __future__ import annotations

import importlib.util
import ipaddress
import os
import sys
import threading
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("turnserver_conf", REPO / "docker" / "turn" / "turnserver_conf.py")
assert _spec is not None and _spec.loader is not None
tc = importlib.util.module_from_spec(_spec)
sys.modules["turnserver_conf"] = tc
_spec.loader.exec_module(tc)

SECRET = "s" * 48


def _conf(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            key, _, value = line.partition("=")
            out.setdefault(key, []).append(value)
    return out


def _covered(ranges: list[str], address: str) -> bool:
    addr = ipaddress.ip_address(address)
    for r in ranges:
        first, _, last = r.partition("-")
        lo, hi = ipaddress.ip_address(first), ipaddress.ip_address(last or first)
        if lo.version == addr.version and lo <= addr <= hi:
            return True
    return False


@pytest.mark.parametrize(
    "network",
    ["0.0.0.0/8", "10.0.0.0/8", "172.16.0.0/12", "192.168.0.0/16", "169.254.0.0/16", "100.64.0.0/10", "127.0.0.0/8"]
    + ["224.0.0.0/4", "::1/128", "fc00::/7", "fe80::/10", "ff00::/8", "::ffff:0:0/96"],
)
def test_the_special_purpose_ranges_are_denied_in_both_policies(network: str) -> None:
    net = ipaddress.ip_network(network)
    for policy in ("server", "public"):
        denied = _conf(tc.TurnSettings(secret=SECRET, peer_policy=policy).render())["denied-peer-ip"]
        first = net.network_address if int(net.network_address) else net.network_address + 1  # see below
        for address in {first, net.broadcast_address, net.network_address + net.num_addresses // 2}:
            assert _covered(denied, str(address)), (policy, network, address)


def test_ipv4_mapped_forms_of_the_ipv4_ranges_are_denied() -> None:
    denied = _conf(tc.TurnSettings(secret=SECRET, peer_policy="public").render())["denied-peer-ip"]
    for v4 in ("127.0.0.1", "10.0.0.1", "169.254.169.254", "192.168.1.1", "100.100.100.200", "8.8.8.8"):
        assert _covered(denied, f"::ffff:{v4}"), v4
    for v6 in ("64:ff9b::a9fe:a9fe", "fd00:ec2::254", "::127.0.0.1", "2002:a9fe:a9fe::1"):
        assert _covered(denied, v6), v6


def test_no_special_range_starts_at_the_zero_address() -> None:
    """coturn 4.6.1 reads a range from 0.0.0.0 or :: as 'from anything' whatever the family (seen: 8.8.8.8
    refused by '::-::ffff:ffff'), so such a range would deny every peer: they start one above (coturn refuses
    0.0.0.0 and :: itself). Only the default policy's deny-everything lines start there, on purpose."""
    public = _conf(tc.TurnSettings(secret=SECRET, peer_policy="public").render())["denied-peer-ip"]
    assert not [r for r in public if int(ipaddress.ip_address(r.split("-")[0])) == 0], public
    server = _conf(tc.TurnSettings(secret=SECRET).render())["denied-peer-ip"]
    assert set(server) - set(public) == set(tc.EVERY_PEER)


def test_the_render_servers_addresses_are_the_allowed_peers() -> None:
    s = tc.TurnSettings.from_env(SECRET, {"VVCAST_TURN_ALLOWED_PEER_IPS": "192.0.2.7, 10.1.0.0/16, fd00::1-fd00::9"})
    conf = _conf(s.render())
    assert conf["allowed-peer-ip"] == ["192.0.2.7", "10.1.0.0-10.1.255.255", "fd00::1-fd00::9"]
    assert "allow-loopback-peers" not in conf  # coturn's own loopback guard stays on
    assert tc.TurnSettings.from_env(SECRET, {"VVCAST_TURN_ALLOWED_PEER_IPS": "none"}).allowed_peers == []
    loopback = tc.TurnSettings.from_env(SECRET, {"VVCAST_TURN_ALLOWED_PEER_IPS": "127.0.0.2"})
    assert "allow-loopback-peers" in _conf(loopback.render())  # tests only: the denied ranges keep 127/8 out
    for bad in ("10.0.0.9-10.0.0.1", "fd00::1-10.0.0.1", "example.org"):
        with pytest.raises(tc.ConfError, match="VVCAST_TURN_ALLOWED_PEER_IPS"):
            tc.TurnSettings.from_env(SECRET, {"VVCAST_TURN_ALLOWED_PEER_IPS": bad})


def test_auto_finds_the_default_route_interfaces_addresses(tmp_path: Path) -> None:
    """/proc/net as on a cloud VM: eth7 has the default routes (10.0.0.5/24, 2001:db8::5), docker7 a bridge."""
    (tmp_path / "route").write_text(
        "Iface\tDestination\tGateway \tFlags\tRefCnt\tUse\tMetric\tMask\t\tMTU\tWindow\tIRTT\n"
        "eth7\t00000000\t0100000A\t0003\t0\t0\t0\t00000000\t0\t0\t0\n"
        "eth7\t0000000A\t00000000\t0001\t0\t0\t0\t00FFFFFF\t0\t0\t0\n"
        "docker7\t000011AC\t00000000\t0001\t0\t0\t0\t0000FFFF\t0\t0\t0\n"
    )
    (tmp_path / "fib_trie").write_text(
        "Local:\n  +-- 0.0.0.0/0 3 0 5\n     +-- 10.0.0.0/24 2 0 2\n        |-- 10.0.0.5\n           /32 host LOCAL\n"
        "        |-- 10.0.0.255\n           /32 link BROADCAST\n     |-- 127.0.0.1\n        /32 host LOCAL\n"
        "     |-- 172.17.0.1\n        /32 host LOCAL\n"
    )
    (tmp_path / "if_inet6").write_text(
        "20010db8000000000000000000000005 02 40 00 80     eth7\n"
        "fe800000000000000000000000000005 02 40 20 80     eth7\n"
        "00000000000000000000000000000001 01 80 10 80       lo\n"
        "fd000000000000000000000000000017 03 40 00 80  docker7\n"
    )
    (tmp_path / "ipv6_route").write_text(
        "00000000000000000000000000000000 00 00000000000000000000000000000000 00 20010db8000000000000000000000001"
        " 00000400 00000003 00000000 00000003     eth7\n"
    )
    assert tc.host_addresses(tmp_path) == ["10.0.0.5", "2001:db8::5"]
    s = tc.TurnSettings.from_env(SECRET, {}, proc=tmp_path)
    assert s.allowed_peers == ["10.0.0.5", "2001:db8::5"] and s.peer_policy == "server"


def test_settings_are_checked() -> None:
    for env, words in [
        ({"VVCAST_TURN_PORT": "0"}, "VVCAST_TURN_PORT='0'"),
        ({"VVCAST_TURN_MIN_PORT": "50000", "VVCAST_TURN_MAX_PORT": "49000"}, "VVCAST_TURN_MIN_PORT 50000 >"),
        ({"VVCAST_TURN_REALM": "a b"}, "VVCAST_TURN_REALM"),
        ({"VVCAST_TURN_EXTERNAL_IP": "203.0.113.7/x"}, "VVCAST_TURN_EXTERNAL_IP"),
        ({"VVCAST_TURN_LISTEN_IPS": "localhost"}, "VVCAST_TURN_LISTEN_IPS: 'localhost'"),
        ({"VVCAST_TURN_USER_QUOTA": "-1"}, "VVCAST_TURN_USER_QUOTA"),
    ]:
        with pytest.raises(tc.ConfError, match=None) as info:
            tc.TurnSettings.from_env(SECRET, {"VVCAST_TURN_ALLOWED_PEER_IPS": "none", **env})
        assert words in str(info.value), env
    unlimited = tc.TurnSettings.from_env(SECRET, {"VVCAST_TURN_MAX_BPS": "0", "VVCAST_TURN_ALLOWED_PEER_IPS": "none"})
    conf = _conf(unlimited.render())
    assert "max-bps" not in conf  # 0: no bandwidth limit


def test_the_secret_is_made_once_with_mode_0600_even_when_two_race(tmp_path: Path) -> None:
    path = tmp_path / "turn-secret" / "secret"
    results: list[str] = []
    threads = [threading.Thread(target=lambda: results.append(tc.read_or_create_secret(path))) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(results)) == 1 and len(results[0]) == 48
    assert oct(path.stat().st_mode & 0o777) == "0o600" and os.listdir(path.parent) == ["secret"]
    path.write_text("short\n")
    with pytest.raises(tc.ConfError, match="at least 16"):
        tc.read_or_create_secret(path)


def test_the_config_file_is_written_with_mode_0600(tmp_path: Path) -> None:
    out = tmp_path / "turnserver.conf"
    out.write_text("old")
    out.chmod(0o644)
    tc.write_private(out, "static-auth-secret=x\n")
    assert out.read_text() == "static-auth-secret=x\n" and oct(out.stat().st_mode & 0o777) == "0o600"


def test_a_secret_from_the_environment_is_used_as_it_is(tmp_path, monkeypatch):
    """Kubernetes hands both the render pods and coturn the same Secret as VVCAST_TURN_SECRET: coturn must use it,
    not make a file of its own (the credentials would not match)."""
    monkeypatch.setenv("VVCAST_TURN_SECRET", "k8s-secret-0123456789abcdef")
    monkeypatch.setenv("VVCAST_TURN_SECRET_FILE", str(tmp_path / "never" / "secret"))
    monkeypatch.setenv("VVCAST_TURN_ALLOWED_PEER_IPS", "192.0.2.10")
    out = tmp_path / "turnserver.conf"
    assert tc.main(["--out", str(out)]) == 0
    assert "static-auth-secret=k8s-secret-0123456789abcdef" in out.read_text()
    assert not (tmp_path / "never").exists()
