#!/usr/bin/env python3
"""coturn's configuration for vvcast: write turnserver.conf (mode 0600) from VVCAST_TURN_* variables and the
shared TURN REST secret, so that neither the secret nor any other setting is on coturn's command line.

Used by docker/turn/entrypoint.sh (the TURN image) and by tests/turn (coturn on loopback), so the relay that
the tests exercise is configured by this very file. Standard library only: the TURN image has python3 and
coturn, nothing of the project.

    turnserver_conf.py --out FILE      # read the environment, create or read the secret, write FILE

Environment: the VVCAST_TURN_* variables of docs/docker.md's table (their defaults and meaning are written there
once); the secret file is created (192 bits, hex) when missing, atomically, so the vvcast service and this one may
race for it. The entrypoint's VVCAST_TURN_CONFIG_FILE (default /tmp/turnserver.conf) is the --out file.
"""

from __future__ import annotations

import argparse
import fcntl
import ipaddress
import os
import secrets
import socket
import struct
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

# Special-purpose ranges (RFC 6890 and the IPv6 forms of IPv4 addresses), with why: with VVCAST_TURN_PEERS=public
# the relay may reach any peer but these; with the default (server) it reaches the allowed peers only, and
# this list is written too, as documentation and a second fence.
# coturn checks allowed-peer-ip first, then denied-peer-ip. Its built-in guards refuse 0.0.0.0 and :: and,
# without allow-loopback-peers, 127/8 and ::1; 4.6.1 (Debian 12's) does not see ::ffff:127.0.0.1 as loopback,
# hence the IPv4-mapped and IPv4-embedding IPv6 ranges here.
DENIED_PEER_NETWORKS: tuple[tuple[str, str], ...] = (
    ("0.0.0.0/8", "'this network'; 0.0.0.0 reaches the host itself"),
    ("10.0.0.0/8", "private"),
    ("100.64.0.0/10", "carrier-grade NAT (also Alibaba Cloud's metadata service 100.100.100.200)"),
    ("127.0.0.0/8", "loopback"),
    ("169.254.0.0/16", "link-local, including the cloud metadata service 169.254.169.254"),
    ("172.16.0.0/12", "private (Docker's bridges)"),
    ("192.0.0.0/24", "IETF protocol assignments (also Oracle Cloud's metadata 192.0.0.192)"),
    ("192.0.2.0/24", "documentation"),
    ("192.88.99.0/24", "6to4 relay anycast"),
    ("192.168.0.0/16", "private"),
    ("198.18.0.0/15", "benchmarking"),
    ("198.51.100.0/24", "documentation"),
    ("203.0.113.0/24", "documentation"),
    ("224.0.0.0/4", "multicast"),
    ("240.0.0.0/4", "reserved, and the broadcast address 255.255.255.255"),
    ("::1/128", "loopback"),
    ("::ffff:0:0/96", "IPv4-mapped: every IPv4 address in IPv6 form, so ::ffff:127.0.0.1 is loopback"),
    ("::/96", "IPv4-compatible (deprecated), ::a.b.c.d; :: itself is refused by coturn's zero-address check"),
    ("64:ff9b::/96", "NAT64 well-known prefix: an IPv4 address behind a NAT64 gateway"),
    ("64:ff9b:1::/48", "NAT64 local-use prefix"),
    ("100::/64", "discard-only"),
    ("2001::/32", "Teredo (embeds an IPv4 address)"),
    ("2001:db8::/32", "documentation"),
    ("2002::/16", "6to4 (embeds an IPv4 address)"),
    ("fc00::/7", "unique local (private; also AWS's IPv6 metadata service fd00:ec2::254)"),
    ("fe80::/10", "link-local"),
    ("fec0::/10", "site-local (deprecated)"),
    ("ff00::/8", "multicast"),
)
# Every address, for the default policy. coturn 4.6.1 treats a range whose first address is 0.0.0.0 or :: as
# "from anything" (and one whose last address is that as "to anything"), whatever the family: right here,
# where everything is meant, and the reason coturn_range() never starts a special-purpose range there.
EVERY_PEER = ("0.0.0.0-255.255.255.255", "::-ffff:ffff:ffff:ffff:ffff:ffff:ffff:ffff")
PEER_POLICIES = ("server", "public")

DEFAULT_SECRET_FILE = "/turn-secret/secret"


class ConfError(ValueError):
    """A bad setting; the message names the variable."""


