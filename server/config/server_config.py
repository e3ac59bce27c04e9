"""Every ``vvcast serve`` option, written once: each field of :class:`ServerConfig` is declared with
:func:`~server.config.spec.option` (its default, help, accepted values; the flag and the ``VVCAST_<OPTION>``
variable follow from its name). Adding an option is adding one field here (then regenerate docs/server.md's table:
``python -m server.config.doc_table --write``). Times in ms or s as named, bitrates in kbit/s, angles in deg."""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.config import spec as _spec
from server.config.spec import NOT_EMPTY, Check, ConfigError, OptionSpec, above, at_least, even_at_least, min_length
from server.config.values import (
    is_loopback_host,
    is_origin,
    parse_loopback_ice,
    parse_nvenc_sessions,
    parse_processes,
    show,
)
from server.protocol.constants import CODECS
from server.protocol.ice_server import IceServer

opt, within = _spec.option, _spec.in_range
BACKENDS = ("auto", "egl", "osmesa")
LOG_LEVELS = ("debug", "info", "warning", "error")


def _origins_problem(origins: tuple[str, ...]) -> str | None:
    bad = [o for o in origins if not is_origin(o)]
    return f"{bad[0]!r} is not an origin (scheme://host[:port])" if bad else None


def _secret_file_problem(path: Path) -> str | None:
    try:
        text = path.read_text()
    except OSError as exc:
        return f"cannot be read: {exc.strerror}"
    return None if len(text.strip()) >= 16 else "holds no secret of 16+ characters"


ORIGINS = Check("scheme://host[:port], comma separated", _origins_problem)
SECRET_FILE = Check("a readable file", _secret_file_problem)


