"""Parsing and validation of every client message of docs/protocol.md into dataclasses.

:func:`parse_message` either returns one of the message dataclasses or raises :class:`ProtocolError` with the
protocol's error ``code``, a ``reason`` that says what was wrong and where, and ``ref`` (the message type or
the field concerned). Quaternions are scalar last ``(x, y, z, w)``; times are the client's clock in ms."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

PROTOCOL_VERSION = 1
QUATERNION_NORM_TOLERANCE = 1e-3
CONVENTIONS = ("unity", "webxr")
CODECS = ("vp8", "h264")


class ProtocolError(Exception):
    """A refused message: ``code`` (docs/protocol.md's list), ``reason`` (human readable), ``ref``."""

    def __init__(self, code: str, reason: str, ref: str | None = None) -> None:
        super().__init__(f"{code}: {reason}")
        self.code = code
        self.reason = reason
        self.ref = ref

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "error", "code": self.code, "reason": self.reason}
        if self.ref is not None:
            out["ref"] = self.ref
        return out


@dataclass(frozen=True)
class MessageLimits:
    max_message_bytes: int = 65536
    max_width: int = 3840
    max_height: int = 2160


@dataclass(frozen=True)
class ViewSpec:
    """One eye as the client described it: a 4x4 OpenGL projection (row-major nested tuples, converted from
    the wire's column-major 16 numbers) or a vertical field of view, and the eye offset in the head frame (m,
    in the client's convention)."""

    projection: tuple[tuple[float, ...], ...] | None
    vfov_deg: float | None
    eye_offset_m: tuple[float, float, float]


@dataclass(frozen=True)
class Hello:
    version: int
    client: str
    convention: str
    width: int | None
    height: int | None
    views: tuple[ViewSpec, ...] | None
    predictor: str | None
    codec: str | None
    #: where the client's tracking origin is in the content's space (m, client convention): added to every pose
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Offer:
    sdp: str


@dataclass(frozen=True)
class PoseMessage:
    """A head pose: ``orientation_xyzw`` re-normalised to unit length, in the client's convention."""

    seq: int
    t_ms: float
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True)
class Shown:
    frame: int
    t_ms: float


@dataclass(frozen=True)
class Pong:
    id: int
    server_ms: float | None
    client_ms: float


@dataclass(frozen=True)
class Ping:
    id: int
    client_ms: float | None


@dataclass(frozen=True)
class SetPredictor:
    name: str


@dataclass(frozen=True)
class SetLookahead:
    lat_ms: float | None


Message = Hello | Offer | PoseMessage | Shown | Pong | Ping | SetPredictor | SetLookahead


