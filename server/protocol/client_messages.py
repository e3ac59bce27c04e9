"""Every message a client sends (docs/protocol.md, "Client -> server") as a typed value with ``parse`` (the
server's side: validation with the protocol's errors) and ``to_json`` (a client's side: the fake headset, tests).

Quaternions are scalar last ``(x, y, z, w)``; positions in metres; times are the client's clock in ms; poses are in
the convention that ``hello`` declares."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from server.protocol import fields as f
from server.protocol.constants import CODECS, CONVENTIONS, PROTOCOL_VERSION
from server.protocol.errors import ProtocolError
from server.protocol.fields import MessageLimits
from server.protocol.foveation import FoveationSettings

MIN_FPS = 1.0
MAX_FPS = 240.0
MIN_SCALE = 0.1
#: hello.prefer's values (server/stream/quality.py PREFERENCES)
PREFER = ("framerate", "resolution")
MAX_BITRATE_KBPS = 500_000
MAX_AUDIO_DELAY_MS = 1000.0


@dataclass(frozen=True)
class ViewSpec:
    """One eye as the client described it: a 4x4 OpenGL projection (row-major nested tuples, converted from the
    wire's column-major 16 numbers) or a vertical field of view (deg), and the eye offset in the head frame (m, in
    the client's convention)."""

    projection: tuple[tuple[float, ...], ...] | None
    vfov_deg: float | None
    eye_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def parse(cls, raw: Any, i: int) -> ViewSpec:
        where = f"views[{i}]"
        if not isinstance(raw, dict):
            raise f.bad("hello", where, f"expected an object, got a {f.json_kind(raw)}")
        projection = None
        vfov = None
        if raw.get("projection") is not None:
            flat = f.vector(raw, f"hello.{where}", "projection", 16)
            # column-major on the wire (as WebXR's XRView.projectionMatrix): element (r, c) is flat[c * 4 + r]
            projection = tuple(tuple(flat[c * 4 + r] for c in range(4)) for r in range(4))
            if projection[3][2] == 0 and projection[3][3] == 0:
                raise f.bad("hello", f"{where}.projection", "not a projection matrix (last row is zero)")
        elif raw.get("vfov_deg") is not None:
            vfov = f.required_number(raw, f"hello.{where}", "vfov_deg")
            if not 1 <= vfov < 180:
                raise f.bad("hello", f"{where}.vfov_deg", f"{vfov} is not in [1, 180)")
        else:
            raise f.bad("hello", where, "needs 'projection' (16 numbers) or 'vfov_deg'")
        offset = (0.0, 0.0, 0.0)
        if raw.get("eye_offset_m") is not None:
            offset = f.position3(raw, f"hello.{where}", "eye_offset_m", 1.0, "an eye more than 1 m from the head")
        return cls(projection, vfov, offset)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.projection is not None:
            out["projection"] = [self.projection[r][c] for c in range(4) for r in range(4)]
        else:
            out["vfov_deg"] = self.vfov_deg
        out["eye_offset_m"] = list(self.eye_offset_m)
        return out


@dataclass(frozen=True)
class Hello:
    """The session's first message: who the client is and what stream it wants."""

    TYPE: ClassVar[str] = "hello"
    version: int = PROTOCOL_VERSION
    client: str = "unknown"
    convention: str = "unity"
    width: int | None = None
    height: int | None = None
    views: tuple[ViewSpec, ...] | None = None
    predictor: str | None = None
    codec: str | None = None
    #: where the client's tracking origin is in the content's space (m, client convention): added to every pose
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: the frame rate asked for (Hz: the display's rate); None: the server's default
    fps: float | None = None
    #: resolution scale asked for, (0, 1]: the stream's frame is ``width x height`` times this (1: full resolution)
    scale: float = 1.0
    #: the range (kbit/s) the stream's bitrate may move in; None: the server's
    bitrate_min_kbps: int | None = None
    bitrate_max_kbps: int | None = None
    #: whether the server may step resolution, frame rate and bitrate to keep up (docs/protocol.md, quality)
    adapt: bool = True
    #: which gives way first when the box cannot keep up: "framerate" (the resolution gives way; the default) or
    #: "resolution" (the frame rate, down to 0.55 of the rate asked for; docs/protocol.md, quality)
    prefer: str = "framerate"
    #: foveated encoding asked for (docs/foveation.md); None: whole frames
    foveation: FoveationSettings | None = None
    #: only the content's box of each eye rendered and sent (docs/protocol.md, "Content viewport and depth")
    content_viewport: bool = False
    #: a coarse depth grid per eye with each frame (``frame.depth``)
    depth: bool = False
    #: the content's sound on the offer's audio m-line, where the content has sound (docs/protocol.md)
    audio: bool = True
    #: how long the client's sound takes from the server to its ears (ms: network, jitter buffer, output); None:
    #: the server's ``--audio-delay-ms``
    audio_delay_ms: float | None = None

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> Hello:
        version = f.required_integer(obj, "hello", "version", minimum=0)
        if version != PROTOCOL_VERSION:
            raise ProtocolError(
                "version",
                f"protocol version {version} is not supported (this server speaks version {PROTOCOL_VERSION})",
                "version",
            )
        client = f.printable(f.string(obj, "hello", "client", optional=True) or "") or "unknown"
        convention = f.string(obj, "hello", "convention", optional=True) or "unity"
        if convention not in CONVENTIONS:
            raise f.bad("hello", "convention", f"{convention!r} is not one of {', '.join(CONVENTIONS)}")
        width = f.integer(obj, "hello", "width", optional=True, minimum=16)
        height = f.integer(obj, "hello", "height", optional=True, minimum=16)
        if (width is None) != (height is None):
            raise f.bad("hello", "width" if width is None else "height", "give both width and height, or neither")
        if width is not None and height is not None:
            if width > limits.max_width or width % 2:
                raise f.bad("hello", "width", f"{width} must be even and at most {limits.max_width}")
            if height > limits.max_height or height % 2:
                raise f.bad("hello", "height", f"{height} must be even and at most {limits.max_height}")
        views = None
        if obj.get("views") is not None:
            raw = obj["views"]
            if not isinstance(raw, list) or not 1 <= len(raw) <= 2:
                raise f.bad("hello", "views", "expected an array of one or two views")
            views = tuple(ViewSpec.parse(v, i) for i, v in enumerate(raw))
            if len(views) == 2 and width is not None and width % 4:
                raise f.bad(
                    "hello", "width", f"{width}: with two views each eye gets half, so it must be a multiple of 4"
                )
        predictor = f.string(obj, "hello", "predictor", optional=True, max_len=64)
        codec = f.string(obj, "hello", "codec", optional=True, max_len=16)
        if codec is not None:
            codec = codec.lower()
            if codec not in CODECS:
                raise f.bad("hello", "codec", f"{codec!r} is not one of {', '.join(CODECS)}")
        origin = (0.0, 0.0, 0.0)
        if obj.get("origin_m") is not None:
            origin = f.position3(obj, "hello", "origin_m", 1000.0, "more than 1 km from the content")
        fps = f.number(obj, "hello", "fps", optional=True)
        if fps is not None and not MIN_FPS <= fps <= MAX_FPS:
            raise f.bad("hello", "fps", f"{fps} is not in {MIN_FPS:g}..{MAX_FPS:g}")
        scale = f.number(obj, "hello", "scale", optional=True)
        if scale is None:
            scale = 1.0
        elif not MIN_SCALE <= scale <= 1.0:
            raise f.bad("hello", "scale", f"{scale} is not in {MIN_SCALE:g}..1")
        lo = f.integer(obj, "hello", "bitrate_min_kbps", optional=True, minimum=50)
        hi = f.integer(obj, "hello", "bitrate_max_kbps", optional=True, minimum=50)
        if hi is not None and hi > MAX_BITRATE_KBPS:
            raise f.bad("hello", "bitrate_max_kbps", f"{hi} is over {MAX_BITRATE_KBPS}")
        if lo is not None and hi is not None and lo > hi:
            raise f.bad("hello", "bitrate_min_kbps", f"{lo} is above bitrate_max_kbps {hi}")
        adapt = f.boolean(obj, "hello", "adapt", True)
        prefer = f.string(obj, "hello", "prefer", optional=True, max_len=20) or "framerate"
        if prefer not in PREFER:
            raise f.bad("hello", "prefer", f"{prefer!r} is not one of {', '.join(PREFER)}")
        foveation = FoveationSettings.parse(obj.get("foveation"))
        content_viewport = f.boolean(obj, "hello", "content_viewport", False)
        depth = f.boolean(obj, "hello", "depth", False)
        audio = f.boolean(obj, "hello", "audio", True)
        audio_delay = f.number(obj, "hello", "audio_delay_ms", optional=True)
        if audio_delay is not None and not 0 <= audio_delay <= MAX_AUDIO_DELAY_MS:
            raise f.bad("hello", "audio_delay_ms", f"{audio_delay} is not in 0..{MAX_AUDIO_DELAY_MS:g}")
        return cls(
            version,
            client,
            convention,
            width,
            height,
            views,
            predictor,
            codec,
            origin,
            fps=fps,
            scale=scale,
            bitrate_min_kbps=lo,
            bitrate_max_kbps=hi,
            adapt=adapt,
            prefer=prefer,
            foveation=foveation,
            content_viewport=content_viewport,
            depth=depth,
            audio=audio,
            audio_delay_ms=audio_delay,
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "version": self.version, "client": self.client}
        out["convention"] = self.convention
        if self.width is not None and self.height is not None:
            out["width"], out["height"] = self.width, self.height
        if self.views is not None:
            out["views"] = [v.to_json() for v in self.views]
        if self.predictor is not None:
            out["predictor"] = self.predictor
        if self.codec is not None:
            out["codec"] = self.codec
        out["origin_m"] = list(self.origin_m)
        if self.fps is not None:
            out["fps"] = self.fps
        if self.scale != 1.0:
            out["scale"] = self.scale
        if self.bitrate_min_kbps is not None:
            out["bitrate_min_kbps"] = self.bitrate_min_kbps
        if self.bitrate_max_kbps is not None:
            out["bitrate_max_kbps"] = self.bitrate_max_kbps
        if not self.adapt:
            out["adapt"] = False
        if self.prefer != "framerate":
            out["prefer"] = self.prefer
        if self.foveation is not None:
            out["foveation"] = self.foveation.to_json()
        if self.content_viewport:
            out["content_viewport"] = True
        if self.depth:
            out["depth"] = True
        if not self.audio:
            out["audio"] = False
        if self.audio_delay_ms is not None:
            out["audio_delay_ms"] = self.audio_delay_ms
        return out


@dataclass(frozen=True)
class Offer:
    """The client's complete SDP offer (ICE gathering finished)."""

    TYPE: ClassVar[str] = "offer"
    sdp: str

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> Offer:
        sdp = f.required_string(obj, "offer", "sdp", max_len=limits.max_message_bytes)
        if not sdp.startswith("v=0"):
            raise f.bad("offer", "sdp", "not an SDP description (must start with 'v=0')")
        return cls(sdp)

    def to_json(self) -> dict[str, Any]:
        return {"type": self.TYPE, "sdp": self.sdp}


@dataclass(frozen=True)
class PoseMessage:
    """A head pose: ``orientation_xyzw`` (scalar last) re-normalised to unit length, in the client's convention;
    ``t_ms`` the client's clock when it was measured."""

    TYPE: ClassVar[str] = "pose"
    seq: int
    t_ms: float
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> PoseMessage:
        seq = f.required_integer(obj, "pose", "seq", minimum=0)
        t_ms = f.required_number(obj, "pose", "t_ms")
        position = f.position3(obj, "pose", "position", 1e5, "more than 100 km from the origin")
        q = f.unit_quaternion(f.vector(obj, "pose", "orientation", 4), "pose.orientation")
        return cls(seq, t_ms, position, q)

    def to_json(self) -> dict[str, Any]:
        return {
            "type": self.TYPE,
            "seq": self.seq,
            "t_ms": self.t_ms,
            "position": list(self.position_m),
            "orientation": list(self.orientation_xyzw),
        }


@dataclass(frozen=True)
class Shown:
    """Frame ``frame`` (its tag's number) reached the display at client time ``t_ms``; ``dropped``: it arrived
    then but too late for the time it was rendered for, and was not shown (its timing still tells the server
    when its frames arrive, so that the next ones are aimed later)."""

    TYPE: ClassVar[str] = "shown"
    frame: int
    t_ms: float
    dropped: bool = False

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> Shown:
        return cls(
            f.required_integer(obj, "shown", "frame"),
            f.required_number(obj, "shown", "t_ms"),
            f.boolean(obj, "shown", "dropped", False),
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "frame": self.frame, "t_ms": self.t_ms}
        if self.dropped:
            out["dropped"] = True
        return out


@dataclass(frozen=True)
class Pong:
    """The answer to the server's ``ping`` ``id``: ``client_ms`` is the client's clock when it received it."""

    TYPE: ClassVar[str] = "pong"
    id: int
    server_ms: float | None
    client_ms: float

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> Pong:
        return cls(
            f.required_integer(obj, "pong", "id"),
            f.number(obj, "pong", "server_ms", optional=True),
            f.required_number(obj, "pong", "client_ms"),
        )

    def to_json(self) -> dict[str, Any]:
        return {"type": self.TYPE, "id": self.id, "server_ms": self.server_ms, "client_ms": self.client_ms}


@dataclass(frozen=True)
class Ping:
    """A client's own ping; the server answers with a ``pong``."""

    TYPE: ClassVar[str] = "ping"
    id: int
    client_ms: float | None = None

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> Ping:
        return cls(f.required_integer(obj, "ping", "id"), f.number(obj, "ping", "client_ms", optional=True))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "id": self.id}
        if self.client_ms is not None:
            out["client_ms"] = self.client_ms
        return out


@dataclass(frozen=True)
class SetPredictor:
    """Switch this session's predictor live."""

    TYPE: ClassVar[str] = "set_predictor"
    name: str

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> SetPredictor:
        return cls(f.required_string(obj, "set_predictor", "name", max_len=64))

    def to_json(self) -> dict[str, Any]:
        return {"type": self.TYPE, "name": self.name}


@dataclass(frozen=True)
class SetLookahead:
    """Fix the look-ahead at ``lat_ms`` (ms), or None: back to the measured M2P."""

    TYPE: ClassVar[str] = "set_lookahead"
    lat_ms: float | None

    @classmethod
    def parse(cls, obj: dict[str, Any], limits: MessageLimits) -> SetLookahead:
        if "lat_ms" not in obj:
            raise f.bad("set_lookahead", "lat_ms", "missing (a number of ms, or null for the measured M2P)")
        lat = f.number(obj, "set_lookahead", "lat_ms", optional=True)
        if lat is not None and not 0 <= lat <= 10000:
            raise f.bad("set_lookahead", "lat_ms", f"{lat} is not in 0..10000")
        return cls(lat)

    def to_json(self) -> dict[str, Any]:
        return {"type": self.TYPE, "lat_ms": self.lat_ms}


ClientMessage = Hello | Offer | PoseMessage | Shown | Pong | Ping | SetPredictor | SetLookahead
CLIENT_MESSAGES: dict[str, type[ClientMessage]] = {
    cls.TYPE: cls for cls in (Hello, Offer, PoseMessage, Shown, Pong, Ping, SetPredictor, SetLookahead)
}


def parse_client_message(data: str | bytes, limits: MessageLimits | None = None) -> ClientMessage:
    """One client message from its WebSocket text, or ProtocolError saying what was wrong and where."""
    limits = limits or MessageLimits()
    obj = f.decode_json(data, limits)
    kind = obj["type"]
    cls = CLIENT_MESSAGES.get(kind)
    if cls is None:
        shown = kind if len(kind) <= 40 else kind[:40] + "..."
        raise ProtocolError(
            "unknown_type", f"unknown message type {shown!r}; expected one of {', '.join(CLIENT_MESSAGES)}", "type"
        )
    return cls.parse(obj, limits)
