"""The server's configuration: one dataclass, filled from defaults, then ``VVCAST_<OPTION>`` environment
variables, then command-line options (each later source wins). docs/server.md lists every option."""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from server.protocol.constants import CODECS
from server.protocol.ice_server import IceServer

BACKENDS = ("auto", "egl", "osmesa")


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the option (and the variable it came from)."""


@dataclass(frozen=True)
class ServerConfig:
    """Everything ``vvcast serve`` can be told. Times in ms or s as named, bitrates in kbit/s."""

    host: str = "127.0.0.1"
    port: int = 8080
    asset: Path | None = None  # None: the demo asset
    predictor: str = "kalman"
    fps: float = 30.0
    codec: str = "vp8"
    width: int = 640  # default frame size when the client's hello gives none
    height: int = 480
    vfov_deg: float = 60.0  # default vertical field of view when hello has no views
    backend: str = "auto"  # render backend: auto | egl | osmesa
    lat_ms: float | None = None  # fixed look-ahead; None: closed loop on the measured M2P
    lat_min_ms: float = 0.0
    lat_max_ms: float = 250.0
    lat_init_ms: float = 50.0  # look-ahead before the first M2P measurement
    lat_window: int = 60  # M2P samples in the sliding estimate (about 2 s at 30 fps)
    lat_quantile: float = 0.5  # quantile of the window used as the look-ahead
    token: str | None = None
    cert: Path | None = None
    key: Path | None = None
    ice_servers: tuple[IceServer, ...] = ()
    # TURN REST: TURN entries of ice_servers without credentials get ones minted per session from this shared
    # secret (server/stream/turn_credentials.py). From a file (preferred) or VVCAST_TURN_SECRET; never an option
    # on a command line. turn_ttl_s: how long a minted credential is valid from the session's start.
    turn_secret_file: Path | None = None
    turn_secret: str | None = field(default=None, repr=False)
    turn_ttl_s: int = 3600
    loopback_ice: bool | None = None  # None: offer 127.0.0.1 candidates when bound to loopback or no other address
    bitrate_kbps: int = 2500  # encoder target (and start) bitrate
    bitrate_min_kbps: int | None = None  # lower bound for receiver-driven (REMB) adaptation; None: = bitrate_kbps
    bitrate_max_kbps: int | None = None  # upper bound; None: = bitrate_kbps
    adapt: bool = True  # sessions' quality controllers may adapt (issue 15); False: as if every hello said adapt false
    # sessions may have foveated encoding when their hello asks for it (docs/foveation.md); False: always sent whole
    foveation: bool = True
    # render each frame just after a pose arrives when the client sends poses at the frame rate or a multiple
    # (server/session/pose_phase.py); False: ticks on the server's own clock only
    pose_sync: bool = True
    # decoded frames of a volumetric video kept for all sessions, if the whole video fits (server/render/frame_cache.py)
    frame_cache_mb: float = 256.0
    max_message_bytes: int = 65536
    # a 120 Hz headset sends about 250 messages a second (poses, shown reports, pongs) and 40 KB/s
    max_messages_per_s: int = 400
    max_bytes_per_s: int = 262144
    flood_close_per_s: int = 2000  # refused messages within one second that end the session
    hello_timeout_s: float = 10.0  # a socket that has not said hello by then is closed
    idle_timeout_s: float = 5.0  # a session whose client sent nothing for this long is closed (pongs come each 1 s)
    # WebSocket ping after this long without data; no pong within half of it drops the peer: a vanished client is
    # gone within 1.5 x 3 = 4.5 s, while a 3 s network blackout (TCP delivers late, not never) survives
    heartbeat_s: float = 3.0
    allowed_origins: tuple[str, ...] = ()  # browser origins allowed on /ws besides the server's own
    metrics_token: str | None = None  # a separate token for /metrics (default: the server's token)
    drain_s: float = 10.0  # on SIGTERM: stop taking sessions, ask clients to move, wait this long at most for them
    max_sessions: int = 8
    max_width: int = 4608  # two Quest 3 eyes (2064 px each) side by side
    max_height: int = 2560
    ping_interval_s: float = 1.0
    stats_interval_s: float = 1.0
    static_dir: Path | None = None  # None: client_web/ next to the package
    log_level: str = "info"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first bad option."""
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port: {self.port} is not in 0..65535")
        if not (math.isfinite(self.fps) and 1 <= self.fps <= 240):
            raise ConfigError(f"fps: {self.fps} is not in 1..240")
        if self.codec not in CODECS:
            raise ConfigError(f"codec: {self.codec!r} is not one of {', '.join(CODECS)}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend: {self.backend!r} is not one of {', '.join(BACKENDS)}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if v < 16 or v % 2:
                raise ConfigError(f"{name}: {v} must be an even number >= 16")
        if not 1 <= self.vfov_deg < 180:
            raise ConfigError(f"vfov_deg: {self.vfov_deg} is not in [1, 180)")
        if not 0 <= self.lat_min_ms <= self.lat_max_ms:
            raise ConfigError(f"lat_min_ms/lat_max_ms: need 0 <= {self.lat_min_ms} <= {self.lat_max_ms}")
        if self.lat_ms is not None and not (math.isfinite(self.lat_ms) and 0 <= self.lat_ms <= 10000):
            raise ConfigError(f"lat_ms: {self.lat_ms} is not in 0..10000")
        if self.lat_window < 1:
            raise ConfigError(f"lat_window: {self.lat_window} must be >= 1")
        if not 0 <= self.lat_quantile <= 1:
            raise ConfigError(f"lat_quantile: {self.lat_quantile} is not in [0, 1]")
        if (self.cert is None) != (self.key is None):
            raise ConfigError("cert/key: give both a TLS certificate and its key, or neither")
        if self.token is not None and not self.token:
            raise ConfigError("token: empty token (leave it unset to run without one)")
        if self.bitrate_kbps <= 0:
            raise ConfigError(f"bitrate_kbps: {self.bitrate_kbps} must be > 0")
        lo, hi = self.bitrate_bounds_kbps
        if not lo <= self.bitrate_kbps <= hi:
            raise ConfigError(
                f"bitrate: need bitrate_min_kbps {lo} <= bitrate_kbps {self.bitrate_kbps} <= bitrate_max_kbps {hi}"
            )
        for name in ("max_message_bytes", "max_messages_per_s", "max_bytes_per_s", "flood_close_per_s", "max_sessions"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: {getattr(self, name)} must be >= 1")
        if self.ping_interval_s <= 0 or self.stats_interval_s <= 0:
            raise ConfigError("ping_interval_s/stats_interval_s must be > 0")
        if not (math.isfinite(self.frame_cache_mb) and self.frame_cache_mb >= 0):
            raise ConfigError(f"frame_cache_mb: {self.frame_cache_mb} must be a number >= 0 (0: no cache)")
        if not (math.isfinite(self.drain_s) and self.drain_s >= 0):
            raise ConfigError(f"drain_s: {self.drain_s} must be a number >= 0")
        for name in ("hello_timeout_s", "idle_timeout_s", "heartbeat_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: {value} must be a number > 0")
        if self.idle_timeout_s <= self.ping_interval_s:
            raise ConfigError(
                f"idle_timeout_s: {self.idle_timeout_s} must be longer than ping_interval_s {self.ping_interval_s} "
                "(clients answer each ping)"
            )
        for origin in self.allowed_origins:
            if not _is_origin(origin):
                raise ConfigError(f"allowed_origins: {origin!r} is not an origin (scheme://host[:port])")
        if self.metrics_token is not None and not self.metrics_token:
            raise ConfigError("metrics_token: empty token (leave it unset to use the server's token)")
        self._validate_turn()

    def _validate_turn(self) -> None:
        if self.turn_secret is not None and self.turn_secret_file is not None:
            raise ConfigError("turn_secret/turn_secret_file: give the TURN secret one way, not both")
        if self.turn_secret is not None and len(self.turn_secret) < 16:
            raise ConfigError("turn_secret: the TURN secret must be at least 16 characters")
        if self.turn_secret_file is not None:
            try:
                text = self.turn_secret_file.read_text()
            except OSError as exc:
                raise ConfigError(f"turn_secret_file: cannot read {self.turn_secret_file}: {exc.strerror}") from None
            if len(text.strip()) < 16:
                raise ConfigError(f"turn_secret_file: {self.turn_secret_file} holds no secret of 16+ characters")
        if not 60 <= self.turn_ttl_s <= 7 * 86400:
            raise ConfigError(f"turn_ttl_s: {self.turn_ttl_s} is not in 60..604800 (1 minute to 7 days)")

    @property
    def bitrate_bounds_kbps(self) -> tuple[int, int]:
        """The range each session's bitrate may move in (its quality controller, server/stream/quality.py): by
        default 300 kbit/s (or the target, if lower) to 50 Mbit/s (or the target, if higher)."""
        lo = min(300, self.bitrate_kbps) if self.bitrate_min_kbps is None else self.bitrate_min_kbps
        hi = max(50_000, self.bitrate_kbps) if self.bitrate_max_kbps is None else self.bitrate_max_kbps
        return lo, hi

    @property
    def is_loopback(self) -> bool:
        """Whether the server is bound to a loopback address only."""
        return is_loopback_host(self.host)

    def replace(self, **changes: Any) -> ServerConfig:
        return dataclasses.replace(self, **changes)


def _is_origin(text: str) -> bool:
    parts = urlsplit(text)
    return parts.scheme in ("http", "https") and bool(parts.hostname) and parts.path in ("", "/") and not parts.query


def is_loopback_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_ice_servers(text: str, where: str = "ice_servers") -> tuple[IceServer, ...]:
    """Parse ICE servers from JSON (a list of ``{"urls", "username", "credential"}``, as WebRTC's
    ``iceServers``) or from a comma/space separated list of URLs, where a TURN URL may carry credentials as
    ``turn:USER:PASSWORD@host:port?transport=udp``."""
    text = text.strip()
    if not text:
        return ()
    if text.startswith("[") or text.startswith("{"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{where}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
        if isinstance(data, dict):
            data = [data]
        servers = []
        for i, entry in enumerate(data):
            if not isinstance(entry, dict) or "urls" not in entry:
                raise ConfigError(f"{where}[{i}]: expected an object with 'urls'")
            urls = entry["urls"]
            urls = (urls,) if isinstance(urls, str) else tuple(urls)
            if not urls or not all(isinstance(u, str) for u in urls):
                raise ConfigError(f"{where}[{i}].urls: expected a URL string or a list of them")
            for u in urls:
                _check_ice_url(u, f"{where}[{i}]")
            servers.append(IceServer(urls, entry.get("username"), entry.get("credential")))
        return tuple(servers)
    servers = []
    for item in text.replace(",", " ").split():
        scheme, _, rest = item.partition(":")
        username = credential = None
        if "@" in rest and scheme in ("turn", "turns"):
            creds, _, rest = rest.rpartition("@")
            username, sep, credential = creds.partition(":")
            if not sep:
                raise ConfigError(f"{where}: {item!r}: credentials must be USER:PASSWORD@")
        url = f"{scheme}:{rest}"
        _check_ice_url(url, where)
        servers.append(IceServer((url,), username, credential))
    return tuple(servers)


def _check_ice_url(url: str, where: str) -> None:
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in ("stun", "stuns", "turn", "turns") or not rest:
        raise ConfigError(f"{where}: {url!r} is not a stun:, stuns:, turn: or turns: URL")


def _to_bool(text: str, where: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"{where}: {text!r} is not a boolean (true/false)")


def _field_types() -> dict[str, str]:
    return {f.name: str(f.type) for f in dataclasses.fields(ServerConfig)}


def _convert(name: str, text: str, where: str) -> Any:
    """Convert an environment/CLI string into the field's type."""
    kind = _field_types()[name]
    optional = "None" in kind
    if optional and text.strip().lower() in ("", "none", "null"):
        return None
    try:
        if kind.startswith("tuple[IceServer"):
            return parse_ice_servers(text, where)
        if kind.startswith("tuple[str"):
            return tuple(part.strip() for part in text.split(",") if part.strip())
        if kind.startswith("bool"):
            return _to_bool(text, where)
        if kind.startswith("int"):
            return int(text)
        if kind.startswith("float"):
            value = float(text)
            if not math.isfinite(value):
                raise ValueError(text)
            return value
        if kind.startswith("Path"):
            return Path(text)
        return text
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where}: {text!r} is not a valid {kind.split(' ')[0]}") from None


def env_name(option: str) -> str:
    return "VVCAST_" + option.upper()


def from_env(environ: Mapping[str, str] | None = None, base: ServerConfig | None = None) -> ServerConfig:
    """The defaults (or ``base``) overridden by every ``VVCAST_<OPTION>`` variable that is set."""
    environ = os.environ if environ is None else environ
    changes: dict[str, Any] = {}
    for name in _field_types():
        var = env_name(name)
        if var in environ:
            changes[name] = _convert(name, environ[var], var)
    base = base or _defaults()
    try:
        return dataclasses.replace(base, **changes)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (from the environment)") from None


def from_sources(overrides: Mapping[str, Any], environ: Mapping[str, str] | None = None) -> ServerConfig:
    """Defaults, then the environment, then ``overrides`` (e.g. parsed command-line options; None = not
    given)."""
    config = from_env(environ)
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - set(_field_types())
    if unknown:
        raise ConfigError(f"unknown option(s): {', '.join(sorted(unknown))}")
    return dataclasses.replace(config, **changes)


def _defaults() -> ServerConfig:
    return ServerConfig()


def option_names() -> list[str]:
    return list(_field_types())


__all__ = [
    "BACKENDS",
    "CODECS",
    "ConfigError",
    "IceServer",
    "ServerConfig",
    "env_name",
    "from_env",
    "from_sources",
    "is_loopback_host",
    "option_names",
    "parse_ice_servers",
]
