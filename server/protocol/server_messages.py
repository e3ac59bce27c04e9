"""Every message the server sends (docs/protocol.md, "Server -> client") as a typed value with ``to_json`` (the
server's side) and ``parse`` (a client's side: the fake headset and the tests check the server with it).

Quaternions are scalar last ``(x, y, z, w)``, positions in metres, in the client's convention; times are in ms, on
the clock their name says (``server_ms``: the server's monotonic clock; ``*_t_ms``: the client's)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from server.protocol import fields as f
from server.protocol.constants import PROTOCOL_VERSION
from server.protocol.errors import ProtocolError
from server.protocol.fields import MessageLimits
from server.protocol.foveation import FoveationLayout
from server.protocol.ice_server import IceServer
from server.protocol.viewport import DepthGrid, ViewportBox, parse_viewport

#: the server's messages are not size-checked by their readers beyond this (a full ``stats`` is about 1 KB)
_SERVER_LIMITS = MessageLimits(max_message_bytes=1 << 20)


@dataclass(frozen=True)
class Welcome:
    """The answer to an accepted ``hello``: the session and the stream it will get."""

    TYPE: ClassVar[str] = "welcome"
    session: str
    predictor: str
    predictors: tuple[str, ...]
    fps: float
    codec: str
    width: int
    height: int
    lat_ms_fixed: float | None
    ice_servers: tuple[IceServer, ...]
    max_message_bytes: int
    max_messages_per_s: int
    server_ms: float
    version: int = PROTOCOL_VERSION
    #: the stream as it starts (``width``/``height``/``fps`` above are the frame it starts at): the full-resolution
    #: size asked for, the scale the frame is of it, the frame rate asked for, the bitrate range and start (kbit/s),
    #: and whether the server adapts them (docs/protocol.md, ``welcome``)
    stream: dict[str, Any] | None = None
    #: the content's sound as the session sends it on the offer's audio m-line: ``{"codec", "sample_rate",
    #: "channels"}``; None: no sound (the content has none, the hello or the server said no)
    audio: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        out = self._base_json()
        if self.stream is not None:
            out["stream"] = self.stream
        if self.audio is not None:
            out["audio"] = self.audio
        return out

    def _base_json(self) -> dict[str, Any]:
        return {
            "type": self.TYPE,
            "version": self.version,
            "session": self.session,
            "predictor": self.predictor,
            "predictors": list(self.predictors),
            "fps": self.fps,
            "codec": self.codec,
            "width": self.width,
            "height": self.height,
            "lat_ms_fixed": self.lat_ms_fixed,
            "ice_servers": [s.to_json() for s in self.ice_servers],
            "limits": {"max_message_bytes": self.max_message_bytes, "max_messages_per_s": self.max_messages_per_s},
            "server_ms": self.server_ms,
        }

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> Welcome:
        k = cls.TYPE
        predictors = obj.get("predictors")
        if not isinstance(predictors, list) or not all(isinstance(p, str) for p in predictors):
            raise f.bad(k, "predictors", "expected an array of strings")
        ice = obj.get("ice_servers") or []
        if not isinstance(ice, list):
            raise f.bad(k, "ice_servers", f"expected an array, got a {f.json_kind(ice)}")
        limits = obj.get("limits") or {}
        if not isinstance(limits, dict):
            raise f.bad(k, "limits", f"expected an object, got a {f.json_kind(limits)}")
        return cls(
            session=f.required_string(obj, k, "session"),
            predictor=f.required_string(obj, k, "predictor"),
            predictors=tuple(predictors),
            fps=f.required_number(obj, k, "fps"),
            codec=f.required_string(obj, k, "codec"),
            width=f.required_integer(obj, k, "width", minimum=1),
            height=f.required_integer(obj, k, "height", minimum=1),
            lat_ms_fixed=f.number(obj, k, "lat_ms_fixed", optional=True),
            ice_servers=tuple(s for s in (IceServer.from_json(e) for e in ice) if s is not None),
            max_message_bytes=f.integer(limits, "welcome.limits", "max_message_bytes", optional=True) or 0,
            max_messages_per_s=f.integer(limits, "welcome.limits", "max_messages_per_s", optional=True) or 0,
            server_ms=f.required_number(obj, k, "server_ms"),
            version=f.required_integer(obj, k, "version"),
            stream=_optional_object(obj, k, "stream"),
            audio=_optional_object(obj, k, "audio"),
        )


def _optional_object(obj: dict[str, Any], kind: str, name: str) -> dict[str, Any] | None:
    value = obj.get(name)
    if value is not None and not isinstance(value, dict):
        raise f.bad(kind, name, f"expected an object, got a {f.json_kind(value)}")
    return value


@dataclass(frozen=True)
class Answer:
    """The server's complete SDP answer (all its candidates included)."""

    TYPE: ClassVar[str] = "answer"
    sdp: str

    def to_json(self) -> dict[str, Any]:
        return {"type": self.TYPE, "sdp": self.sdp}

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> Answer:
        sdp = f.required_string(obj, cls.TYPE, "sdp", max_len=_SERVER_LIMITS.max_message_bytes)
        if not sdp.startswith("v=0"):
            raise f.bad(cls.TYPE, "sdp", "not an SDP description (must start with 'v=0')")
        return cls(sdp)