@dataclass(frozen=True)
class ServerConfig:
    """Everything ``vvcast serve`` can be told (docs/server.md). Built directly (tests, the app) or by
    server.config.sources from the command line and the environment."""

    host: str = opt(
        "127.0.0.1", "address to bind; 0.0.0.0 for every interface (then use a token and TLS)", check=NOT_EMPTY
    )
    port: int = opt(8080, "TCP port; 0 picks a free one (printed on start)", check=within(0, 65535))
    asset: Path | None = opt(
        None,
        "the content: a volumetric video directory, .drc (+ .png) or .glb (docs/assets.md)",
        metavar="PATH",
        exists="path",
        default_text="the demo asset",
    )
    predictor: str = opt(
        "kalman",
        "default pose predictor; a client picks another in hello or live with set_predictor",
        more="Checked at start-up against the predictors that run live.",
    )
    fps: float = opt(30.0, "frames rendered and sent per second, steady", check=within(1, 240))
    codec: str = opt("vp8", "default video codec; a client's hello.codec wins", choices=CODECS)
    width: int = opt(640, "frame width when the client's hello gives none", check=even_at_least(16))
    height: int = opt(480, "frame height when the client's hello gives none", check=even_at_least(16))
    vfov_deg: float = opt(60.0, "vertical field of view when hello gives no views", check=within(1, 180, hi_open=True))
    backend: str = opt("auto", "OpenGL backend; auto: EGL, else OSMesa", choices=BACKENDS)
    lat_ms: float | None = opt(
        None,
        "fix the look-ahead (ms from the pose time) instead of aiming at the measured shown time",
        check=within(0, 10000),
        default_text="unset: the measured M2P",
    )
    lat_min_ms: float = opt(0.0, "lower bound of the measured look-ahead (target - pose time)", check=at_least(0))
    lat_max_ms: float = opt(250.0, "upper bound of the measured look-ahead", check=at_least(0))
    lat_init_ms: float = opt(50.0, "look-ahead until the first shown report", check=at_least(0))
    lat_window: int = opt(
        60, "samples in the sliding windows of M2P and of render start -> shown (2 s at 30 fps)", check=at_least(1)
    )
    lat_quantile: float = opt(0.5, "which quantile of the window is the estimate", check=within(0, 1))
    token: str | None = opt(None, "required on /ws and /metrics (?token= or Authorization: Bearer)", check=NOT_EMPTY)
    cert: Path | None = opt(
        None,
        "TLS certificate (PEM), with --key: serve https:// and wss:// (WebXR needs a secure context off localhost)",
        metavar="PEM",
        exists="file",
    )
    key: Path | None = opt(None, "TLS private key (PEM), with --cert", metavar="PEM", exists="file")
    ice_servers: tuple[IceServer, ...] = opt(
        (),
        "a STUN/TURN server for both peers (repeat for more): stun:HOST:PORT, turn:USER:PASS@HOST:PORT, several "
        "comma separated, or a JSON list of RTCIceServer objects",
        flag="--ice-server",
        metavar="URL",
        repeat=True,
        env_aliases=("VVCAST_ICE_SERVERS",),
        more="Used by the server's peer connection and handed to clients in welcome.ice_servers (below).",
    )
    turn_secret_file: Path | None = opt(
        None,
        "file with the TURN relay's shared secret (coturn static-auth-secret): TURN servers given without "
        "credentials get time-limited ones minted per session",
        metavar="PATH",
        check=SECRET_FILE,
        more="Read for each session, so a rotated file needs no restart.",
    )
    turn_secret: str | None = opt(
        None,
        "the same secret as a value, instead of the file; no command-line option: command lines are visible to "
        "every user of the machine (ps)",
        flag=None,
        env_name="VVCAST_TURN_SECRET",
        check=min_length(16),
        secret=True,
    )
    turn_ttl_s: int = opt(
        3600, "how long a minted TURN credential stays valid from the session's start, s", check=within(60, 604800)
    )
    loopback_ice: bool | None = opt(
        None,
        "offer 127.0.0.1 ICE candidates; auto: when bound to loopback or the machine has no other address",
        choices=("auto", "on", "off"),
        parse=parse_loopback_ice,
        default_text="auto",
    )
    bitrate_kbps: int = opt(2500, "video encoder target (start) bitrate, kbit/s", check=above(0))
    bitrate_min_kbps: int | None = opt(
        None,
        "lowest bitrate a session's quality controller may set, kbit/s",
        check=above(0),
        default_text="300 (or the target, if lower)",
        more="hello.bitrate_min_kbps narrows it; hello.adapt false fixes the bitrate at the target.",
    )
    bitrate_max_kbps: int | None = opt(
        None,
        "highest bitrate a session's quality controller may set, kbit/s",
        check=above(0),
        default_text="50000 (or the target, if higher)",
    )
    adapt: bool = opt(
        True, "sessions' quality controllers adapt size, rate and bitrate; off: as if hello said adapt false"
    )
    foveation: bool = opt(
        True, "send frames foveated when a client's hello asks; off: always whole (docs/foveation.md)"
    )
    content_viewport: bool = opt(
        True, "render only the content's box of each eye when a client's hello asks; off: always whole eyes"
    )
    pose_sync: bool = opt(
        True, "render just after a client's poses arrive when they come at the frame rate; off: the server's clock"
    )
    audio: bool = opt(
        True, "send the content's sound where it has some and a client's hello does not say no (docs/server.md)"
    )
    audio_delay_ms: float = opt(
        40.0,
        "the sound's own path to the client's ears (encode, network, the receiver's jitter buffer)",
        check=at_least(0),
        more="the sound of content time c is sent this much before the frame of c is shown",
    )
    frame_cache_mb: float = opt(
        256.0,
        "keep a volumetric video's decoded frames once for every session when the whole video fits in this many MB",
        check=at_least(0),
        more="`vvcast serve` decodes them as it starts, in the background. 0: never kept (decoded as played). "
        "/metrics: vvcast_decoded_frames_bytes.",
    )
    mesh_lod_error_px: float = opt(
        1.0,
        "draw each eye's mesh at the coarsest level of detail that looks within this many pixels of the full mesh",
        check=at_least(0),
        more="Levels built in the background at the lowest CPU priority (docs/rendering.md); 0: full detail always.",
    )
    max_message_bytes: int = opt(
        65536,
        "larger client messages get too_large",
        check=at_least(1),
        more="Beyond 16x that, or 1 MiB, the socket is closed.",
    )
    max_messages_per_s: int = opt(
        400,
        "client messages a second per session (a 120 Hz headset sends about 250)",
        check=at_least(1),
        more="A token bucket with a 1 s burst; over it: rate_limited, once a second.",
    )
    max_bytes_per_s: int = opt(
        262144,
        "client bytes a second per session (a 120 Hz headset sends about 40 KB/s)",
        check=at_least(1),
        more="A token bucket with a 1 s burst or one largest message; over it: rate_limited.",
    )
    flood_close_per_s: int = opt(2000, "refused messages within one second that end the session", check=at_least(1))
    hello_timeout_s: float = opt(
        10.0, "close a socket that has sent no hello by then", check=above(0), more="It gets timeout, then close 1008."
    )
    idle_timeout_s: float = opt(
        5.0, "close a session whose client sent nothing this long (clients answer each ping)", check=above(0)
    )
    heartbeat_s: float = opt(
        3.0,
        "WebSocket ping after this long without data; no pong within half of it drops the peer",
        check=above(0),
        more="A vanished client is gone within 1.5x that, while a network blackout as long survives.",
    )
    allowed_origins: tuple[str, ...] = opt(
        (),
        "browser origins allowed on /ws besides the server's own (e.g. https://app.example); repeat or comma separate",
        metavar="ORIGIN",
        repeat=True,
        check=ORIGINS,
        more="Clients that send no Origin (headset apps, vvcast replay) are allowed.",
    )
    metrics_token: str | None = opt(
        None, "a separate token for /metrics (e.g. for Prometheus)", check=NOT_EMPTY, default_text="the --token"
    )
    drain_s: float = opt(
        10.0,
        "on SIGTERM: stop taking sessions, ask clients to move (close 1012), wait this long at most; 0: close at once",
        check=at_least(0),
        more="While draining /readyz and /ws answer 503; the web client and vvcast replay --reconnect come back, "
        "through a front door to another node (docs/scale-out.md).",
    )
    max_sessions: int = opt(8, "concurrent sessions; more get HTTP 503", check=at_least(1))
    processes: int | None = opt(
        1,
        "render processes behind the one port: N, or auto (one per two cores, as many as the memory holds)",
        metavar="N|auto",
        check=at_least(1),
        parse=parse_processes,
        more="Above 1 this process is the front: it starts N workers on 127.0.0.1 and relays each new /ws to the "
        'least-loaded one; --max-sessions is the box\'s, split across them ("Several processes" below).',
    )
    nvenc_sessions: int | None = opt(
        None,
        "NVENC H.264 sessions at once per GPU; beyond them a session encodes with libx264",
        metavar="N|auto|unlimited",
        parse=parse_nvenc_sessions,
        default_text="auto",
        more="auto: 8 on a consumer (GeForce) card, as NVIDIA's driver allows, else unlimited. With --processes "
        'above 1 each GPU\'s sessions are split across the workers on it ("Several processes" below).',
    )
    max_width: int = opt(4608, "largest frame width a client may ask for (two Quest 3 eyes)", check=at_least(16))
    max_height: int = opt(2560, "largest frame height a client may ask for", check=at_least(16))
    ping_interval_s: float = opt(1.0, "clock-sync ping period", check=above(0))
    stats_interval_s: float = opt(1.0, "stats message period", check=above(0))
    static_dir: Path | None = opt(
        None, "the web client served at /", metavar="DIR", exists="dir", default_text="client_web/"
    )
    log_level: str = opt("info", "log level", choices=LOG_LEVELS)
    allow_degraded_rtc: bool = opt(
        False,
        "serve even when the installed aiortc lacks a private name the RTC seam (server/rtc) needs: each protection "
        "that needs it is switched off, logged and listed in /readyz (rtc_degraded)",
        more="Without it such an aiortc stops the server with the missing names; pin aiortc==1.17.2 (constraints.txt).",
    )

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, label: Callable[[str], str] | None = None) -> None:
        """Raise :class:`ConfigError` naming the first bad option; ``label(field)`` says how (default: its flag)."""
        check_values({f.name: getattr(self, f.name) for f in dataclasses.fields(self)}, label)

    @property
    def bitrate_bounds_kbps(self) -> tuple[int, int]:
        """The range each session's bitrate may move in (its quality controller, server/stream/quality.py): by
        default 300 kbit/s (or the target, if lower) to 50 Mbit/s (or the target, if higher)."""
        return _bitrate_bounds(self.bitrate_kbps, self.bitrate_min_kbps, self.bitrate_max_kbps)

    @property
    def is_loopback(self) -> bool:
        """Whether the server is bound to a loopback address only."""
        return is_loopback_host(self.host)

    def replace(self, **changes: Any) -> ServerConfig:
        return dataclasses.replace(self, **changes)


