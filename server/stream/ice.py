"""ICE on loopback, for the server and for the replay client.

aioice (aiortc's ICE agent) leaves 127.0.0.1 out of its host candidates, so two peers on one machine with only
``lo`` (a network namespace, a CI box) never connect, and do so without any error.
:func:`prepare_loopback_ice` fixes it for this process: when the peer is reached over a loopback address, or
the machine has no other IPv4 address, aioice's host-address lookup also returns 127.0.0.1. It is process-wide
start-up configuration (call it once, before creating peer connections), like picking the encoders; both
``vvcast serve`` and ``vvcast replay`` call it. Loopback candidates are harmless elsewhere: browsers drop them
unless told ``--allow-loopback-in-peer-connection``.

Also: :func:`rtc_configuration`, the ``RTCConfiguration`` for the configured STUN/TURN servers; with none it
passes ``iceServers=[]`` (aiortc's default would contact a public STUN server, which stalls gathering
offline)."""

from __future__ import annotations

import contextlib
import ipaddress
import logging
from collections.abc import Iterable, Iterator
from urllib.parse import urlparse

import ifaddr
from aiortc import RTCBundlePolicy, RTCConfiguration, RTCIceServer, RTCIceTransportPolicy

from server.config import is_loopback_host
from server.protocol.ice_server import IceServer
from server.rtc import ice as rtc_ice

LOG = logging.getLogger("vvcast.ice")
LOOPBACK_IPV4 = "127.0.0.1"


def non_loopback_ipv4_addresses() -> list[str]:
    out = []
    for adapter in ifaddr.get_adapters():
        for ip in adapter.ips:
            if isinstance(ip.ip, str) and not ipaddress.ip_address(ip.ip).is_loopback:
                out.append(ip.ip)
    return out


def loopback_candidates_enabled() -> bool:
    """Whether aioice offers loopback host candidates in this process."""
    return rtc_ice.loopback_offered()


def enable_loopback_candidates(address: str = LOOPBACK_IPV4) -> None:
    """Make aioice offer a host candidate on the IPv4 loopback ``address`` too (default 127.0.0.1; idempotent,
    process-wide), through the RTC seam (server/rtc/ice.py)."""
    rtc_ice.offer_loopback(address)


def _loopback_address(host: str) -> str:
    """The loopback address to offer for a peer at ``host``: ``host`` itself when it is an IPv4 loopback address
    (a server bound to 127.0.0.2 is reached there, e.g. through a TURN relay that may reach only it), else
    127.0.0.1."""
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        return LOOPBACK_IPV4
    return str(addr) if addr.version == 4 and addr.is_loopback else LOOPBACK_IPV4


def loopback_wanted(host: str) -> bool:
    """Whether a peer at ``host`` (the address bound or connected to) needs loopback candidates."""
    return is_loopback_host(host) or not non_loopback_ipv4_addresses()


def loopback_address(host: str, force: bool | None = None) -> str | None:
    """The loopback address to offer for a peer at ``host`` when it needs one (:func:`loopback_wanted`, ``force``
    True/False overrides), else None."""
    want = loopback_wanted(host) if force is None else force
    return _loopback_address(host) if want else None


def prepare_loopback_ice(host: str, force: bool | None = None) -> bool:
    """Enable loopback candidates when ``host`` is a loopback address or the machine has no other address
    (``force`` True/False overrides). Returns whether they are enabled. Server: ``host`` = the bind address.
    Client (replay): ``host`` = the server URL's host, e.g. ``prepare_loopback_ice(urlparse(url).hostname)``.
    """
    address = loopback_address(host, force)
    if address is not None:
        enable_loopback_candidates(address)
    return loopback_candidates_enabled()


def prepare_loopback_ice_for_url(url: str, force: bool | None = None) -> bool:
    """:func:`prepare_loopback_ice` for a client connecting to ``url`` (ws://, wss://, http://, https://)."""
    return prepare_loopback_ice(urlparse(url).hostname or "", force)


@contextlib.contextmanager
def loopback_ice(host: str, force: bool | None = None) -> Iterator[bool]:
    """``with loopback_ice(server_host): await pc.setLocalDescription(...)``: loopback candidates are enabled
    (as :func:`prepare_loopback_ice`; they stay enabled afterwards, it is process-wide) around the gathering.
    """
    yield prepare_loopback_ice(host, force)


def rtc_configuration(
    ice_servers: Iterable[IceServer] = (), relay_only: bool = False, max_bundle: bool = False
) -> RTCConfiguration:
    """``relay_only``: offer and use only relayed (TURN) candidates, as WebRTC's ``iceTransportPolicy: "relay"``.
    ``max_bundle`` (an offerer's choice: the server answers whatever it is offered): every m-line on one transport
    from the start (``bundlePolicy: "max-bundle"``), so that the video and the poses' data channel gather one set of
    candidates and take one TURN allocation, not one each until the answer bundles them."""
    servers = [RTCIceServer(urls=list(s.urls), username=s.username, credential=s.credential) for s in ice_servers]
    policy = RTCIceTransportPolicy.RELAY if relay_only else RTCIceTransportPolicy.ALL
    bundle = RTCBundlePolicy.MAX_BUNDLE if max_bundle else RTCBundlePolicy.BALANCED
    return RTCConfiguration(iceServers=servers, iceTransportPolicy=policy, bundlePolicy=bundle)