def ip_range(network: str) -> str:
    """coturn's FIRST-LAST form of a network (coturn 4.6 takes single addresses or ranges, not CIDR). A
    network that starts at the zero address starts one above it (see EVERY_PEER)."""
    net = ipaddress.ip_network(network, strict=True)
    first, last = net.network_address, net.broadcast_address
    if int(first) == 0 and last != first:
        first += 1
    return str(first) if first == last else f"{first}-{last}"


def parse_peers(text: str, where: str) -> list[str]:
    """Allowed peers as coturn ranges from 'IP, CIDR, FIRST-LAST, ...'."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        try:
            if "-" in item:
                first, last = (ipaddress.ip_address(a.strip()) for a in item.split("-", 1))
                if first.version != last.version or first > last:
                    raise ValueError(item)
                out.append(f"{first}-{last}")
            else:
                out.append(ip_range(str(ipaddress.ip_network(item, strict=False))))
        except ValueError:
            raise ConfError(f"{where}: {item!r} is not an IP address, a CIDR network or a FIRST-LAST range") from None
    return out


def _default_route_interfaces(proc: Path) -> set[str]:
    names = set()
    try:  # IPv4: destination 00000000 and mask 00000000
        for line in (proc / "route").read_text().splitlines()[1:]:
            cols = line.split()
            if len(cols) >= 8 and cols[1] == "00000000" and cols[7] == "00000000":
                names.add(cols[0])
    except OSError:
        pass
    try:  # IPv6: destination ::/0 (dest hex, prefix length 00, ..., device last)
        for line in (proc / "ipv6_route").read_text().splitlines():
            cols = line.split()
            if len(cols) >= 10 and cols[0] == "0" * 32 and cols[1] == "00" and cols[9] != "lo":
                names.add(cols[9])
    except OSError:
        pass
    return names


def _primary_ipv4(name: str) -> str | None:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            packed = fcntl.ioctl(sock.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))  # SIOCGIFADDR
    except OSError:
        return None
    addr = ipaddress.IPv4Address(packed[20:24])
    return None if addr.is_loopback or addr.is_unspecified else str(addr)


def host_addresses(proc: Path = Path("/proc/net")) -> list[str]:
    """The addresses of this host's default-route interfaces (not loopback, not link-local): where the render
    server's ICE candidates that a relay must reach live when both services share the host's network."""
    names = _default_route_interfaces(proc)
    found: list[str] = []
    # IPv4 addresses per interface: /proc/net/fib_trie's local table lists them ("|-- A.B.C.D" then
    # "/32 host LOCAL"), /proc/net/route says which interface each subnet is on.
    subnets = []
    try:
        for line in (proc / "route").read_text().splitlines()[1:]:
            cols = line.split()
            if len(cols) >= 8 and cols[0] in names and cols[1] != "00000000":
                dest = ipaddress.IPv4Address(bytes.fromhex(cols[1])[::-1])
                mask = ipaddress.IPv4Address(bytes.fromhex(cols[7])[::-1])
                subnets.append(ipaddress.IPv4Network(f"{dest}/{mask}", strict=False))
    except (OSError, ValueError):
        pass
    try:
        last = None
        for line in (proc / "fib_trie").read_text().splitlines():
            s = line.strip()
            if s.startswith("|--"):
                last = s[3:].strip()
            elif s.startswith("/32 host LOCAL") and last:
                addr = ipaddress.IPv4Address(last)
                if not addr.is_loopback and any(addr in n for n in subnets) and str(addr) not in found:
                    found.append(str(addr))
    except (OSError, ValueError):
        pass
    for name in sorted(names):  # the primary address, also where no subnet route covers it (a /32 on GCP)
        addr4 = _primary_ipv4(name)
        if addr4 and addr4 not in found:
            found.append(addr4)
    try:  # address, ifindex, prefix length, scope, flags, name
        for line in (proc / "if_inet6").read_text().splitlines():
            cols = line.split()
            if len(cols) >= 6 and cols[5] in names:
                addr6 = ipaddress.IPv6Address(bytes.fromhex(cols[0]))
                if not (addr6.is_loopback or addr6.is_link_local) and str(addr6) not in found:
                    found.append(str(addr6))
    except (OSError, ValueError):
        pass
    return found


@dataclass
class TurnSettings:
    """Everything turnserver.conf says, from the environment (:meth:`from_env`)."""

    secret: str
    port: int = 3478
    min_port: int = 49160
    max_port: int = 49200
    realm: str = "vvcast"
    external_ip: str = ""
    listen_ips: list[str] = field(default_factory=list)
    relay_ips: list[str] = field(default_factory=list)
    allowed_peers: list[str] = field(default_factory=list)  # coturn ranges
    peer_policy: str = "server"  # server: only the allowed peers; public: all but the special-purpose ranges
    user_quota: int = 10
    total_quota: int = 100
    max_bps: int = 12_500_000
    pidfile: str = "/tmp/turnserver.pid"
    userdb: str = "/tmp/turndb"  # coturn's SQLite database, empty: no users, credentials are TURN REST only

    @classmethod
    def from_env(cls, secret: str, env: Mapping[str, str], proc: Path = Path("/proc/net")) -> TurnSettings:
        def integer(name: str, default: int, lo: int, hi: int) -> int:
            text = env.get(name, "").strip() or str(default)
            if not text.isdigit() or not lo <= int(text) <= hi:
                raise ConfError(f"{name}={text!r}: expected a whole number in {lo}..{hi}")
            return int(text)

        def addresses(name: str) -> list[str]:
            out = []
            for item in (t.strip() for t in env.get(name, "").split(",")):
                if item:
                    try:
                        out.append(str(ipaddress.ip_address(item)))
                    except ValueError:
                        raise ConfError(f"{name}: {item!r} is not an IP address") from None
            return out

        s = cls(
            secret=secret,
            port=integer("VVCAST_TURN_PORT", 3478, 1, 65535),
            min_port=integer("VVCAST_TURN_MIN_PORT", 49160, 1024, 65535),
            max_port=integer("VVCAST_TURN_MAX_PORT", 49200, 1024, 65535),
            realm=env.get("VVCAST_TURN_REALM", "").strip() or "vvcast",
            external_ip=env.get("VVCAST_TURN_EXTERNAL_IP", "").strip(),
            listen_ips=addresses("VVCAST_TURN_LISTEN_IPS"),
            relay_ips=addresses("VVCAST_TURN_RELAY_IPS"),
            user_quota=integer("VVCAST_TURN_USER_QUOTA", 10, 1, 100000),
            total_quota=integer("VVCAST_TURN_TOTAL_QUOTA", 100, 1, 1000000),
            max_bps=integer("VVCAST_TURN_MAX_BPS", 12_500_000, 0, 10**12),
            pidfile=env.get("VVCAST_TURN_PIDFILE", "").strip() or "/tmp/turnserver.pid",
            userdb=env.get("VVCAST_TURN_USERDB", "").strip() or "/tmp/turndb",
        )
        if s.min_port > s.max_port:
            raise ConfError(f"VVCAST_TURN_MIN_PORT {s.min_port} > VVCAST_TURN_MAX_PORT {s.max_port}")
        if not s.realm.replace(".", "").replace("-", "").isalnum():
            raise ConfError(f"VVCAST_TURN_REALM={s.realm!r}: letters, digits, '.' and '-' only")
        for part in s.external_ip.split("/") if s.external_ip else ():
            try:
                ipaddress.ip_address(part)
            except ValueError:
                raise ConfError(f"VVCAST_TURN_EXTERNAL_IP={s.external_ip!r}: expected PUBLIC[/PRIVATE] IPs") from None
        s.peer_policy = env.get("VVCAST_TURN_PEERS", "").strip() or "server"
        if s.peer_policy not in PEER_POLICIES:
            raise ConfError(f"VVCAST_TURN_PEERS={s.peer_policy!r}: expected one of {', '.join(PEER_POLICIES)}")
        peers = env.get("VVCAST_TURN_ALLOWED_PEER_IPS", "auto").strip() or "auto"
        if peers == "auto":
            s.allowed_peers = [ip_range(a) for a in host_addresses(proc)]
        elif peers != "none":
            s.allowed_peers = parse_peers(peers, "VVCAST_TURN_ALLOWED_PEER_IPS")
        return s

    @property
    def allows_loopback_peer(self) -> bool:
        """Whether an allowed peer is a loopback address (tests on 127.0.0.x): then coturn's own loopback guard
        must be off, and the denied ranges alone keep the rest of 127/8 and ::1 out."""
        for r in self.allowed_peers:
            if any(ipaddress.ip_address(a).is_loopback for a in r.split("-")):
                return True
        return False

    def render(self) -> str:
        lines = [
            "# written by turnserver_conf.py (vvcast); regenerated on every start",
            f"listening-port={self.port}",
            f"min-port={self.min_port}",
            f"max-port={self.max_port}",
            f"realm={self.realm}",
            "# TURN REST credentials: username = EXPIRY:SESSION, password = base64(HMAC-SHA1(secret, username)),",
            "# minted per session by vvcast; coturn refuses them after EXPIRY (server/stream/turn_credentials.py)",
            "use-auth-secret",
            f"static-auth-secret={self.secret}",
            "fingerprint",
            "stale-nonce=600",
            f"user-quota={self.user_quota}",
            f"total-quota={self.total_quota}",
        ]
        if self.max_bps:
            lines.append(f"max-bps={self.max_bps}")
        lines += [
            "# WebRTC media is UDP: no TCP relays (RFC 6062), no TLS/DTLS listeners (no certificate here), no CLI",
            "no-tcp-relay",
            "no-tls",
            "no-dtls",
            "no-cli",
            "no-multicast-peers",
            "# less reflection and fingerprinting: no RFC 5780 NAT discovery, no old STUN, no version",
            "no-rfc5780",
            "no-stun-backward-compatibility",
            "response-origin-only-with-rfc5780",
            "no-software-attribute",
            "# the log: an allocation's opening and its usage (session, username = EXPIRY:SESSION, bytes) when it ends",
            "verbose",
            "log-file=stdout",
            "simple-log",
            f"pidfile={self.pidfile}",
            "# coturn opens a SQLite user database in any case: an empty one on the tmpfs, not the package's",
            f"userdb={self.userdb}",
        ]
        lines += [f"listening-ip={ip}" for ip in self.listen_ips]
        lines += [f"relay-ip={ip}" for ip in self.relay_ips]
        if self.external_ip:
            lines.append(f"external-ip={self.external_ip}")
        if self.allows_loopback_peer:
            lines.append("allow-loopback-peers")
        if self.peer_policy == "server":
            lines.append("# the render server's own address(es): the only peers a relay may reach")
        else:
            lines.append("# the render server's own address(es): allowed even inside the special-purpose ranges")
        lines += [f"allowed-peer-ip={r}" for r in self.allowed_peers]
        if self.peer_policy == "server":
            lines.append("# every other peer (VVCAST_TURN_PEERS=server)")
            lines += [f"denied-peer-ip={r}" for r in EVERY_PEER]
        lines.append("# special-purpose ranges: never a peer")
        for network, why in DENIED_PEER_NETWORKS:
            lines.append(f"# {network}: {why}")
            lines.append(f"denied-peer-ip={ip_range(network)}")
        return "\n".join(lines) + "\n"


def read_or_create_secret(path: Path) -> str:
    """The secret in ``path``; made first (192 random bits, hex, mode 0600) when the file is missing or empty.
    Atomic: a link() that fails because another process made the file first leaves theirs."""
    if not (path.is_file() and path.stat().st_size > 0):
        path.parent.mkdir(parents=True, exist_ok=True)
        # a random name: the other service's process may have the same pid (another container)
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(24) + "\n")
        try:
            os.link(tmp, path)
            print(f"turn-entrypoint: generated the TURN secret in {path}", file=sys.stderr)
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
    secret = path.read_text().strip()
    if len(secret) < 16:
        raise ConfError(f"{path}: the TURN secret must be at least 16 characters")
    return secret


def write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` with mode 0600 (the file holds the secret), replacing it atomically."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="the turnserver.conf to write (mode 0600)")
    args = parser.parse_args(None if argv is None else list(argv))
    env = os.environ
    try:
        secret_file = Path(env.get("VVCAST_TURN_SECRET_FILE", "").strip() or DEFAULT_SECRET_FILE)
        given = env.get("VVCAST_TURN_SECRET", "").strip()  # e.g. from a Kubernetes Secret, as the render pods get it
        if given:
            if len(given) < 16:
                raise ConfError("VVCAST_TURN_SECRET: the TURN secret must be at least 16 characters")
            secret = given
            secret_file = Path("(VVCAST_TURN_SECRET)")
        else:
            try:
                secret = read_or_create_secret(secret_file)
            except OSError as exc:
                raise ConfError(f"VVCAST_TURN_SECRET_FILE={secret_file}: {exc.strerror or exc}") from None
        settings = TurnSettings.from_env(secret, env)
        write_private(args.out, settings.render())
    except ConfError as exc:
        print(f"turn-entrypoint: ERROR: {exc}", file=sys.stderr)
        return 2
    peers = ", ".join(settings.allowed_peers) or "none"
    reach = "only" if settings.peer_policy == "server" else "any public address and"
    print(
        f"turn-entrypoint: coturn on port {settings.port} (relay {settings.min_port}-{settings.max_port}), "
        f"time-limited credentials (TURN REST, secret in {secret_file}); relays reach {reach} {peers}; "
        f"config {args.out}",
        file=sys.stderr,
    )
    if settings.peer_policy == "server" and not settings.allowed_peers:
        print(
            "turn-entrypoint: WARNING: no allowed peer (no default-route address found): the relay can reach "
            "nothing; set VVCAST_TURN_ALLOWED_PEER_IPS to the render server's address(es)",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
