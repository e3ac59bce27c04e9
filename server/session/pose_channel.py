"""The poses' data channel (docs/protocol.md, "Poses over a data channel").

A client may open one WebRTC data channel labelled ``vvcast-poses`` (``POSE_CHANNEL_LABEL``), unordered and without
retransmissions, and send its ``pose`` messages on it instead of on the WebSocket, as ALVR and CloudXR send
tracking. Each pose stands alone and the newest one wins: on the WebSocket's TCP one lost segment holds every later
pose until it is retransmitted (200 ms at the least on Linux, more after a second loss), so the server renders from
poses hundreds of ms old; on the channel a lost packet costs one pose, and the next one comes a frame later. A pose
that arrives after a newer one (the channel does not keep order) is counted and dropped, not refused.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from aiortc import RTCDataChannel

from server.protocol import POSE_CHANNEL_LABEL, ProtocolError

LOG = logging.getLogger("vvcast.session")

#: the ways a pose can come (``stats.poses`` and ``vvcast_poses_received_total{via}``)
WEBSOCKET = "websocket"
DATACHANNEL = "datachannel"


@dataclass
class PoseIntake:
    """How a session's poses came: the poses taken from each way, the late ones (a pose on the unordered channel
    that came after a newer one: dropped), and how many poses' channels are open now."""

    websocket: int = 0
    datachannel: int = 0
    late: int = 0
    channels_open: int = 0

    def taken(self, via: str) -> None:
        if via == DATACHANNEL:
            self.datachannel += 1
        else:
            self.websocket += 1

    def to_json(self) -> dict[str, Any]:
        """``stats.poses``: ``{"websocket", "datachannel", "late", "channel_open"}`` (counts since the session
        began; ``channel_open``: whether a poses' channel is open now)."""
        return {
            "websocket": self.websocket,
            "datachannel": self.datachannel,
            "late": self.late,
            "channel_open": self.channels_open > 0,
        }


def attach_pose_channel(
    channel: RTCDataChannel,
    intake: PoseIntake,
    on_message: Callable[[str | bytes], Awaitable[None]],
    refuse: Callable[[ProtocolError], None],
) -> bool:
    """Read ``channel``, a data channel the client opened (aiortc ``RTCDataChannel``), when it is the poses' one:
    each of its messages goes to ``on_message``. A channel with another label is refused (``refuse`` gets a
    ``bad_state`` error, the channel is closed) and False returned."""
    label = str(channel.label)
    if label != POSE_CHANNEL_LABEL:
        refuse(
            ProtocolError(
                "bad_state",
                f"data channel {label[:40]!r}: this server reads only {POSE_CHANNEL_LABEL!r} (poses; docs/protocol.md)",
                "datachannel",
            )
        )
        channel.close()
        return False
    if channel.ordered or channel.maxRetransmits != 0:
        LOG.info(
            "the client opened %r ordered=%s maxRetransmits=%s: a lost packet then delays the poses after it "
            "(ordered: false, maxRetransmits: 0 is what it is for)",
            label,
            channel.ordered,
            channel.maxRetransmits,
        )
    intake.channels_open += 1

    def _closed() -> None:
        intake.channels_open -= 1

    channel.on("message", on_message)  # a coroutine: aiortc's event emitter runs it as a task per message
    channel.once("close", _closed)
    return True
