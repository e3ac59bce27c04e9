"""One STUN or TURN server as the protocol carries it (``welcome.ice_servers``, the shape of WebRTC's
``RTCIceServer``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class IceServer:
    """One STUN or TURN server, handed to the server's own peer connections and to clients in ``welcome``."""

    urls: tuple[str, ...]
    username: str | None = None
    credential: str | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"urls": list(self.urls)}
        if self.username is not None:
            out["username"] = self.username
        if self.credential is not None:
            out["credential"] = self.credential
        return out

    @classmethod
    def from_json(cls, obj: Any) -> IceServer | None:
        """An entry of ``welcome.ice_servers``; None for one without ``urls`` (it is skipped, as browsers do)."""
        if not isinstance(obj, dict) or not obj.get("urls"):
            return None
        urls = obj["urls"]
        urls = (urls,) if isinstance(urls, str) else tuple(str(u) for u in urls)
        username, credential = obj.get("username"), obj.get("credential")
        return cls(
            urls=urls,
            username=None if username is None else str(username),
            credential=None if credential is None else str(credential),
        )
