"""Reading one JSON message's fields with the protocol's errors: each reader names the message and the field
(``hello.width: expected an integer, got string '640'``), refuses NaN and Inf, and says what it wanted."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from predictor import quaternion_floats
from server.protocol.constants import QUATERNION_NORM_TOLERANCE
from server.protocol.errors import ProtocolError


@dataclass(frozen=True)
class MessageLimits:
    """Bounds a server puts on what it reads (bytes of one message, pixels of a frame)."""

    max_message_bytes: int = 65536
    max_width: int = 4608  # a Quest 3's two 2064-pixel eyes side by side, with room
    max_height: int = 2560


def json_kind(value: Any) -> str:
    """The JSON name of a decoded value's kind, for error messages."""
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
        obj = json.loads(data, parse_int=_bounded_int, parse_float=_bounded_float)
    except ProtocolError:
        raise
    except json.JSONDecodeError as exc:
        raise ProtocolError("not_json", f"malformed JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise ProtocolError("not_json", "JSON nested too deeply") from None
    except ValueError as exc:  # e.g. Python's own limit on integer digits
        raise ProtocolError("not_json", f"malformed JSON: {str(exc)[:120]}") from None
    if not isinstance(obj, dict):
        raise ProtocolError("not_object", f"a message must be a JSON object, not {json_kind(obj)}")
    kind = obj.get("type")
    if not isinstance(kind, str):
        what = "missing" if "type" not in obj else f"a {json_kind(kind)}, not a string"
        raise ProtocolError("bad_type", f"field 'type' is {what}", "type")
    return obj


#: longest number literal read (digits, sign, point and exponent): far more than any double needs
MAX_NUMBER_CHARS = 40


def _bounded_int(text: str) -> int:
    if len(text) > MAX_NUMBER_CHARS:
        raise ProtocolError("not_json", f"a number of {len(text)} characters (at most {MAX_NUMBER_CHARS})")
    return int(text)


def _bounded_float(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise ProtocolError("not_json", f"a number of {len(text)} characters (at most {MAX_NUMBER_CHARS})")
    return float(text)


def printable(text: str, max_len: int = 64) -> str:
    """``text`` with control and other non-printing characters removed, at most ``max_len`` long: safe to log."""
    return "".join(c for c in text if c.isprintable())[:max_len]


def bad(kind: str, field: str, what: str) -> ProtocolError:
    """A ``bad_field`` error for ``kind.field``."""
    return ProtocolError("bad_field", f"{kind}.{field}: {what}", field)


def number(obj: dict[str, Any], kind: str, field: str, *, optional: bool = False) -> float | None:
    """A finite number; None when ``optional`` and missing or null."""
    if field not in obj or (optional and obj[field] is None):
        if optional:
            return None
        raise bad(kind, field, "missing")
    value = obj[field]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise bad(kind, field, f"expected a number, got a {json_kind(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise bad(kind, field, f"{value} is not a finite number")
    return value


def required_number(obj: dict[str, Any], kind: str, field: str) -> float:
    value = number(obj, kind, field)
    assert value is not None
    return value


def integer(obj: dict[str, Any], kind: str, field: str, *, optional: bool = False, minimum: int = 0) -> int | None:
    """An integer >= ``minimum`` (a float with no fraction counts); None when ``optional`` and missing or null."""
    if field not in obj or (optional and obj[field] is None):
        if optional:
            return None
        raise bad(kind, field, "missing")
    value = obj[field]
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise bad(kind, field, f"expected an integer, got {json_kind(value)} {value!r}"[:200])
    if value < minimum:
        raise bad(kind, field, f"{value} is below {minimum}")
    if len(str(value)) > MAX_NUMBER_CHARS:  # a float such as 1e40: its integer could not be read back (decode_json)
        raise bad(kind, field, f"{value:.3g} has more than {MAX_NUMBER_CHARS} digits")
    return value


def required_integer(obj: dict[str, Any], kind: str, field: str, *, minimum: int = 0) -> int:
    value = integer(obj, kind, field, minimum=minimum)
    assert value is not None
    return value


def boolean(obj: dict[str, Any], kind: str, field: str, default: bool) -> bool:
    """A JSON boolean; ``default`` when missing or null."""
    value = obj.get(field)
    if value is None:
        return default
    if not isinstance(value, bool):
        raise bad(kind, field, f"expected a boolean, got a {json_kind(value)}")
    return value


def string(obj: dict[str, Any], kind: str, field: str, *, optional: bool = False, max_len: int = 200) -> str | None:
    """A string of at most ``max_len`` characters; None when ``optional`` and missing or null."""
    if field not in obj or (optional and obj[field] is None):
        if optional:
            return None
        raise bad(kind, field, "missing")
    value = obj[field]
    if not isinstance(value, str):
        raise bad(kind, field, f"expected a string, got a {json_kind(value)}")
    if len(value) > max_len:
        raise bad(kind, field, f"longer than {max_len} characters")
    return value


def required_string(obj: dict[str, Any], kind: str, field: str, *, max_len: int = 200) -> str:
    value = string(obj, kind, field, max_len=max_len)
    assert value is not None
    return value


def vector(obj: dict[str, Any], kind: str, field: str, n: int) -> tuple[float, ...]:
    """An array of ``n`` finite numbers."""
    if field not in obj:
        raise bad(kind, field, "missing")
    value = obj[field]
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} items" if isinstance(value, list) else f"a {json_kind(value)}"
        raise bad(kind, field, f"expected an array of {n} numbers, got {got}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise bad(kind, f"{field}[{i}]", f"expected a number, got a {json_kind(v)}")
        f = float(v)
        if not math.isfinite(f):
            raise bad(kind, f"{field}[{i}]", f"{f} is not a finite number")
        out.append(f)
    return tuple(out)


def position3(obj: dict[str, Any], kind: str, field: str, limit_m: float, what: str) -> tuple[float, float, float]:
    """A position (m): 3 finite numbers, none beyond ``limit_m`` (else ``bad_field`` with ``what``)."""
    x, y, z = vector(obj, kind, field, 3)
    if max(abs(x), abs(y), abs(z)) > limit_m:
        raise bad(kind, field, what)
    return (x, y, z)


def unit_quaternion(q: tuple[float, ...], where: str) -> tuple[float, float, float, float]:
    """``q`` (scalar last x, y, z, w) re-normalised; ProtocolError ``bad_quaternion`` when its norm is not within
    1e-3 of 1."""
    norm = quaternion_floats.norm(q)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ProtocolError(
            "bad_quaternion",
            f"{where}: norm {norm:.6g} is not within {QUATERNION_NORM_TOLERANCE:g} of 1 (scalar-last [x, y, z, w])",
            where.rpartition(".")[2],
        )
    return quaternion_floats.normalise(q)
