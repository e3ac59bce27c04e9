"""Reading one option's value from the text a user wrote (a command-line argument or an environment variable),
by the type of its ServerConfig field; and the value formats that need more than a type (ICE servers, origins)."""

from __future__ import annotations

import ipaddress
import json
import math
import types
import typing
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from server.config.spec import ConfigError, OptionSpec
from server.protocol.ice_server import IceServer

TRUE_WORDS = ("true", "1", "yes", "on")
FALSE_WORDS = ("false", "0", "no", "off")
UNSET_WORDS = ("none", "null")


def optional(kind: Any) -> tuple[Any, bool]:
    """``(T, True)`` for ``T | None``, else ``(kind, False)``."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return kind, False


def to_bool(text: str, label: str) -> bool:
    low = text.strip().lower()
    if low in TRUE_WORDS:
        return True
    if low in FALSE_WORDS:
        return False
    raise ConfigError(f"{label}: {text!r} is not a boolean ({'/'.join(TRUE_WORDS)} or {'/'.join(FALSE_WORDS)})")


def parse_text(kind: Any, spec: OptionSpec, text: str, label: str) -> Any:
    """The value of ``text`` for a field of type ``kind``; ConfigError naming ``label`` when it is not one."""
    if spec.parse is not None:
        return spec.parse(text, label)
    kind, can_be_none = optional(kind)
    if can_be_none and text.strip().lower() in UNSET_WORDS:
        return None
    if spec.choices:
        if text not in spec.choices:
            raise ConfigError(f"{label}: {text!r} is not one of {', '.join(spec.choices)}")
        return text
    if kind is bool:
        return to_bool(text, label)
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{label}: {text!r} is not a whole number") from None
    if kind is float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ConfigError(f"{label}: {text!r} is not a number")
        return value
    if kind is Path:
        return Path(text)
    if kind is str:
        return text
    if kind == tuple[IceServer, ...]:
        return parse_ice_servers(text, label)
    if kind == tuple[str, ...]:
        return tuple(part.strip() for part in text.split(",") if part.strip())
    raise TypeError(f"{label}: no reader for options of type {kind}")


def show(value: Any) -> str:
    """A value as the docs and --help write it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return ", ".join(show(v) for v in value) if value else "none"
    if isinstance(value, IceServer):
        return " ".join(value.urls)
    return "unset" if value is None else str(value)


def is_loopback_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def is_origin(text: str) -> bool:
    parts = urlsplit(text)
    return parts.scheme in ("http", "https") and bool(parts.hostname) and parts.path in ("", "/") and not parts.query


def parse_loopback_ice(text: str, label: str) -> bool | None:
    """``auto`` (None: decide from the address bound), ``on``/``off``, or any boolean word."""
    if text.strip().lower() == "auto":
        return None
    try:
        return to_bool(text, label)
    except ConfigError:
        raise ConfigError(f"{label}: {text!r} is not one of auto, on, off") from None


def parse_processes(text: str, label: str) -> int | None:
    """``auto`` (None: decided at start from the cores and memory found, server.web.box.sizing) or a whole number."""
    if text.strip().lower() == "auto":
        return None
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"{label}: {text!r} is not a whole number or auto") from None


#: ``--nvenc-sessions unlimited`` (more NVENC sessions than any box opens; server/web/box/gpus.py's UNLIMITED)
NVENC_UNLIMITED = 1 << 30


def parse_nvenc_sessions(text: str, label: str) -> int | None:
    """``auto`` (None: from the GPU's name), ``unlimited``, or a whole number >= 0 (0: never NVENC)."""
    word = text.strip().lower()
    if word == "auto":
        return None
    if word == "unlimited":
        return NVENC_UNLIMITED
    try:
        n = int(word)
    except ValueError:
        raise ConfigError(f"{label}: {text!r} is not a whole number, auto or unlimited") from None
    if n < 0:
        raise ConfigError(f"{label}: {text!r} is negative: give 0 or more, auto or unlimited")
    return n


def parse_ice_servers(text: str, where: str = "--ice-server") -> tuple[IceServer, ...]:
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
        if not isinstance(data, list):
            raise ConfigError(f"{where}: expected a JSON list of objects with 'urls'")
        servers = []
        for i, entry in enumerate(data):
            if not isinstance(entry, dict) or "urls" not in entry:
                raise ConfigError(f"{where}[{i}]: expected an object with 'urls'")
            urls = entry["urls"]
            urls = (urls,) if isinstance(urls, str) else tuple(urls) if isinstance(urls, list) else ()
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