@dataclass(frozen=True)
class FrameMessage:
    """What one video frame was rendered for: sent just before the frame goes to the encoder.

    ``position_m``/``orientation_xyzw`` (scalar last) are the predicted pose in the client's convention at client
    time ``target_t_ms`` = ``pose_t_ms`` + ``lookahead_ms``; before the first pose ``pose_seq``, ``pose_t_ms`` and
    ``target_t_ms`` are None. ``server_ms`` is the server's clock when the encoder took the frame (None until then).
    ``content_frame`` is the index of the volumetric video's frame drawn into this video frame (it may be older than
    the playback time asked for when decoding falls behind); None for a static asset.
    """

    TYPE: ClassVar[str] = "frame"
    frame: int
    pose_seq: int | None
    pose_t_ms: float | None
    lookahead_ms: float
    target_t_ms: float | None
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]
    server_ms: float | None = None
    #: how the frame's eyes are packed (docs/foveation.md); None: a whole frame
    foveation: FoveationLayout | None = None
    #: the volumetric video's frame index drawn (0-based); None: a static asset
    content_frame: int | None = None
    #: the eyes' content boxes (server/protocol/viewport.py); None: whole eyes, an empty tuple: nothing to draw
    viewport: tuple[ViewportBox, ...] | None = None
    #: the coarse depth grid per eye, when the hello asked for ``depth``
    depth: DepthGrid | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "type": self.TYPE,
            "frame": self.frame,
            "pose_seq": self.pose_seq,
            "pose_t_ms": self.pose_t_ms,
            "lookahead_ms": self.lookahead_ms,
            "target_t_ms": self.target_t_ms,
            "position": list(self.position_m),
            "orientation": list(self.orientation_xyzw),
        }
        if self.server_ms is not None:
            out["server_ms"] = self.server_ms
        out["foveation"] = None if self.foveation is None else self.foveation.to_json()
        out["content_frame"] = self.content_frame
        if self.viewport is not None:
            out["viewport"] = [b.to_json() for b in self.viewport]
        if self.depth is not None:
            out["depth"] = self.depth.to_json()
        return out

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> FrameMessage:
        k = cls.TYPE
        position = f.vector(obj, k, "position", 3)
        orientation = f.vector(obj, k, "orientation", 4)
        if math.sqrt(sum(c * c for c in orientation)) < 1e-9:
            raise ProtocolError("bad_quaternion", "frame.orientation: a zero quaternion", "orientation")
        return cls(
            frame=f.required_integer(obj, k, "frame"),
            pose_seq=f.integer(obj, k, "pose_seq", optional=True),
            pose_t_ms=f.number(obj, k, "pose_t_ms", optional=True),
            lookahead_ms=f.required_number(obj, k, "lookahead_ms"),
            target_t_ms=f.number(obj, k, "target_t_ms", optional=True),
            position_m=position,  # type: ignore[arg-type]
            orientation_xyzw=orientation,  # type: ignore[arg-type]
            server_ms=f.number(obj, k, "server_ms", optional=True),
            foveation=None if obj.get("foveation") is None else FoveationLayout.parse(obj["foveation"]),
            content_frame=f.integer(obj, k, "content_frame", optional=True),
            viewport=parse_viewport(obj.get("viewport")),
            depth=DepthGrid.parse(obj.get("depth")),
        )


