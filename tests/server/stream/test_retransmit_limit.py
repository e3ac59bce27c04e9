"""server/stream/retransmit_limit.py: one packet not again within the repeat time; all of them within their share
of the target bitrate; on aiortc's real RTCRtpSender the NACK handler's retransmissions go through it."""

from __future__ import annotations

import asyncio

from server.stream.retransmit_limit import RetransmitLimiter, limit_retransmissions


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_repeats_and_rate_are_bounded() -> None:
    clock = Clock()
    sent: list[int] = []

    async def retransmit(seq: int) -> None:
        sent.append(seq)

    # 1 Mbit/s target: 30 % of it over 0.5 s is 150 kbit = 15 packets of 1250 bytes
    limiter = RetransmitLimiter(retransmit, lambda: 1_000_000, lambda seq: 1250, share=0.3, now_s=clock)

    async def run() -> None:
        await limiter(1)
        await limiter(1)  # the same NACK list again at once: refused
        clock.t = 0.06
        await limiter(1)  # a round trip later: again
        for seq in range(100, 140):
            await limiter(seq)
        clock.t = 0.7  # the window has passed
        await limiter(200)

    asyncio.run(run())
    assert sent[:2] == [1, 1] and limiter.refused_repeat == 1
    assert len([s for s in sent if 100 <= s < 140]) == 13  # 15 in the window, 2 taken by packet 1
    assert limiter.refused_rate == 40 - 13
    assert sent[-1] == 200


def test_wraps_aiortcs_sender() -> None:
    async def run() -> None:
        from aiortc import RTCPeerConnection, VideoStreamTrack

        pc = RTCPeerConnection()
        try:
            sender = pc.addTrack(VideoStreamTrack())
            limiter = limit_retransmissions(sender)
            assert limiter is not None and sender._retransmit is limiter
            assert limiter.target_bps() is None  # no encoder before the first frame: no rate bound yet
            await sender._retransmit(5)  # nothing in the history: aiortc's own method does nothing
            assert limiter.sent == 1
        finally:
            await pc.close()

    asyncio.run(run())
