"""The private aiortc and aioice names the seam uses, by the protection each one serves, and their start-up check.

A protection is one thing vvcast changes in aiortc's behaviour (the DTLS cap, the key-frame throttle, ...). Each
lists the private names it reaches for: attributes, name-mangled instance attributes (found in the ``__init__``
that sets them, without building the object), and the parameters of the functions it wraps or calls. When a name is
missing (another aiortc), :func:`require` raises :class:`RtcSeamError` with the installed versions, the missing
names and what to do; after :func:`allow_degraded` it logs the protection as switched off instead, and
:func:`switched_off` lists it (``/readyz`` shows that list)."""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

LOG = logging.getLogger("vvcast.rtc")

DTLS_CAP = "dtls-cap"
LOOPBACK_ICE = "loopback-ice"
ENCODER_TUNING = "encoder-tuning"
BITRATE_RANGE = "bitrate-range"
BITRATE_CONTROL = "bitrate-control"
KEYFRAME_THROTTLE = "keyframe-throttle"
RETRANSMIT_LIMIT = "retransmit-limit"
VIDEO_RECOVERY = "video-recovery"

#: what each protection does, for the log line when it is switched off
PROTECTIONS: dict[str, str] = {
    DTLS_CAP: "DTLS capped at 1.2 (newer OpenSSL's DTLS 1.3 hello does not fit aiortc's datagrams)",
    LOOPBACK_ICE: "loopback ICE host candidates (peers on one machine without another address)",
    ENCODER_TUNING: "the encoder factory's tuning: VP8 without the denoiser, x264 with a VBV at the real frame rate, "
    "NVENC",
    BITRATE_RANGE: "the configured start/min/max video bitrate (aiortc's own range is used)",
    BITRATE_CONTROL: "the quality controller's per-session bitrate target (REMB alone sets the rate)",
    KEYFRAME_THROTTLE: "key frames on request at most one per interval",
    RETRANSMIT_LIMIT: "retransmissions within a repeat time and a share of the bitrate",
    VIDEO_RECOVERY: "the fake headset's shorter wait for lost packets (video and audio) and repeated NACKs",
}
#: the protections the server installs (the fake headset's video recovery is the client's own)
SERVER_PROTECTIONS = tuple(p for p in PROTECTIONS if p != VIDEO_RECOVERY)
PIN = "aiortc==1.17.2"


class RtcSeamError(RuntimeError):
    """A private aiortc name the seam needs is missing; the message says which and what to do."""


@dataclass(frozen=True)
class Requirement:
    """One private name: ``protection`` it serves, ``name`` as the error shows it, ``present()`` its check."""

    protection: str
    name: str
    present: Callable[[], bool]


def _resolve(module: str, path: str) -> Any:
    obj: Any = importlib.import_module(module)
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _safe(check: Callable[[], bool]) -> Callable[[], bool]:
    def run() -> bool:
        try:
            return bool(check())
        except Exception:  # an import error, a missing attribute, a signature that cannot be read
            return False

    return run


def attribute(protection: str, module: str, path: str) -> Requirement:
    """``module.path`` exists."""

    def check() -> bool:
        _resolve(module, path)  # raises when a part is missing
        return True

    return Requirement(protection, f"{module}.{path}", _safe(check))


def function(protection: str, module: str, path: str, params: tuple[str, ...]) -> Requirement:
    """``module.path`` is callable and its parameters start with ``params`` (``self`` included for methods)."""

    def check() -> bool:
        fn = _resolve(module, path)
        names = tuple(inspect.signature(fn).parameters)
        return callable(fn) and names[: len(params)] == params

    return Requirement(protection, f"{module}.{path}({', '.join(params)})", _safe(check))


def settable_property(protection: str, module: str, path: str) -> Requirement:
    """``module.path`` is a property with a setter."""

    def check() -> bool:
        prop = _resolve(module, path)
        return isinstance(prop, property) and prop.fget is not None and prop.fset is not None

    return Requirement(protection, f"{module}.{path} (a settable property)", _safe(check))


