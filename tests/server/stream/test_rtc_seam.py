"""The RTC seam's contract (server/rtc): every reach-in into aiortc's private names, on aiortc's real objects.

One real RTCPeerConnection pair on loopback, set up as the server and the fake headset set theirs up, carries video
through each reach-in: the capped DTLS context and the loopback ICE candidates connect it; the sender's encoder comes
from the one factory and is found through the sender's mangled ``__encoder``; the receiver's REMB reaches it and the
controller's target overrides it; a real PLI reaches the key-frame throttle and a real NACK the retransmission
limiter, which sizes the packet from the sender's ``__rtp_history``; the receiver's jitter buffer is the headset's
and its NACK generator is read. Then: a missing name (deleted, renamed parameter, an ``__init__`` that no longer sets
a mangled attribute) fails the start-up check with one message naming the version, the names and what to do, and
with degraded running allowed the protection is switched off, logged, left uninstalled and listed in /readyz."""

from __future__ import annotations

import asyncio
import contextlib
import fractions
import logging
from collections.abc import Iterator

import aioice.ice
import av
import numpy as np
import pytest
from aiortc import RTCPeerConnection, RTCRtpSender, VideoStreamTrack
from aiortc.codecs import h264, vpx
from aiortc.codecs.opus import OpusEncoder
from aiortc.jitterbuffer import JitterBuffer, JitterFrame
from aiortc.mediastreams import MediaStreamError
from aiortc.rtcrtpparameters import RTCRtpCodecParameters
from aiortc.rtcrtpreceiver import RTCRtpReceiver
from aiortc.rtp import RtpPacket

from headset import video_recovery
from headset.video_recovery import HeadsetJitterBuffer
from server.config import ServerConfig
from server.rtc import dtls as rtc_dtls
from server.rtc import names
from server.rtc.encoders import (
    ControlledH264Encoder,
    ControlledVp8Encoder,
    TunedH264Encoder,
    TunedVp8Encoder,
    install_encoders,
    installed_factory,
    remb_bps,
    set_target,
)
from server.rtc.install import SeamSettings, install
from server.rtc.receiver import missing_packets, replace_jitter_buffer, send_nack
from server.rtc.sender import history_packet_bytes, sender_encoder
from server.stream.dtls import DTLS1_2_VERSION
from server.stream.encoder_tuning import recipe
from server.stream.ice import rtc_configuration
from server.stream.keyframe_throttle import throttle_keyframes
from server.stream.process_setup import configure_process
from server.stream.retransmit_limit import limit_retransmissions

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(autouse=True)
def fresh_checks() -> Iterator[None]:
    """Each test checks the names anew, and leaves nothing switched off behind it (the factory tuned again)."""
    names.forget_checks()
    yield
    names.forget_checks()
    if installed_factory() is not None:
        install_encoders(recipe(), keep_hardware=True)


def test_every_private_name_is_there_in_the_tested_aiortc() -> None:
    for protection in names.PROTECTIONS:
        assert names.requirements(protection), f"{protection} lists no names"
        assert names.missing_names(protection) == (), protection
    assert names.check(names.PROTECTIONS) == ()


