"""headset/video_recovery.py against aiortc's own jitter buffer (the oracle): the same frames from the same
packets while nothing is missing; a missing packet given up on after 150 ms of RTP time instead of aiortc's 1 s;
the NACK repeater asks again only for packets still missing and still waited for, at most MAX_NACKS times."""

from __future__ import annotations

from types import SimpleNamespace

from aiortc.jitterbuffer import JitterBuffer
from aiortc.rtcrtpreceiver import NackGenerator
from aiortc.rtp import RtpPacket

from headset.video_recovery import MAX_NACKS, HeadsetJitterBuffer, NackRepeater

FRAME_TICKS = 3000  # 30 fps at 90 kHz
PACKETS_PER_FRAME = 3


def _packets(frames: int) -> list[RtpPacket]:
    out = []
    for f in range(frames):
        for k in range(PACKETS_PER_FRAME):
            seq = f * PACKETS_PER_FRAME + k
            pkt = RtpPacket(sequence_number=seq, timestamp=f * FRAME_TICKS, marker=k == PACKETS_PER_FRAME - 1)
            pkt._data = bytes([f % 256, k])
            out.append(pkt)
    return out


def _feed(buffer: JitterBuffer, packets: list[RtpPacket]) -> tuple[list[int], int | None]:
    """Frames released (their RTP timestamps) and the index of the first packet that asked for a PLI."""
    frames, first_pli = [], None
    for i, pkt in enumerate(packets):
        pli, released = buffer.add(pkt)
        frames += [fr.timestamp for fr in released]
        if pli and first_pli is None:
            first_pli = i
    return frames, first_pli


def test_same_frames_as_aiortc_without_loss() -> None:
    packets = _packets(40)
    ours, pli = _feed(HeadsetJitterBuffer(), packets)
    theirs, their_pli = _feed(JitterBuffer(capacity=512, is_video=True), packets)
    assert ours == theirs and len(ours) == 40
    assert pli is None and their_pli is None


def test_gives_up_on_a_missing_packet_after_150_ms() -> None:
    packets = _packets(60)
    lost = 10 * PACKETS_PER_FRAME + 1  # the middle packet of frame 10
    sent = [p for p in packets if p.sequence_number != lost]
    ours, pli = _feed(HeadsetJitterBuffer(max_wait_ms=150.0), sent)
    theirs, their_pli = _feed(JitterBuffer(capacity=512, is_video=True), sent)
    frame = lambda i: sent[i].timestamp // FRAME_TICKS  # noqa: E731
    # the first packet more than 150 ms (4.5 frames) newer than the oldest held: frame 15; aiortc's: frame 41
    assert pli is not None and frame(pli) == 15
    assert their_pli is None or frame(their_pli) > 40
    assert 10 * FRAME_TICKS not in ours  # the incomplete frame is never released
    assert ours[:10] == [f * FRAME_TICKS for f in range(10)] and 11 * FRAME_TICKS in ours
    # after giving up, frames flow on: 59 of 60 released here; aiortc's still held frames 11-40 at frame 41
    assert len(ours) == 59
    buffer = HeadsetJitterBuffer(max_wait_ms=150.0)
    _feed(buffer, sent)
    assert buffer.gave_up == 1


def test_repeater_asks_again_only_for_what_is_still_awaited() -> None:
    buffer = HeadsetJitterBuffer(max_wait_ms=150.0)
    generator = NackGenerator()
    receiver = SimpleNamespace(_RTCRtpReceiver__nack_generator=generator)
    repeater = NackRepeater(receiver, buffer)
    packets = _packets(20)
    for pkt in packets:
        if pkt.sequence_number in (7, 8):
            continue
        generator.add(pkt)
        buffer.add(pkt)
        if pkt.sequence_number == 9:
            break
    assert generator.missing == {7, 8}
    assert repeater.due() == [7, 8]
    generator.add(packets[8])  # 8's retransmission came
    buffer.add(packets[8])
    asked = [repeater.due() for _ in range(MAX_NACKS + 2)]
    assert asked[0] == [7]  # 7 asked a third time (aiortc once, the repeater twice so far)
    assert sum(1 for a in asked if a) == MAX_NACKS - 2  # then no more than MAX_NACKS in all
    # a packet the buffer has given up on is not asked for again
    for pkt in packets[10:]:
        generator.add(pkt)
        buffer.add(pkt)
    later = _packets(30)[20:]
    for pkt in later:
        generator.add(pkt)
        buffer.add(pkt)
    repeater2 = NackRepeater(receiver, buffer)
    assert buffer.gave_up >= 1 and 7 in generator.missing
    assert repeater2.due() == []


def test_packets_of_frames_older_than_the_wait_are_not_reassembled() -> None:
    """After an outage: new frames arrive, then retransmissions of a frame from before it; that frame is not
    released (a headset would show it late), and the new frames flow on."""
    packets = _packets(120)
    old_frame = [p for p in packets if p.timestamp == 5 * FRAME_TICKS]
    before = [p for p in packets if p.timestamp < 5 * FRAME_TICKS]
    after = [p for p in packets if p.timestamp >= 100 * FRAME_TICKS]  # 95 frames (3.2 s) later
    buffer = HeadsetJitterBuffer(max_wait_ms=150.0)
    released, _ = _feed(buffer, before)
    new, _ = _feed(buffer, after[:6])
    late, _ = _feed(buffer, old_frame)  # the retransmissions
    assert late == [] and buffer.stale_packets == len(old_frame)
    rest, _ = _feed(buffer, after[6:])
    assert len(released) == 5 and 5 * FRAME_TICKS not in new + late + rest
    assert (new + rest)[-1] == 119 * FRAME_TICKS