def _shown(value: Any) -> str:
    return repr(value) if isinstance(value, str) else show(value)


def _bitrate_bounds(target: int, lo: int | None, hi: int | None) -> tuple[int, int]:
    return (min(300, target) if lo is None else lo), (max(50_000, target) if hi is None else hi)


@functools.cache
def specs() -> dict[str, OptionSpec]:
    """Every option's spec, by ServerConfig field name, in the order declared."""
    return {f.name: _spec.field_spec(f) for f in dataclasses.fields(ServerConfig)}


@functools.cache
def field_types() -> dict[str, Any]:
    return typing.get_type_hints(ServerConfig)


def defaults() -> dict[str, Any]:
    return {f.name: f.default for f in dataclasses.fields(ServerConfig)}


def value_problem(name: str, value: Any) -> str | None:
    """What is wrong with ``value`` for option ``name`` on its own (its check), or None."""
    spec = specs()[name]
    if value is None or spec.check is None:
        return None
    return spec.check.problem(value)


def check_values(values: dict[str, Any], label: Callable[[str], str] | None = None) -> None:
    """Each value's own check, then the checks between options; ConfigError naming the option(s) by ``label``."""
    name_of = label or (lambda n: specs()[n].label)
    for name, value in values.items():
        spec = specs()[name]
        if spec.choices and spec.parse is None and value not in spec.choices:
            raise ConfigError(f"{name_of(name)}: {value!r} is not one of {', '.join(spec.choices)}")
        problem = value_problem(name, value)
        if problem is not None:
            # a list's check names the item; a secret is never shown
            shown = "" if isinstance(value, tuple) else "the value given " if spec.secret else _shown(value) + " "
            raise ConfigError(f"{name_of(name)}: {shown}{problem}")
    v = values
    if v["lat_min_ms"] > v["lat_max_ms"]:
        raise ConfigError(
            f"{name_of('lat_min_ms')} {show(v['lat_min_ms'])} is above {name_of('lat_max_ms')} {show(v['lat_max_ms'])}"
        )
    if (v["cert"] is None) != (v["key"] is None):
        given, missing = ("cert", "key") if v["key"] is None else ("key", "cert")
        raise ConfigError(f"{name_of(given)} needs {name_of(missing)}: give both a TLS certificate and its key")
    lo, hi = _bitrate_bounds(v["bitrate_kbps"], v["bitrate_min_kbps"], v["bitrate_max_kbps"])
    target = f"{name_of('bitrate_kbps')} {v['bitrate_kbps']}"
    if lo > v["bitrate_kbps"]:
        raise ConfigError(f"{name_of('bitrate_min_kbps')} {lo} is above {target}")
    if hi < v["bitrate_kbps"]:
        raise ConfigError(f"{name_of('bitrate_max_kbps')} {hi} is below {target}")
    if v["idle_timeout_s"] <= v["ping_interval_s"]:
        raise ConfigError(
            f"{name_of('idle_timeout_s')} {show(v['idle_timeout_s'])} must be longer than "
            f"{name_of('ping_interval_s')} {show(v['ping_interval_s'])} (clients answer each ping)"
        )
    if v["processes"] is not None and v["processes"] > v["max_sessions"]:
        raise ConfigError(
            f"{name_of('processes')} {v['processes']} is more than {name_of('max_sessions')} {v['max_sessions']}: "
            "a worker would have no room for a session"
        )
    if v["turn_secret"] is not None and v["turn_secret_file"] is not None:
        raise ConfigError(
            f"{name_of('turn_secret')} and {name_of('turn_secret_file')}: give the TURN secret one way, not both"
        )