class Gradient(VideoStreamTrack):
    """A moving 320x240 picture at aiortc's 30 frames a second."""

    async def recv(self) -> av.VideoFrame:
        pts, time_base = await self.next_timestamp()
        image = np.zeros((240, 320, 3), np.uint8)
        image[:, :, 1] = (pts // 3000) % 256
        image[:, : (pts // 300) % 320, 0] = 200
        frame = av.VideoFrame.from_ndarray(image, format="rgb24")
        frame.pts, frame.time_base = pts, time_base
        return frame


class RecordingBuffer(HeadsetJitterBuffer):
    """The headset's buffer, noting each packet's sequence number (to NACK one the sender still holds)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[int] = []
        self.ssrc: int | None = None

    def add(self, packet: RtpPacket, retransmitted: bool = False) -> tuple[bool, list[JitterFrame]]:
        self.seen.append(packet.sequence_number)
        self.ssrc = packet.ssrc
        return super().add(packet, retransmitted)


async def _until(condition, timeout_s: float = 20.0, what: str = "") -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not condition():
        if loop.time() > end:
            pytest.fail(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


@pytest.mark.parametrize(("codec", "made"), [("vp8", TunedVp8Encoder), ("h264", TunedH264Encoder)])
def test_every_reach_in_on_a_live_pair(codec: str, made: type) -> None:
    configure_process(ServerConfig(host="127.0.0.1", bitrate_kbps=800, bitrate_min_kbps=200, bitrate_max_kbps=2000))
    assert rtc_dtls.dtls_max_version() == DTLS1_2_VERSION
    assert "127.0.0.1" in aioice.ice.get_host_addresses(True, False)
    assert (vpx.MIN_BITRATE, vpx.DEFAULT_BITRATE, vpx.MAX_BITRATE) == (200_000, 800_000, 2_000_000)
    assert (h264.MIN_BITRATE, h264.DEFAULT_BITRATE, h264.MAX_BITRATE) == (200_000, 800_000, 2_000_000)
    assert installed_factory() is not None

    async def run() -> None:
        server, client = RTCPeerConnection(rtc_configuration()), RTCPeerConnection(rtc_configuration())
        frames: list[av.VideoFrame] = []
        transceiver = client.addTransceiver("video", direction="recvonly")
        receiver: RTCRtpReceiver = transceiver.receiver
        buffer = RecordingBuffer()
        assert replace_jitter_buffer(receiver, buffer)
        assert receiver._RTCRtpReceiver__jitter_buffer is buffer
        mime = f"video/{codec}"
        transceiver.setCodecPreferences(
            [c for c in RTCRtpReceiver.getCapabilities("video").codecs if c.mimeType.lower() == mime]
        )

        @client.on("track")
        def on_track(track) -> None:
            async def pull() -> None:
                with contextlib.suppress(MediaStreamError):  # the pair closed
                    while True:
                        frames.append(await track.recv())

            asyncio.ensure_future(pull())

        try:
            await client.setLocalDescription(await client.createOffer())
            await server.setRemoteDescription(client.localDescription)
            sender: RTCRtpSender = server.addTrack(Gradient())
            throttle = throttle_keyframes(sender, min_interval_s=5.0)
            limiter = limit_retransmissions(sender)
            assert throttle is not None and sender._send_keyframe == throttle.request
            assert limiter is not None and sender._retransmit is limiter
            await server.setLocalDescription(await server.createAnswer())
            await client.setRemoteDescription(server.localDescription)
            await _until(lambda: len(frames) >= 10, 30.0, "10 frames through capped DTLS on loopback")

            encoder = sender_encoder(sender)
            assert type(encoder) is made  # the factory's, found through the sender's __encoder
            await _until(lambda: remb_bps(encoder) is not None, 20.0, "the receiver's REMB at the encoder")
            assert set_target(encoder, 300_000) and encoder.target_bitrate == 300_000
            encoder.vvcast_remb_bps = None
            await _until(lambda: remb_bps(encoder) is not None, 20.0, "a REMB after the target was set")
            assert encoder.target_bitrate == 300_000  # recorded, not applied

            ssrc = buffer.ssrc
            assert ssrc is not None
            requests = throttle.requests
            await receiver._send_rtcp_pli(ssrc)  # a real PLI: aiortc's RTCP handler calls the sender's handler
            await _until(lambda: throttle.requests > requests, 10.0, "the PLI at the key-frame throttle")

            seq = buffer.seen[-1]
            size = history_packet_bytes(sender, seq)
            assert size is not None and 12 < size <= 1500
            assert missing_packets(receiver) == set()  # the NACK generator, read: nothing lost on loopback
            sent = limiter.sent
            await send_nack(receiver, ssrc, [seq])  # a real NACK: aiortc's RTCP handler calls _retransmit
            await _until(lambda: limiter.sent > sent, 10.0, "the NACK at the retransmission limiter")
        finally:
            await server.close()
            await client.close()

    asyncio.run(run())


def _settings() -> SeamSettings:
    return SeamSettings(DTLS1_2_VERSION, (), (500_000, 1_000_000, 3_000_000), recipe())


def test_a_missing_name_fails_the_start_up_check_with_what_to_do(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(RTCRtpSender, "_send_keyframe")

    async def renamed(self, seq: int) -> None:  # the parameter renamed: the wrap's call no longer fits
        return None

    monkeypatch.setattr(RTCRtpSender, "_retransmit", renamed)
    with pytest.raises(names.RtcSeamError) as raised:
        install(_settings())
    message = str(raised.value)
    assert "\n" not in message
    assert "aiortc 1.17.2" in message
    assert "keyframe-throttle: aiortc.rtcrtpsender.RTCRtpSender._send_keyframe(self)" in message
    assert "retransmit-limit: aiortc.rtcrtpsender.RTCRtpSender._retransmit(self, sequence_number)" in message
    assert "Pin aiortc==1.17.2 (constraints.txt), or run with --allow-degraded-rtc" in message
    assert "dtls-cap" not in message  # only what is missing


def test_a_mangled_attribute_no_longer_set_is_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    original = RTCRtpReceiver.__init__

    def init_without_buffer(self, *args, **kwargs) -> None:  # sets nothing the seam can see
        original(self, *args, **kwargs)

    monkeypatch.setattr(RTCRtpReceiver, "__init__", init_without_buffer)
    assert names.missing_names(names.VIDEO_RECOVERY) == (
        "aiortc.rtcrtpreceiver.RTCRtpReceiver().__jitter_buffer",
        "aiortc.rtcrtpreceiver.RTCRtpReceiver().__nack_generator",
    )


def test_the_headsets_video_recovery_checks_its_names(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(JitterBuffer, "_is_overdue")
    receiver = object()  # never reached: the check comes first
    with pytest.raises(names.RtcSeamError, match=r"video-recovery: aiortc\.jitterbuffer\.JitterBuffer\._is_overdue"):
        video_recovery.install(receiver)
    names.allow_degraded()
    assert video_recovery.install(receiver) is None  # aiortc's own recovery kept
    assert names.switched_off() == (names.VIDEO_RECOVERY,)


def test_degraded_running_switches_off_logs_and_lists(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.delattr(RTCRtpSender, "_send_keyframe")
    with caplog.at_level(logging.WARNING, logger="vvcast.rtc"):
        report = install(_settings(), allow_degraded=True)
    assert report.switched_off == (names.KEYFRAME_THROTTLE,)
    assert [r.getMessage() for r in caplog.records] == [
        "RTC protection switched off: keyframe-throttle (key frames on request at most one per interval): "
        "aiortc 1.17.2, aioice 0.15.1 lacks aiortc.rtcrtpsender.RTCRtpSender._send_keyframe(self)"
    ]
    sender = type("Sender", (), {"_retransmit": RTCRtpSender._retransmit})()
    assert throttle_keyframes(sender) is None and not hasattr(sender, "_send_keyframe")  # left uninstalled
    assert limit_retransmissions(sender) is not None  # the other protections are on

    async def readyz() -> dict:
        import aiohttp
        from server_testkit import running_server

        async with running_server(ServerConfig(allow_degraded_rtc=True)) as (base, _state):
            async with aiohttp.ClientSession() as http, http.get(f"{base}/readyz") as response:
                return await response.json()

    assert asyncio.run(readyz())["rtc_degraded"] == ["keyframe-throttle"]


def test_encoders_open_their_context_before_aiortcs_check() -> None:
    """The factory's H.264 encoder opens the recipe's context (the real frame rate) ahead of aiortc's own check in
    ``_encode_frame``, and aiortc keeps it from frame to frame."""
    encoder = TunedH264Encoder(recipe())
    kept = []
    for i in range(14):
        frame = av.VideoFrame.from_ndarray(np.full((64, 96, 3), i * 15, np.uint8), format="rgb24")
        frame.pts, frame.time_base = i * 1500, fractions.Fraction(1, 90000)  # 60 frames a second
        encoder.encode(frame, force_keyframe=i == 0)
        kept.append(encoder.codec)
    assert encoder.frame_rate() == 60 and encoder.codec.framerate == 60  # re-opened at the real rate (aiortc: 30)
    assert kept[0].framerate == 30 and kept[-1] is kept[-4]  # then kept


def _codec(mime: str, clock_hz: int = 90000, **more) -> RTCRtpCodecParameters:
    return RTCRtpCodecParameters(mimeType=mime, clockRate=clock_hz, payloadType=97, **more)


def test_the_factory_makes_every_codecs_encoder() -> None:
    install(_settings())
    factory = installed_factory()
    assert factory is not None
    assert type(factory(_codec("video/VP8"))) is TunedVp8Encoder
    assert type(factory(_codec("video/H264"))) is TunedH264Encoder
    assert type(factory(_codec("audio/opus", 48000, channels=2))) is OpusEncoder  # aiortc's own


def test_without_the_tuning_names_the_factory_makes_aiortcs_encoders_still_controlled(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delattr(h264.H264Encoder, "_split_bitstream")
    report = install(_settings(), allow_degraded=True)
    assert report.switched_off == (names.ENCODER_TUNING,)
    factory = installed_factory()
    assert factory is not None
    encoder = factory(_codec("video/H264"))
    assert type(encoder) is ControlledH264Encoder and type(factory(_codec("video/VP8"))) is ControlledVp8Encoder
    assert set_target(encoder, 700_000) and encoder.target_bitrate == 700_000
    encoder.target_bitrate = 2_000_000  # a REMB: recorded, not applied
    assert remb_bps(encoder) == 2_000_000 and encoder.target_bitrate == 700_000


def test_vvcast_serve_stops_with_one_line_or_is_told_to_serve_degraded(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse

    from server.web import serve_cli

    parser = argparse.ArgumentParser()
    serve_cli.configure(parser)
    monkeypatch.delattr(RTCRtpSender, "_retransmit")
    assert serve_cli.run(parser.parse_args(["--port", "0"])) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("vvcast serve: error")]
    assert len(errors) == 1, errors
    assert errors[0].startswith("vvcast serve: error: the installed aiortc 1.17.2")
    assert "retransmit-limit: aiortc.rtcrtpsender.RTCRtpSender._retransmit(self, sequence_number)" in errors[0]
    assert errors[0].endswith("--allow-degraded-rtc to go on without retransmit-limit")
    loaded = serve_cli.load_args(parser.parse_args(["--allow-degraded-rtc"]), {})
    assert loaded.config.allow_degraded_rtc
    assert serve_cli.load_args(parser.parse_args([]), {"VVCAST_ALLOW_DEGRADED_RTC": "on"}).config.allow_degraded_rtc
