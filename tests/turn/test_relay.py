"""coturn as the TURN image configures it (tests/turn/conftest.py), asked by a hand-written TURN client what a
client with a credential, or without a good one, could make it do.

Nothing here sends a packet to any address but loopback: a permission that coturn refuses is only a request
naming the address."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from coturn_testkit import RENDER_SERVER_IP, USER_QUOTA, Coturn
from needs import skip_because
from turn_client import SUCCESS, TurnClient

from server.stream.turn_credentials import mint, turn_password

pytestmark = pytest.mark.timeout(60)


def _credential(coturn: Coturn, session: str, ttl_s: int = 3600, now_s: float | None = None) -> tuple[str, str]:
    return mint(coturn.secret, session, ttl_s, now_s)


def test_a_fresh_credential_allocates_a_relay(coturn: Coturn) -> None:
    with TurnClient(coturn.address, *_credential(coturn, "fresh001")) as client:
        reply = client.allocate()
        assert reply.klass == SUCCESS, (reply.error, reply.reason)
        assert client.relayed is not None and client.relayed[0] == "127.0.0.1"
        assert client.relayed[1] in coturn.relay_ports
        assert client.refresh(0).klass == SUCCESS  # and gives it back


def test_relays_reach_the_render_server_and_nothing_else(coturn: Coturn) -> None:
    """Loopback, private, link-local (the cloud metadata service) and CGNAT peers are refused with 403; the
    render server's own address is allowed, and data relayed to it arrives and comes back."""
    with TurnClient(coturn.address, *_credential(coturn, "peers001")) as client:
        assert client.allocate().klass == SUCCESS
        for peer in ("127.0.0.1", "10.0.0.1", "172.17.0.1", "192.168.1.1", "169.254.169.254", "100.100.100.200"):
            reply = client.create_permission(peer)
            assert reply.error == 403, (peer, reply.error, reply.reason)
        assert client.create_permission(RENDER_SERVER_IP).klass == SUCCESS

        with (
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as loopback,
        ):
            server.bind((RENDER_SERVER_IP, 0))
            loopback.bind(("127.0.0.1", 0))
            server.settimeout(3)
            loopback.settimeout(0.5)
            client.send(server.getsockname(), b"to the render server")
            data, source = server.recvfrom(2048)
            assert data == b"to the render server" and source == client.relayed  # from the relay
            server.sendto(b"back", source)
            assert client.receive_data() == (server.getsockname(), b"back")
            # a Send towards a refused peer is dropped by coturn: nothing arrives
            client.send(loopback.getsockname(), b"to 127.0.0.1")
            with pytest.raises(TimeoutError):
                loopback.recvfrom(2048)


def test_ipv6_and_ipv4_mapped_peers_are_refused(coturn: Coturn) -> None:
    """On an IPv6 relay, ::ffff:127.0.0.1 would reach IPv4 loopback (coturn 4.6.1's own loopback check misses
    it): the denied ranges refuse it, and every other IPv6 form of a private or metadata address."""
    if not coturn.ipv6:
        skip_because("no IPv6", "no IPv6 loopback (::1) on this machine")
    with TurnClient(coturn.address, *_credential(coturn, "ipv6-001")) as client:
        reply = client.allocate(family=2)
        assert reply.klass == SUCCESS and client.relayed is not None and client.relayed[0] == "::1", reply.reason
        for peer in (
            "::ffff:127.0.0.1",
            "::ffff:127.0.0.2",  # the render server is allowed as 127.0.0.2 only
            "::ffff:169.254.169.254",
            "::ffff:10.0.0.1",
            "::1",
            "::127.0.0.1",
            "64:ff9b::a9fe:a9fe",  # 169.254.169.254 behind NAT64
            "fd00:ec2::254",  # AWS's IPv6 metadata service
            "fe80::1",
            "ff02::1",
        ):
            reply = client.create_permission(peer)
            assert reply.error == 403, (peer, reply.error, reply.reason)


def test_an_expired_credential_is_refused(coturn: Coturn) -> None:
    expired = _credential(coturn, "expired1", ttl_s=3600, now_s=time.time() - 3601)
    with TurnClient(coturn.address, *expired) as client:
        reply = client.allocate()
        assert reply.error == 401, (reply.error, reply.reason)


def test_an_allocation_made_in_time_outlives_its_credential(coturn: Coturn) -> None:
    """What the TTL bounds, measured (docs/security.md): coturn 4.6.1 checks the expiry when it first
    authenticates a client's address and port; that allocation can then be refreshed after the expiry (and
    relays on), while the same credential from any other address and port is refused."""
    username, password = _credential(coturn, "outlive1", ttl_s=2)
    with TurnClient(coturn.address, username, password) as client:
        assert client.allocate().klass == SUCCESS
        time.sleep(3)
        assert client.refresh(600).klass == SUCCESS
        assert client.create_permission(RENDER_SERVER_IP).klass == SUCCESS
        with TurnClient(coturn.address, username, password) as copy:
            assert copy.allocate().error == 401


@pytest.mark.parametrize("how", ["wrong secret", "other session", "no expiry"])
def test_a_credential_not_minted_with_the_secret_is_refused(coturn: Coturn, how: str) -> None:
    username, password = _credential(coturn, "forged01")
    if how == "wrong secret":
        password = turn_password(b"not-the-secret-0000", username)
    elif how == "other session":  # a valid password, for another username
        username = username.replace("forged01", "forged02")
    else:  # a plain long-term user, as the old static configuration had
        username, password = "vvcast", turn_password(coturn.secret, "vvcast")
    with TurnClient(coturn.address, username, password) as client:
        assert client.allocate().error == 401


def test_allocations_per_session_are_limited(coturn: Coturn) -> None:
    credential = _credential(coturn, "quota001")
    clients = [TurnClient(coturn.address, *credential) for _ in range(USER_QUOTA + 1)]
    try:
        codes = [c.allocate().error for c in clients]
        assert codes[:USER_QUOTA] == [None] * USER_QUOTA and codes[USER_QUOTA] == 486, codes  # quota reached
    finally:
        for c in clients:
            c.refresh(0) if c.relayed else None
            c.close()


def test_the_secret_is_in_a_private_file_not_on_the_command_line_or_in_the_log(coturn: Coturn) -> None:
    secret = coturn.secret.decode()
    cmdline = Path(f"/proc/{coturn.pid}/cmdline").read_bytes().split(b"\0")
    assert cmdline[:3] == [b"turnserver", b"-c", str(coturn.config_file).encode()], cmdline
    assert coturn.secret not in b" ".join(cmdline)
    assert oct(coturn.config_file.stat().st_mode & 0o777) == "0o600"
    assert f"static-auth-secret={secret}" in coturn.config_file.read_text()
    assert "CONFIG WARNING: allow_loopback_peers" in coturn.log()  # only because 127.0.0.2 is the allowed peer
    assert secret not in coturn.log()