@dataclass(frozen=True)
class Stats:
    """About once a second: what the session measured (docs/protocol.md, ``stats``, says what each field means).

    Scalars are typed; the summaries (``m2p_ms``, ``tick_to_shown_ms``, ``pose_age_ms``, ``render_ms``,
    ``encode_ms``, ``registration_error``) are the JSON objects docs/protocol.md describes. Values not known yet are
    None."""

    TYPE: ClassVar[str] = "stats"
    fps: float
    frames_rendered: int
    frames_sent: int
    frames_dropped: int
    frames_dropped_stale: int
    frames_dropped_late: int
    m2p_ms: dict[str, Any]
    lookahead_ms: float
    lat_ms_fixed: float | None
    tick_to_shown_ms: dict[str, Any]
    predictor: str
    clock_offset_ms: float | None
    rtt_ms: float | None
    pose_age_ms: dict[str, Any]
    render_ms: dict[str, Any]
    encode_ms: dict[str, Any]
    bitrate_kbps: float | None
    registration_error: dict[str, Any]
    server_ms: float
    #: the quality controller's state: the stream's scale, size, frame rate and bitrate now, what it measured and
    #: why it last changed them (server/stream/quality.py; None from a server without one)
    quality: dict[str, Any] | None = None
    #: how the poses came: ``{"websocket", "datachannel", "late", "channel_open"}`` (server/session/pose_channel.py;
    #: None from a server that does not say)
    poses: dict[str, Any] | None = None
    #: the sound sent: ``{"frames_sent", "silent", "resyncs", "offset_ms"}`` (server/stream/audio_track.py; None
    #: when the session sends none)
    audio: dict[str, Any] | None = None
    #: the RTC seam's protections that a server run with --allow-degraded-rtc switched off (server/rtc/names.py);
    #: sent only when there are any
    rtc_degraded: tuple[str, ...] = ()
    #: fields of a newer server that this version does not know, kept so that nothing is lost
    extra: dict[str, Any] = field(default_factory=dict)

    _INTS: ClassVar[tuple[str, ...]] = (
        "frames_rendered",
        "frames_sent",
        "frames_dropped",
        "frames_dropped_stale",
        "frames_dropped_late",
    )
    _OBJECTS: ClassVar[tuple[str, ...]] = (
        "m2p_ms",
        "tick_to_shown_ms",
        "pose_age_ms",
        "render_ms",
        "encode_ms",
        "registration_error",
    )
    _OPTIONAL_NUMBERS: ClassVar[tuple[str, ...]] = ("lat_ms_fixed", "clock_offset_ms", "rtt_ms", "bitrate_kbps")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE}
        for name in self.__dataclass_fields__:
            if name not in ("extra", "rtc_degraded") and not (
                name in ("quality", "poses", "audio") and getattr(self, name) is None
            ):
                out[name] = getattr(self, name)
        if self.rtc_degraded:
            out["rtc_degraded"] = list(self.rtc_degraded)
        out.update(self.extra)
        return out

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> Stats:
        k = cls.TYPE
        values: dict[str, Any] = {}
        for name in cls._INTS:
            values[name] = f.required_integer(obj, k, name)
        for name in cls._OBJECTS:
            value = obj.get(name)
            if not isinstance(value, dict):
                raise f.bad(k, name, f"expected an object, got a {f.json_kind(value)}")
            values[name] = value
        for name in cls._OPTIONAL_NUMBERS:
            values[name] = f.number(obj, k, name, optional=True)
        values["fps"] = f.required_number(obj, k, "fps")
        values["lookahead_ms"] = f.required_number(obj, k, "lookahead_ms")
        values["predictor"] = f.required_string(obj, k, "predictor")
        values["server_ms"] = f.required_number(obj, k, "server_ms")
        values["quality"] = _optional_object(obj, k, "quality")
        values["poses"] = _optional_object(obj, k, "poses")
        values["audio"] = _optional_object(obj, k, "audio")
        degraded = obj.get("rtc_degraded", [])
        if not isinstance(degraded, list) or not all(isinstance(name, str) for name in degraded):
            raise f.bad(k, "rtc_degraded", "expected a list of protection names")
        values["rtc_degraded"] = tuple(degraded)
        known = set(cls.__dataclass_fields__) | {"type"}
        return cls(**values, extra={key: v for key, v in obj.items() if key not in known})


