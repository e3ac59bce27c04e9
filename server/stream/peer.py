"""The server's side of one WebRTC peer connection: answer a client's complete offer with one video track in the
session's codec, and the content's sound where the offer has an audio m-line (no trickle ICE: the answer carries
every candidate)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from server.protocol import IceServer, ProtocolError
from server.stream.keyframe_throttle import throttle_keyframes
from server.stream.retransmit_limit import limit_retransmissions

LOG = logging.getLogger("vvcast.session")


@dataclass
class AnsweredPeer:
    """A peer connection that has answered: the connection, the video track's RTP sender, the answer's SDP."""

    pc: Any
    sender: Any
    answer_sdp: str
    audio_sender: Any = None  # the sound's RTP sender; None: no audio track (none given, or no audio m-line)


async def answer_offer(
    offer_sdp: str,
    track: Any,
    codec: str,
    ice_servers: tuple[IceServer, ...],
    on_state: Callable[[str], None],
    on_datachannel: Callable[[Any], None] | None = None,
    audio_track: Any = None,
) -> AnsweredPeer:
    """Answer ``offer_sdp`` sending ``track`` with ``codec`` (``vp8`` or ``h264``); ``on_state(state)`` hears the
    connection's state changes, ``on_datachannel(channel)`` each data channel the client opens (an offer may carry
    an SCTP m-line for the poses' channel, docs/protocol.md). ProtocolError ``bad_field`` (ref ``sdp``) for an
    offer that cannot be answered; the peer connection is closed then. ``audio_track`` (optional) is sent in Opus
    on the offer's audio m-line when it has one."""
    from aiortc import RTCPeerConnection, RTCRtpSender, RTCSessionDescription

    from server.stream.ice import rtc_configuration

    pc = RTCPeerConnection(rtc_configuration(ice_servers))

    @pc.on("connectionstatechange")
    async def _state() -> None:
        on_state(pc.connectionState)

    if on_datachannel is not None:
        pc.on("datachannel", on_datachannel)

    try:
        try:
            await pc.setRemoteDescription(RTCSessionDescription(sdp=offer_sdp, type="offer"))
        except Exception as exc:
            raise ProtocolError("bad_field", f"offer.sdp: not a usable offer: {exc}", "sdp") from None
        if not any(t.kind == "video" for t in pc.getTransceivers()):
            raise ProtocolError("bad_field", "offer.sdp: no video m-line to send the stream on", "sdp")
        sender = pc.addTrack(track)
        throttle_keyframes(sender)  # one key frame per 0.5 s however many PLIs (server/stream/keyframe_throttle.py)
        limit_retransmissions(sender)  # not the same packet again and again (server/stream/retransmit_limit.py)
        transceiver = next(t for t in pc.getTransceivers() if t.sender is sender)
        mime = f"video/{codec}"
        transceiver.setCodecPreferences(
            [c for c in RTCRtpSender.getCapabilities("video").codecs if c.mimeType.lower() == mime]
        )
        audio_sender = None
        if audio_track is not None and any(t.kind == "audio" for t in pc.getTransceivers()):
            audio_sender = pc.addTrack(audio_track)
            audio = next(t for t in pc.getTransceivers() if t.sender is audio_sender)
            opus = [c for c in RTCRtpSender.getCapabilities("audio").codecs if c.mimeType.lower() == "audio/opus"]
            audio.setCodecPreferences(opus)
        try:
            await pc.setLocalDescription(await pc.createAnswer())
        except Exception as exc:
            raise ProtocolError("bad_field", f"offer.sdp: cannot answer with {codec}: {exc}", "sdp") from None
    except ProtocolError:
        await pc.close()
        raise
    return AnsweredPeer(pc, sender, pc.localDescription.sdp, audio_sender)
