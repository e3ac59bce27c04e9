"""The protocol's one exception: a refused message, answered with an ``error`` message (docs/protocol.md;
``server.protocol.ErrorMessage.of(err)``)."""

from __future__ import annotations


class ProtocolError(Exception):
    """A refused message: ``code`` (docs/protocol.md's list), ``reason`` (human readable: what was wrong and where),
    ``ref`` (the message type or field concerned, when known)."""

    def __init__(self, code: str, reason: str, ref: str | None = None) -> None:
        super().__init__(f"{code}: {reason}")
        self.code = code
        self.reason = reason
        self.ref = ref
