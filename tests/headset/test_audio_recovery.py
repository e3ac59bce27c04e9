"""The fake headset's audio receiver over a lost packet (headset/audio_recovery.py, server/rtc/receiver.py
LossSkippingAudioJitterBuffer) against aiortc's own audio jitter buffer, on the RTP packets of 20 ms Opus frames."""

from __future__ import annotations

from aiortc.jitterbuffer import JitterBuffer
from aiortc.rtp import RtpPacket

from server.rtc.receiver import LossSkippingAudioJitterBuffer


def _release_times(buffer: JitterBuffer, lost: set[int], count: int = 40) -> dict[int, int]:
    """Feed packets 0..count-1 (one 20 ms frame each, ``lost`` never sent): for each frame released, the number of
    the packet whose arrival released it."""
    out: dict[int, int] = {}
    for seq in range(count):
        if seq in lost:
            continue
        packet = RtpPacket(payload_type=111, sequence_number=seq, timestamp=seq * 960, ssrc=1)
        packet._data = bytes([seq])
        _, frames = buffer.add(packet)
        for frame in frames:
            out[frame.timestamp // 960] = seq
    return out


def test_a_lost_packet_is_waited_for_as_long_as_any_frame_then_skipped() -> None:
    clean = _release_times(LossSkippingAudioJitterBuffer(), set())
    skipping = _release_times(LossSkippingAudioJitterBuffer(), {10})
    aiortcs = _release_times(JitterBuffer(capacity=16, prefetch=4), {10})
    assert _release_times(JitterBuffer(capacity=16, prefetch=4), set()) == clean  # no loss: aiortc's own timing
    assert 10 not in skipping and 10 not in aiortcs
    lag = {n: clean[n] - n for n in clean}  # packets after its own that release a frame: the buffer's delay
    assert all(skipping[n] - n == lag[n] for n in skipping if n > 10), "behind the hole every frame leaves on time"
    # before it, one packet late at most: the lost one would have released the oldest
    assert all(0 <= skipping[n] - n - lag[n] <= 1 for n in skipping if n < 10) and 9 in skipping
    held = [n for n in range(6, 20) if n in aiortcs and aiortcs[n] - n > lag[n] + 1]
    assert len(held) >= 10, f"aiortc's holds the frames around the hole until its capacity fills: {aiortcs}"
    assert 9 not in aiortcs  # and loses the last before it (never "complete" without the next packet)


def test_a_late_packet_after_the_skip_is_ignored_and_counted() -> None:
    buffer = LossSkippingAudioJitterBuffer()
    _release_times(buffer, {10}, count=20)
    late = RtpPacket(payload_type=111, sequence_number=10, timestamp=10 * 960, ssrc=1)
    late._data = b"x"
    assert buffer.add(late) == (False, []) and buffer.skipped == 1


def test_after_an_outage_the_frames_held_before_it_are_dropped_not_played_late() -> None:
    """Packets 0..19, a 3 s outage (150 packets never come), then 170..189: aiortc's buffer releases the frames it
    kept back before the outage when the first packet after it comes (3 s late, and a player behind it re-anchors
    its timeline 3 s later); this one drops them and starts again on time."""
    lost = set(range(20, 170))
    skipping = _release_times(LossSkippingAudioJitterBuffer(), lost, count=190)
    aiortcs = _release_times(JitterBuffer(capacity=16, prefetch=4), lost, count=190)
    assert all(aiortcs[n] == 170 for n in range(16, 19)), "aiortc's: the last before the outage, released after it"
    assert all(n not in skipping for n in range(16, 20)) and all(skipping[n] == n + 4 for n in range(0, 16))
    assert all(skipping[n] == n + 4 for n in range(170, 186)), "after it, on aiortc's own schedule again"
