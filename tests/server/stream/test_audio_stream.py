"""The content's sound on the session's peer connection (server/stream/audio_track.py, server/session/audio.py):
the track's timing rules on their own, then a live server with the demo (which has a soundtrack of markers) and a
real aiortc peer that offers an audio m-line, hears the markers in order at their spacing, and sees them counted in
``stats`` and ``/metrics``; ``hello.audio: false`` and ``--no-audio`` silence it."""

from __future__ import annotations

import asyncio
import contextlib
import time
from fractions import Fraction
from typing import Any

import aiohttp
import numpy as np
import pytest
from aiortc import RTCBundlePolicy, RTCConfiguration, RTCPeerConnection, RTCRtpReceiver, RTCSessionDescription
from aiortc.mediastreams import MediaStreamError
from server_testkit import Peer, running_server
from timed_bounds import record_bound

from server.asset.audio import Pcm
from server.asset.markers import EVERY_FRAMES, PITCHES_HZ, MarkerDetector
from server.config import ServerConfig
from server.session.audio import SETTLE_WAIT_S
from server.stream.audio_track import FRAME_S, RESYNC_S, SoundtrackTrack
from server.stream.opus_loop import OpusLoop, encode_loop

pytestmark = pytest.mark.timeout(180)
RATE = 48000
BUNDLE = RTCBundlePolicy.MAX_BUNDLE  # video and sound on one transport, as the fake headset offers them


