"""Time-limited TURN credentials, minted per session (the "TURN REST API" scheme that coturn implements with
``use-auth-secret`` / ``static-auth-secret``).

The server and the TURN relay share one secret; nobody else holds it. For each session the server makes

    username = "<expiry, Unix seconds>:<session id>"
    password = base64(HMAC-SHA1(secret, username))

and hands them out in ``welcome.ice_servers``. coturn recomputes the password from the username and refuses the
credential (401) once the expiry has passed, so a credential stops working ``turn_ttl_s`` after the session
started, whoever copied it, and a client that once had the access token holds no lasting relay access.

Which entries get one: every ``turn:``/``turns:`` entry of ``config.ice_servers`` that has neither a username nor
a credential (a TURN server given with static credentials, e.g. someone else's relay, is handed out as it is).
The secret comes from ``config.turn_secret`` (``VVCAST_TURN_SECRET``) or is read from
``config.turn_secret_file`` (``VVCAST_TURN_SECRET_FILE``) for each session, so a rotated file is picked up
without a restart. Without a secret, or when the file cannot be read, such entries are left out (logged): a
TURN server that would answer every request with 401 only slows ICE down.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import logging
import time
from pathlib import Path
from typing import Any

from server.protocol.ice_server import IceServer

LOG = logging.getLogger("vvcast.turn")


def turn_password(secret: bytes, username: str) -> str:
    """coturn's TURN REST password for ``username``: base64 of HMAC-SHA1 keyed with the shared secret."""
    return base64.b64encode(hmac.new(secret, username.encode(), hashlib.sha1).digest()).decode("ascii")


def mint(secret: bytes, user: str, ttl_s: int, now_s: float | None = None) -> tuple[str, str]:
    """(username, password) valid for ``ttl_s`` seconds from ``now_s`` (default: now, wall clock)."""
    if ":" in user:
        raise ValueError(f"TURN REST user {user!r}: no ':' (it separates the expiry)")
    expiry = int(time.time() if now_s is None else now_s) + int(ttl_s)
    username = f"{expiry}:{user}"
    return username, turn_password(secret, username)


def read_secret(path: Path) -> bytes:
    """The shared secret in ``path`` (surrounding whitespace removed); OSError or ValueError when unusable."""
    secret = path.read_text().strip()
    if len(secret) < 16:
        raise ValueError(f"{path}: the TURN secret must be at least 16 characters")
    return secret.encode()


def needs_credential(server: IceServer) -> bool:
    """A TURN entry configured without credentials: the server mints them."""
    is_turn = any(u.split(":", 1)[0] in ("turn", "turns") for u in server.urls)
    return is_turn and server.username is None and server.credential is None


def _secret(config: Any) -> bytes | None:
    if config.turn_secret:
        return str(config.turn_secret).encode()
    if config.turn_secret_file is not None:
        return read_secret(Path(config.turn_secret_file))
    return None


def session_ice_servers(config: Any, session_id: str, now_s: float | None = None) -> tuple[IceServer, ...]:
    """The ICE servers for one session: ``config.ice_servers`` with a credential minted for this session on
    every TURN entry that has none. Never raises (a session must not fail over its relay): entries it cannot
    mint for are left out and the reason logged."""
    servers = tuple(config.ice_servers)
    if not any(needs_credential(s) for s in servers):
        return servers
    try:
        secret = _secret(config)
    except (OSError, ValueError) as exc:
        LOG.error("session %s: TURN left out of welcome, no secret: %s", session_id, exc)
        secret = None
    if secret is None:
        if config.turn_secret_file is None and not config.turn_secret:
            LOG.warning("session %s: TURN server(s) without credentials and no turn secret: left out", session_id)
        return tuple(s for s in servers if not needs_credential(s))
    username, password = mint(secret, session_id, config.turn_ttl_s, now_s)
    return tuple(IceServer(s.urls, username, password) if needs_credential(s) else s for s in servers)