def decode_json(data: str | bytes, limits: MessageLimits) -> dict[str, Any]:
    """The message's JSON object, or ProtocolError (too_large, not_json, not_object, bad_type)."""
    if isinstance(data, bytes | bytearray):
        raise ProtocolError("not_json", "binary WebSocket frame; every message is a JSON text frame")
    size = len(data) if len(data) * 4 <= limits.max_message_bytes else len(data.encode("utf-8", "replace"))
    if size > limits.max_message_bytes:
        raise ProtocolError(
            "too_large", f"message of {size} bytes is over the limit of {limits.max_message_bytes} bytes"
        )
    try:
        obj = json.loads(data)
    except json.JSONDecodeError as exc:
        raise ProtocolError("not_json", f"malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise ProtocolError("not_json", "JSON nested too deeply") from None
    if not isinstance(obj, dict):
        raise ProtocolError("not_object", f"a message must be a JSON object, not {_json_kind(obj)}")
    kind = obj.get("type")
    if not isinstance(kind, str):
        what = "missing" if "type" not in obj else f"a {_json_kind(kind)}, not a string"
        raise ProtocolError("bad_type", f"field 'type' is {what}", "type")
    return obj


def parse_message(data: str | bytes, limits: MessageLimits | None = None) -> Message:
    limits = limits or MessageLimits()
    obj = decode_json(data, limits)
    kind = obj["type"]
    parser = _PARSERS.get(kind)
    if parser is None:
        shown = kind if len(kind) <= 40 else kind[:40] + "..."
        raise ProtocolError(
            "unknown_type", f"unknown message type {shown!r}; expected one of {', '.join(_PARSERS)}", "type"
        )
    return parser(obj, limits)


# ---- field helpers ---------------------------------------------------------------------------------------


def _json_kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int | float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__


def _bad(kind: str, field: str, what: str) -> ProtocolError:
    return ProtocolError("bad_field", f"{kind}.{field}: {what}", field)


def _number(obj: dict[str, Any], kind: str, field: str, *, optional: bool = False) -> float | None:
    if field not in obj or (optional and obj[field] is None):
        if optional:
            return None
        raise _bad(kind, field, "missing")
    value = obj[field]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _bad(kind, field, f"expected a number, got a {_json_kind(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise _bad(kind, field, f"{value} is not a finite number")
    return value


def _required_number(obj: dict[str, Any], kind: str, field: str) -> float:
    value = _number(obj, kind, field)
    assert value is not None
    return value


def _integer(obj: dict[str, Any], kind: str, field: str, *, optional: bool = False, minimum: int = 0) -> int | None:
    if field not in obj or (optional and obj[field] is None):
        if optional:
            return None
        raise _bad(kind, field, "missing")
    value = obj[field]
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(kind, field, f"expected an integer, got {_json_kind(value)} {value!r}"[:200])
    if value < minimum:
        raise _bad(kind, field, f"{value} is below {minimum}")
    return value


def _string(obj: dict[str, Any], kind: str, field: str, *, optional: bool = False, max_len: int = 200) -> str | None:
    if field not in obj or (optional and obj[field] is None):
        if optional:
            return None
        raise _bad(kind, field, "missing")
    value = obj[field]
    if not isinstance(value, str):
        raise _bad(kind, field, f"expected a string, got a {_json_kind(value)}")
    if len(value) > max_len:
        raise _bad(kind, field, f"longer than {max_len} characters")
    return value


def _vector(obj: dict[str, Any], kind: str, field: str, n: int) -> tuple[float, ...]:
    if field not in obj:
        raise _bad(kind, field, "missing")
    value = obj[field]
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} items" if isinstance(value, list) else f"a {_json_kind(value)}"
        raise _bad(kind, field, f"expected an array of {n} numbers, got {got}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise _bad(kind, f"{field}[{i}]", f"expected a number, got a {_json_kind(v)}")
        f = float(v)
        if not math.isfinite(f):
            raise _bad(kind, f"{field}[{i}]", f"{f} is not a finite number")
        out.append(f)
    return tuple(out)


def unit_quaternion(q: tuple[float, ...], where: str) -> tuple[float, float, float, float]:
    """``q`` re-normalised; ProtocolError ``bad_quaternion`` when its norm is not within 1e-3 of 1."""
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ProtocolError(
            "bad_quaternion",
            f"{where}: norm {norm:.6g} is not within {QUATERNION_NORM_TOLERANCE:g} of 1 (scalar-last [x, y, z, w])",
            where.rpartition(".")[2],
        )
    x, y, z, w = (c / norm for c in q)
    return (x, y, z, w)


# ---- one parser per message type ------------------------------------------------------------------------


def _hello(obj: dict[str, Any], limits: MessageLimits) -> Hello:
    version = _integer(obj, "hello", "version", minimum=0)
    assert version is not None
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            "version",
            f"protocol version {version} is not supported (this server speaks version {PROTOCOL_VERSION})",
            "version",
        )
    client = _string(obj, "hello", "client", optional=True) or "unknown"
    convention = _string(obj, "hello", "convention", optional=True) or "unity"
    if convention not in CONVENTIONS:
        raise _bad("hello", "convention", f"{convention!r} is not one of {', '.join(CONVENTIONS)}")
    width = _integer(obj, "hello", "width", optional=True, minimum=16)
    height = _integer(obj, "hello", "height", optional=True, minimum=16)
    if (width is None) != (height is None):
        raise _bad("hello", "width" if width is None else "height", "give both width and height, or neither")
    if width is not None and height is not None:
        if width > limits.max_width or width % 2:
            raise _bad("hello", "width", f"{width} must be even and at most {limits.max_width}")
        if height > limits.max_height or height % 2:
            raise _bad("hello", "height", f"{height} must be even and at most {limits.max_height}")
    views = None
    if obj.get("views") is not None:
        raw = obj["views"]
        if not isinstance(raw, list) or not 1 <= len(raw) <= 2:
            raise _bad("hello", "views", "expected an array of one or two views")
        views = tuple(_view(v, i) for i, v in enumerate(raw))
        if len(views) == 2 and width is not None and width % 4:
            raise _bad("hello", "width", f"{width}: with two views each eye gets half, so it must be a multiple of 4")
    predictor = _string(obj, "hello", "predictor", optional=True, max_len=64)
    codec = _string(obj, "hello", "codec", optional=True, max_len=16)
    if codec is not None:
        codec = codec.lower()
        if codec not in CODECS:
            raise _bad("hello", "codec", f"{codec!r} is not one of {', '.join(CODECS)}")
    origin = (0.0, 0.0, 0.0)
    if obj.get("origin_m") is not None:
        ox, oy, oz = _vector(obj, "hello", "origin_m", 3)
        if max(abs(ox), abs(oy), abs(oz)) > 1000.0:
            raise _bad("hello", "origin_m", "more than 1 km from the content")
        origin = (ox, oy, oz)
    return Hello(version, client, convention, width, height, views, predictor, codec, origin)


def _view(raw: Any, i: int) -> ViewSpec:
    where = f"views[{i}]"
    if not isinstance(raw, dict):
        raise _bad("hello", where, f"expected an object, got a {_json_kind(raw)}")
    projection = None
    vfov = None
    if raw.get("projection") is not None:
        flat = _vector(raw, f"hello.{where}", "projection", 16)
        # column-major on the wire (as WebXR's XRView.projectionMatrix): element (r, c) is flat[c * 4 + r]
        projection = tuple(tuple(flat[c * 4 + r] for c in range(4)) for r in range(4))
        if projection[3][2] == 0 and projection[3][3] == 0:
            raise _bad("hello", f"{where}.projection", "not a projection matrix (last row is zero)")
    elif raw.get("vfov_deg") is not None:
        vfov = _number(raw, f"hello.{where}", "vfov_deg")
        assert vfov is not None
        if not 1 <= vfov < 180:
            raise _bad("hello", f"{where}.vfov_deg", f"{vfov} is not in [1, 180)")
    else:
        raise _bad("hello", where, "needs 'projection' (16 numbers) or 'vfov_deg'")
    offset = (0.0, 0.0, 0.0)
    if raw.get("eye_offset_m") is not None:
        x, y, z = _vector(raw, f"hello.{where}", "eye_offset_m", 3)
        if max(abs(x), abs(y), abs(z)) > 1.0:
            raise _bad("hello", f"{where}.eye_offset_m", "an eye more than 1 m from the head")
        offset = (x, y, z)
    return ViewSpec(projection, vfov, offset)


def _offer(obj: dict[str, Any], limits: MessageLimits) -> Offer:
    sdp = _string(obj, "offer", "sdp", max_len=limits.max_message_bytes)
    assert sdp is not None
    if not sdp.startswith("v=0"):
        raise _bad("offer", "sdp", "not an SDP description (must start with 'v=0')")
    return Offer(sdp)


def _pose(obj: dict[str, Any], limits: MessageLimits) -> PoseMessage:
    seq = _integer(obj, "pose", "seq", minimum=0)
    t_ms = _required_number(obj, "pose", "t_ms")
    px, py, pz = _vector(obj, "pose", "position", 3)
    if max(abs(px), abs(py), abs(pz)) > 1e5:
        raise _bad("pose", "position", "more than 100 km from the origin")
    q = unit_quaternion(_vector(obj, "pose", "orientation", 4), "pose.orientation")
    assert seq is not None
    return PoseMessage(seq, t_ms, (px, py, pz), q)


def _shown(obj: dict[str, Any], limits: MessageLimits) -> Shown:
    frame = _integer(obj, "shown", "frame", minimum=0)
    assert frame is not None
    return Shown(frame, _required_number(obj, "shown", "t_ms"))


def _pong(obj: dict[str, Any], limits: MessageLimits) -> Pong:
    ident = _integer(obj, "pong", "id", minimum=0)
    assert ident is not None
    return Pong(ident, _number(obj, "pong", "server_ms", optional=True), _required_number(obj, "pong", "client_ms"))


def _ping(obj: dict[str, Any], limits: MessageLimits) -> Ping:
    ident = _integer(obj, "ping", "id", minimum=0)
    assert ident is not None
    return Ping(ident, _number(obj, "ping", "client_ms", optional=True))


def _set_predictor(obj: dict[str, Any], limits: MessageLimits) -> SetPredictor:
    name = _string(obj, "set_predictor", "name", max_len=64)
    assert name is not None
    return SetPredictor(name)


def _set_lookahead(obj: dict[str, Any], limits: MessageLimits) -> SetLookahead:
    if "lat_ms" not in obj:
        raise _bad("set_lookahead", "lat_ms", "missing (a number of ms, or null for the measured M2P)")
    lat = _number(obj, "set_lookahead", "lat_ms", optional=True)
    if lat is not None and not 0 <= lat <= 10000:
        raise _bad("set_lookahead", "lat_ms", f"{lat} is not in 0..10000")
    return SetLookahead(lat)


_PARSERS = {
    "hello": _hello,
    "offer": _offer,
    "pose": _pose,
    "shown": _shown,
    "pong": _pong,
    "ping": _ping,
    "set_predictor": _set_predictor,
    "set_lookahead": _set_lookahead,
}

MESSAGE_TYPES = tuple(_PARSERS)