@pytest.fixture(scope="module")
def half_second() -> OpusLoop:
    """A 0.5 s loop of a tone, encoded as the server encodes its soundtrack: 100 steps of 5 ms."""
    t = np.arange(RATE // 2) / RATE
    return encode_loop(Pcm((8000 * np.sin(2 * np.pi * 440 * t)).astype(np.int16).reshape(-1, 1)), 0.5)


def test_the_track_follows_the_content_position_loops_and_resyncs(half_second: OpusLoop) -> None:
    where: list[float | None] = [None]
    sound = half_second

    async def main() -> list[Any]:
        track = SoundtrackTrack(sound, lambda now_s: where[0])
        got = []

        async def frame(at_s: float | None) -> None:
            where[0] = at_s
            got.append((await track.recv(), track.last_start, track.last_error_s))

        await frame(None)  # before the first frame: silence
        await frame(0.1)
        await frame(0.1 + FRAME_S + RESYNC_S / 2)  # within the tolerance: plays on from where it was
        await frame(0.47)  # far off: jumps there
        await frame(0.49)  # on time: the next step, and the frame plays over the loop's end
        await frame(0.51)  # on time: the loop again from its start
        await frame(0.3013)  # between steps: jumps to the nearest (0.300 s), 1.3 ms early
        await frame(0.4999)  # just before the loop's end: the nearest step is its start, 0.1 ms late
        track.stop()
        return [got, track]

    got, track = asyncio.run(main())
    packets = [bytes(packet) for packet, _, _ in got]
    starts = [start for _, start, _ in got]
    assert packets[0] == sound.silence and starts[0] is None and got[0][2] is None
    assert starts[1:6] == [4800, 5760, 22560, 23520, 480]  # 0.1 s, 0.12 s, 0.47 s, 0.49 s, the loop's 0.01 s
    assert starts[6:] == [60 * 240, 0]
    assert packets[1:] == [sound.packets[s // sound.grid_n] for s in starts[1:]]  # the server's packets as they are
    errors_ms = [None if e is None else round(e * 1000, 3) for _, _, e in got]
    assert errors_ms[1] == 0 and errors_ms[2] == -RESYNC_S / 2 * 1000 and errors_ms[3:6] == [0, 0, 0]
    assert errors_ms[6] == pytest.approx(-1.3, abs=0.02) and errors_ms[7] == pytest.approx(0.1, abs=0.02)
    assert [packet.pts for packet, _, _ in got] == [960 * i for i in range(8)]
    assert all(packet.time_base == Fraction(1, RATE) for packet, _, _ in got)
    assert track.frames_sent == 8 and track.frames_silent == 1 and track.resyncs == 3
    stats = track.stats()
    assert stats["frames_sent"] == 8 and stats["resyncs"] == 3 and stats["offset_ms"] == pytest.approx(0.1, abs=0.02)


def test_the_track_paces_itself_at_its_rate(half_second: OpusLoop, request: pytest.FixtureRequest) -> None:
    async def main() -> float:
        track = SoundtrackTrack(half_second, lambda now_s: 0.0)
        t0 = time.monotonic()
        for _ in range(26):
            await track.recv()
        track.stop()
        return time.monotonic() - t0

    elapsed = asyncio.run(main())
    # 25 frames of 20 ms after the first: 0.5 s. The margins are on the pacing error, early (a track that does not
    # pace at all is early by 0.5 s; load cannot make it early) and late (what load does)
    record_bound(request.node.nodeid, "early_s", max(0.0, 0.5 - elapsed), 0.05, "max")
    record_bound(request.node.nodeid, "late_s", max(0.0, elapsed - 0.5), 0.3, "max")
    assert 0.45 < elapsed < 0.8, elapsed


async def _offer(peer: Peer, audio: bool = True) -> tuple[list[Any], list[Any]]:
    """Like Peer.start_video, with a recvonly audio transceiver too; the video and audio frames as they come."""
    from server.stream.ice import loopback_ice

    peer.pc = RTCPeerConnection(RTCConfiguration(iceServers=[], bundlePolicy=BUNDLE))
    video = peer.pc.addTransceiver("video", direction="recvonly")
    video.setCodecPreferences([c for c in RTCRtpReceiver.getCapabilities("video").codecs if c.mimeType == "video/VP8"])
    if audio:
        peer.pc.addTransceiver("audio", direction="recvonly")
    frames: dict[str, list[Any]] = {"video": [], "audio": []}

    async def receive(track: Any) -> None:
        with contextlib.suppress(MediaStreamError):
            while True:
                frame = await track.recv()
                frames[track.kind].append((time.monotonic(), frame))

    peer.pc.on("track", lambda track: peer._tasks.append(asyncio.ensure_future(receive(track))))
    with loopback_ice("127.0.0.1"):
        await peer.pc.setLocalDescription(await peer.pc.createOffer())
    await peer.send({"type": "offer", "sdp": peer.pc.localDescription.sdp})
    answer = (await peer.wait_for("answer", timeout_s=20))[0]
    await peer.pc.setRemoteDescription(RTCSessionDescription(sdp=answer["sdp"], type="answer"))
    return frames["video"], frames["audio"]


def _markers(audio: list[Any]) -> list[Any]:
    detector = MarkerDetector()
    heard = []
    for _, frame in audio:
        pcm = frame.to_ndarray().reshape(-1, len(frame.layout.channels))[:, 0]
        heard += detector.feed(pcm, frame.pts / frame.sample_rate)
    return heard


@pytest.mark.slow
def test_a_session_hears_the_demo_soundtrack_in_order_and_counts_it() -> None:
    async def main() -> tuple[dict, list[Any], list[Any], dict, str]:
        async with running_server(ServerConfig()) as (url, _state):
            peer = Peer(url)
            await peer.connect()
            try:
                welcome = await peer.hello()
                video, audio = await _offer(peer)
                deadline = time.monotonic() + 40
                # 4 s of sound after the first SETTLE_WAIT_S of silence (this peer sends no shown reports)
                while len(audio) < 200 + SETTLE_WAIT_S / 0.02 and time.monotonic() < deadline:
                    await asyncio.sleep(0.1)
                stats = (await peer.wait_for("stats", timeout_s=10))[-1]
                async with aiohttp.ClientSession() as http, http.get(url + "/metrics") as response:
                    metrics = await response.text()
                return welcome, video, audio, stats, metrics
            finally:
                await peer.close()

    welcome, video, audio, stats, metrics = asyncio.run(main())
    position = welcome["audio"].pop("position_m")  # the figure's centre, in the hello's (unity) convention
    assert welcome["audio"] == {"codec": "opus", "sample_rate": 48000, "channels": 1}
    assert abs(position[2] - 2.0) < 0.2 and 1.4 < position[1] < 1.9, position
    assert len(audio) >= 150 and video, (len(audio), len(video))
    heard = _markers(audio)
    assert len(heard) >= 5, heard
    spacing_s = EVERY_FRAMES / 30.0
    in_step = [  # one marker after the other, the demo's four in their order, half a second apart on the RTP clock
        abs(b.t_s - a.t_s - spacing_s) < 0.025 and b.pitch == (a.pitch + 1) % 4
        for a, b in zip(heard, heard[1:], strict=False)
    ]
    # where the sender falls behind (a loaded box), the track jumps to where the frames' clock is: a step out
    assert sum(in_step) >= 0.7 * len(in_step) or sum(in_step) >= len(in_step) - stats["audio"]["resyncs"], heard
    assert all(m.pitch < 4 for m in heard) and len(PITCHES_HZ) >= 4
    assert stats["audio"]["frames_sent"] > 0
    assert 'vvcast_audio_frames_sent_total{content="sound"}' in metrics
    sound = [
        line for line in metrics.splitlines() if line.startswith('vvcast_audio_frames_sent_total{content="sound"}')
    ]
    assert float(sound[0].split()[-1]) > 0


@pytest.mark.slow
@pytest.mark.parametrize("how", ["hello", "server", "no m-line"])
def test_no_sound_when_the_hello_the_server_or_the_offer_says_no(how: str) -> None:
    async def main() -> tuple[dict, list[Any], list[Any], dict]:
        async with running_server(ServerConfig(audio=how != "server")) as (url, _state):
            peer = Peer(url)
            await peer.connect()
            try:
                welcome = await peer.hello(**({"audio": False} if how == "hello" else {}))
                video, audio = await _offer(peer, audio=how != "no m-line")
                await peer.wait_for("stats", timeout_s=10)
                await asyncio.sleep(1.0)
                return welcome, video, audio, peer.messages["stats"][-1]
            finally:
                await peer.close()

    welcome, video, audio, stats = asyncio.run(main())
    assert video and not audio
    assert ("audio" in welcome) == (how == "no m-line")
    assert "audio" not in stats