@dataclass(frozen=True)
class ServerPing:
    """The server's ping ``id`` at its clock ``server_ms``; the client answers with a ``pong``."""

    TYPE: ClassVar[str] = "ping"
    id: int
    server_ms: float

    def to_json(self) -> dict[str, Any]:
        return {"type": self.TYPE, "id": self.id, "server_ms": self.server_ms}

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> ServerPing:
        return cls(f.required_integer(obj, cls.TYPE, "id"), f.required_number(obj, cls.TYPE, "server_ms"))


@dataclass(frozen=True)
class ServerPong:
    """The server's answer to a client's ``ping``: ``client_ms`` echoed (when given), ``server_ms`` at receipt."""

    TYPE: ClassVar[str] = "pong"
    id: int
    server_ms: float
    client_ms: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "id": self.id, "server_ms": self.server_ms}
        if self.client_ms is not None:
            out["client_ms"] = self.client_ms
        return out

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> ServerPong:
        k = cls.TYPE
        return cls(
            f.required_integer(obj, k, "id"),
            f.required_number(obj, k, "server_ms"),
            f.number(obj, k, "client_ms", optional=True),
        )


@dataclass(frozen=True)
class ErrorMessage:
    """A refused message: ``code`` (docs/protocol.md's list), ``reason``, ``ref`` (the type or field concerned)."""

    TYPE: ClassVar[str] = "error"
    code: str
    reason: str
    ref: str | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "code": self.code, "reason": self.reason}
        if self.ref is not None:
            out["ref"] = self.ref
        return out

    @classmethod
    def of(cls, err: ProtocolError) -> ErrorMessage:
        """The ``error`` message that answers ``err``."""
        return cls(err.code, err.reason, err.ref)

    @classmethod
    def parse(cls, obj: dict[str, Any]) -> ErrorMessage:
        k = cls.TYPE
        return cls(
            f.required_string(obj, k, "code", max_len=64),
            f.required_string(obj, k, "reason", max_len=4096),
            f.string(obj, k, "ref", optional=True, max_len=200),
        )


ServerMessage = Welcome | Answer | FrameMessage | Stats | ServerPing | ServerPong | ErrorMessage
SERVER_MESSAGES: dict[str, type[ServerMessage]] = {
    cls.TYPE: cls for cls in (Welcome, Answer, FrameMessage, Stats, ServerPing, ServerPong, ErrorMessage)
}


def parse_server_message(data: str | bytes) -> ServerMessage:
    """One server message from its WebSocket text, or ProtocolError saying what was wrong and where."""
    obj = f.decode_json(data, _SERVER_LIMITS)
    cls = SERVER_MESSAGES.get(obj["type"])
    if cls is None:
        raise ProtocolError("unknown_type", f"unknown server message type {obj['type'][:40]!r}", "type")
    return cls.parse(obj)