def init_sets(protection: str, module: str, cls: str, attr: str) -> Requirement:
    """``cls.__init__`` assigns ``self.attr`` (``attr`` as written in aiortc, ``__x`` mangled to ``_cls__x``)."""
    stored = f"_{cls.lstrip('_')}{attr}" if attr.startswith("__") else attr
    return Requirement(
        protection,
        f"{module}.{cls}().{attr}",
        _safe(lambda: stored in _resolve(module, cls).__init__.__code__.co_names),
    )


def instance_has(protection: str, module: str, cls: str, attr: str, *args: Any, **kwargs: Any) -> Requirement:
    """An instance of ``module.cls(*args, **kwargs)`` has attribute ``attr``."""
    return Requirement(
        protection, f"{module}.{cls}().{attr}", _safe(lambda: hasattr(_resolve(module, cls)(*args, **kwargs), attr))
    )


_REQUIREMENTS: list[Requirement] = []


def register(*requirements: Requirement) -> None:
    """Add each seam module's requirements (at its import) to those :func:`check` and :func:`require` test."""
    _REQUIREMENTS.extend(r for r in requirements if r not in _REQUIREMENTS)


def requirements(protection: str) -> tuple[Requirement, ...]:
    return tuple(r for r in _REQUIREMENTS if r.protection == protection)


def missing_names(protection: str) -> tuple[str, ...]:
    """The names ``protection`` needs that this aiortc lacks (empty: all there)."""
    return tuple(r.name for r in requirements(protection) if not r.present())


def versions() -> str:
    """The installed aiortc's and aioice's versions, as the error message gives them."""
    out = []
    for dist in ("aiortc", "aioice"):
        try:
            out.append(f"{dist} {importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{dist} (not installed)")
    return ", ".join(out)


def error_message(missing: dict[str, tuple[str, ...]]) -> str:
    """One line: the versions, each protection's missing names, and what to do."""
    listed = "; ".join(f"{p}: {', '.join(names)}" for p, names in missing.items())
    return (
        f"the installed {versions()} lacks names vvcast's RTC seam (server/rtc) needs: {listed}. "
        f"Pin {PIN} (constraints.txt), or run with --allow-degraded-rtc to go on without "
        f"{', '.join(missing)}"
    )


@dataclass
class _State:
    """This process's checks: whether degraded running is allowed, the protections checked whole, and those switched
    off with their missing names."""

    allow_degraded: bool = False
    checked: set[str] = field(default_factory=set)
    off: dict[str, tuple[str, ...]] = field(default_factory=dict)


_STATE = _State()


def allow_degraded(allowed: bool = True) -> None:
    """From now on a protection whose names are missing is switched off (logged, listed) instead of an error."""
    _STATE.allow_degraded = allowed


def _switch_off(protection: str, names: tuple[str, ...]) -> None:
    if protection not in _STATE.off:
        _STATE.off[protection] = names
        LOG.warning(
            "RTC protection switched off: %s (%s): %s lacks %s",
            protection,
            PROTECTIONS[protection],
            versions(),
            ", ".join(names),
        )


def check(protections: tuple[str, ...] = SERVER_PROTECTIONS) -> tuple[str, ...]:
    """Check every name of ``protections`` at once: raises :class:`RtcSeamError` naming all that are missing, or
    (after :func:`allow_degraded`) switches their protections off. Returns the protections switched off."""
    missing = {p: names for p in protections if p not in _STATE.off and (names := missing_names(p))}
    if missing and not _STATE.allow_degraded:
        raise RtcSeamError(error_message(missing))
    for protection, names in missing.items():
        _switch_off(protection, names)
    _STATE.checked.update(p for p in protections if p not in _STATE.off)
    return switched_off()


def require(protection: str) -> bool:
    """Whether ``protection`` may be installed: True when its names are there (checked once), False when it was
    switched off; raises :class:`RtcSeamError` when a name is missing and degraded running was not allowed."""
    if protection in _STATE.checked:
        return True
    if protection in _STATE.off:
        return False
    check((protection,))
    return protection in _STATE.checked


def switched_off() -> tuple[str, ...]:
    """The protections switched off in this process, in :data:`PROTECTIONS` order."""
    return tuple(p for p in PROTECTIONS if p in _STATE.off)


def forget_checks() -> None:
    """Check every name again at the next :func:`require` and switch nothing off (aiortc was changed under the
    seam: the contract test does so to see the error)."""
    _STATE.allow_degraded = False
    _STATE.checked.clear()
    _STATE.off.clear()
