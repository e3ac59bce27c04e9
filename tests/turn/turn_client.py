"""A minimal TURN client (RFC 5766/8656 over UDP, long-term credentials, RFC 6156 IPv6 relays), written out here
so that the tests can ask coturn for exactly what a hostile client would (a permission towards a metadata
address, an IPv4-mapped peer on an IPv6 relay) and read the error code it answers. Blocking sockets with
timeouts: every call returns within a few seconds."""

from __future__ import annotations

import binascii
import hashlib
import hmac
import ipaddress
import os
import socket
import struct
from dataclasses import dataclass, field

MAGIC = 0x2112A442
BINDING = 0x001
ALLOCATE, REFRESH, SEND, DATA, CREATE_PERMISSION = 0x003, 0x004, 0x006, 0x007, 0x008
REQUEST, INDICATION, SUCCESS, ERROR = 0x000, 0x010, 0x100, 0x110
USERNAME, MESSAGE_INTEGRITY, ERROR_CODE, LIFETIME = 0x0006, 0x0008, 0x0009, 0x000D
XOR_PEER_ADDRESS, DATA_ATTR, REALM, NONCE = 0x0012, 0x0013, 0x0014, 0x0015
XOR_RELAYED_ADDRESS, REQUESTED_ADDRESS_FAMILY, REQUESTED_TRANSPORT = 0x0016, 0x0017, 0x0019
XOR_MAPPED_ADDRESS, SOFTWARE, FINGERPRINT = 0x0020, 0x8022, 0x8028
UDP = 17


def _attr(kind: int, value: bytes) -> bytes:
    return struct.pack("!HH", kind, len(value)) + value + b"\0" * (-len(value) % 4)


def xor_address(ip: str, port: int, txid: bytes) -> bytes:
    addr = ipaddress.ip_address(ip)
    key = struct.pack("!I", MAGIC) + (txid if addr.version == 6 else b"")
    raw = bytes(a ^ b for a, b in zip(addr.packed, key, strict=False))
    return struct.pack("!BBH", 0, 1 if addr.version == 4 else 2, port ^ (MAGIC >> 16)) + raw


def parse_xor_address(value: bytes, txid: bytes) -> tuple[str, int]:
    family, port = value[1], struct.unpack("!H", value[2:4])[0] ^ (MAGIC >> 16)
    key = struct.pack("!I", MAGIC) + (txid if family == 2 else b"")
    raw = bytes(a ^ b for a, b in zip(value[4:], key, strict=False))
    return str(ipaddress.ip_address(raw)), port


@dataclass
class Message:
    method: int
    klass: int
    txid: bytes
    attrs: dict[int, bytes] = field(default_factory=dict)

    @property
    def error(self) -> int | None:
        value = self.attrs.get(ERROR_CODE)
        return None if value is None else value[2] * 100 + value[3]

    @property
    def reason(self) -> str:
        value = self.attrs.get(ERROR_CODE)
        return "" if value is None else value[4:].decode(errors="replace")


def encode(method: int, klass: int, txid: bytes, attrs: list[tuple[int, bytes]], key: bytes | None) -> bytes:
    body = b"".join(_attr(k, v) for k, v in attrs)
    kind = (method & 0x000F) | ((method & 0x0070) << 1) | ((method & 0x0F80) << 2) | klass
    if key is not None:  # MESSAGE-INTEGRITY covers the header with the length up to and including itself
        head = struct.pack("!HHI", kind, len(body) + 24, MAGIC) + txid
        body += _attr(MESSAGE_INTEGRITY, hmac.new(key, head + body, hashlib.sha1).digest())
    head = struct.pack("!HHI", kind, len(body) + 8, MAGIC) + txid
    crc = (binascii.crc32(head + body) ^ 0x5354554E) & 0xFFFFFFFF
    return head + body + _attr(FINGERPRINT, struct.pack("!I", crc))


def decode(data: bytes) -> Message:
    kind, length, magic = struct.unpack("!HHI", data[:8])
    if magic != MAGIC or len(data) < 20 + length:
        raise ValueError("not a STUN message")
    method = (kind & 0x000F) | ((kind & 0x00E0) >> 1) | ((kind & 0x3E00) >> 2)
    msg = Message(method, kind & 0x0110, data[8:20])
    pos = 20
    while pos + 4 <= 20 + length:
        t, n = struct.unpack("!HH", data[pos : pos + 4])
        msg.attrs.setdefault(t, data[pos + 4 : pos + 4 + n])
        pos += 4 + n + (-n % 4)
    return msg


