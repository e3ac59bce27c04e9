"""The protocol's one exception: a refused message, answered with an ``error`` message (docs/protocol.md)."""

from __future__ import annotations

from typing import Any


class ProtocolError(Exception):
    """A refused message: ``code`` (docs/protocol.md's list), ``reason`` (human readable: what was wrong and where),
    ``ref`` (the message type or field concerned, when known)."""

    def __init__(self, code: str, reason: str, ref: str | None = None) -> None:
        super().__init__(f"{code}: {reason}")
        self.code = code
        self.reason = reason
        self.ref = ref

    def to_json(self) -> dict[str, Any]:
        """The ``error`` message that answers it."""
        from server.protocol.server_messages import ErrorMessage

        return ErrorMessage(self.code, self.reason, self.ref).to_json()
