"""server/stream/keyframe_throttle.py: requests within the interval of the last key frame become one deferred key
frame; on aiortc's real RTCRtpSender the RTCP handler's PLI goes through it."""

from __future__ import annotations

import asyncio

from server.stream.keyframe_throttle import KeyframeThrottle, throttle_keyframes


def test_requests_in_the_interval_become_one_deferred_key_frame() -> None:
    async def run() -> tuple[list[float], KeyframeThrottle]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        sent: list[float] = []
        throttle = KeyframeThrottle(lambda: sent.append(loop.time() - t0), min_interval_s=0.2, now_s=loop.time)
        throttle.request()  # at once
        for _ in range(5):  # a receiver asking on every frame it cannot decode
            await asyncio.sleep(0.02)
            throttle.request()
        await asyncio.sleep(0.35)
        throttle.request()  # long after: at once again
        return sent, throttle

    sent, throttle = asyncio.run(run())
    assert len(sent) == 3 and throttle.requests == 7 and throttle.sent == 3
    assert sent[0] < 0.01
    assert 0.19 <= sent[1] <= 0.26  # the deferred one, at the interval's end
    assert sent[2] - sent[1] >= 0.2


def test_wraps_aiortcs_sender() -> None:
    async def run() -> None:
        from aiortc import RTCPeerConnection, VideoStreamTrack

        pc = RTCPeerConnection()
        try:
            sender = pc.addTrack(VideoStreamTrack())
            throttle = throttle_keyframes(sender, min_interval_s=10.0)
            assert throttle is not None
            sender._send_keyframe()
            sender._send_keyframe()
            assert throttle.requests == 2 and throttle.sent == 1
            assert sender._RTCRtpSender__force_keyframe is True  # aiortc's own flag, set once
            throttle.cancel()
        finally:
            await pc.close()

    asyncio.run(run())