class TurnClient:
    """One UDP 5-tuple to a TURN server; at most one allocation."""

    def __init__(self, server: tuple[str, int], username: str, password: str, timeout_s: float = 2.0) -> None:
        self.server = server
        self.username, self.password = username, password
        self.sock = socket.socket(socket.AF_INET6 if ":" in server[0] else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(timeout_s)
        self.realm: bytes | None = None
        self.nonce: bytes | None = None
        self.relayed: tuple[str, int] | None = None
        self.mapped: tuple[str, int] | None = None

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> TurnClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _key(self) -> bytes:
        assert self.realm is not None
        return hashlib.md5(f"{self.username}:{self.realm.decode()}:{self.password}".encode()).digest()

    def _exchange(self, method: int, attrs: list[tuple[int, bytes]], txid: bytes | None = None) -> Message:
        """One request, authenticated once the realm and nonce are known (after the first 401 challenge, or a
        438 stale nonce), as a real client does."""
        for _ in range(3):
            tid = txid or os.urandom(12)
            auth: list[tuple[int, bytes]] = []
            if self.realm is not None and self.nonce is not None:
                auth = [(USERNAME, self.username.encode()), (REALM, self.realm), (NONCE, self.nonce)]
            key = self._key() if auth else None
            self.sock.sendto(encode(method, REQUEST, tid, attrs + auth, key), self.server)
            reply = self._receive(tid)
            if reply.error == 401 and not auth and NONCE in reply.attrs:  # the challenge: realm and nonce
                self.realm, self.nonce = reply.attrs.get(REALM), reply.attrs[NONCE]
                continue
            if reply.error == 438 and NONCE in reply.attrs:  # stale nonce: retry with the new one
                self.nonce = reply.attrs[NONCE]
                continue
            return reply  # a 401 to an authenticated request: the credential itself is refused
        return reply

    def _receive(self, txid: bytes) -> Message:
        for _ in range(50):  # skip stray indications; the socket timeout bounds the wait
            data, _ = self.sock.recvfrom(65536)
            msg = decode(data)
            if msg.txid == txid:
                return msg
        raise TimeoutError("no answer to the request")

    def binding(self) -> Message:
        """An unauthenticated Binding request (STUN): the server's answer says it is up."""
        tid = os.urandom(12)
        self.sock.sendto(encode(BINDING, REQUEST, tid, [], None), self.server)
        return self._receive(tid)

    def allocate(self, family: int = 1, lifetime_s: int = 600) -> Message:
        """Allocate a UDP relay (family 1: IPv4, 2: IPv6). On success ``relayed`` is its address."""
        attrs = [(REQUESTED_TRANSPORT, struct.pack("!B3x", UDP)), (LIFETIME, struct.pack("!I", lifetime_s))]
        if family != 1:
            attrs.append((REQUESTED_ADDRESS_FAMILY, struct.pack("!B3x", family)))
        reply = self._exchange(ALLOCATE, attrs)
        if reply.klass == SUCCESS:
            self.relayed = parse_xor_address(reply.attrs[XOR_RELAYED_ADDRESS], reply.txid)
            if XOR_MAPPED_ADDRESS in reply.attrs:
                self.mapped = parse_xor_address(reply.attrs[XOR_MAPPED_ADDRESS], reply.txid)
        return reply

    def create_permission(self, peer_ip: str) -> Message:
        tid = os.urandom(12)
        return self._exchange(CREATE_PERMISSION, [(XOR_PEER_ADDRESS, xor_address(peer_ip, 0, tid))], tid)

    def refresh(self, lifetime_s: int) -> Message:
        return self._exchange(REFRESH, [(LIFETIME, struct.pack("!I", lifetime_s))])

    def send(self, peer: tuple[str, int], payload: bytes) -> None:
        """A Send indication: relay ``payload`` to ``peer`` (needs a permission for its address)."""
        tid = os.urandom(12)
        attrs = [(XOR_PEER_ADDRESS, xor_address(peer[0], peer[1], tid)), (DATA_ATTR, payload)]
        self.sock.sendto(encode(SEND, INDICATION, tid, attrs, None), self.server)

    def receive_data(self) -> tuple[tuple[str, int], bytes]:
        """The next Data indication: (peer, payload)."""
        for _ in range(50):
            data, _ = self.sock.recvfrom(65536)
            msg = decode(data)
            if msg.method == DATA and msg.klass == INDICATION:
                return parse_xor_address(msg.attrs[XOR_PEER_ADDRESS], msg.txid), msg.attrs[DATA_ATTR]
        raise TimeoutError("no Data indication")
