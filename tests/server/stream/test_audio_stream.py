"""The content's sound on the session's peer connection (server/stream/audio_track.py, server/session/audio.py):
the track's timing rules on their own, then a live server with the demo (which has a soundtrack of markers) and a
real aiortc peer that offers an audio m-line, hears the markers in order at their spacing, and sees them counted in
``stats`` and ``/metrics``; ``hello.audio: false`` and ``--no-audio`` silence it."""

from __future__ import annotations

import asyncio
import contextlib
import time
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

pytestmark = pytest.mark.timeout(180)
RATE = 48000
BUNDLE = RTCBundlePolicy.MAX_BUNDLE  # video and sound on one transport, as the fake headset offers them


def _ramp_pcm(seconds: float) -> Pcm:
    """Sample i holds i mod 30000: where a frame came from in the loop reads off its first sample."""
    n = int(seconds * RATE)
    return Pcm((np.arange(n) % 30000).astype(np.int16).reshape(-1, 1))


def test_the_track_follows_the_content_position_loops_and_resyncs() -> None:
    where: list[float | None] = [None]

    async def main() -> list[Any]:
        track = SoundtrackTrack(_ramp_pcm(0.5), 0.5, lambda now_s: where[0])
        frames = [await track.recv()]  # before the first frame: silence
        where[0] = 0.1
        frames.append(await track.recv())
        where[0] = 0.1 + FRAME_S + RESYNC_S / 2  # within the tolerance: plays on from where it was
        frames.append(await track.recv())
        where[0] = 0.47  # far off: jumps there
        frames.append(await track.recv())
        where[0] = 0.49  # on time: this frame wraps over the loop's end
        frames.append(await track.recv())
        track.stop()
        return [frames, track]

    frames, track = asyncio.run(main())
    first = [int(f.to_ndarray().reshape(-1)[0]) for f in frames]
    assert first[0] == 0 and np.all(frames[0].to_ndarray() == 0)
    assert first[1] == int(0.1 * RATE) and first[2] == int((0.1 + FRAME_S) * RATE)
    assert first[3] == int(0.47 * RATE)
    wrapped = frames[4].to_ndarray().reshape(-1)
    assert wrapped[0] == int(0.49 * RATE) and wrapped[479] == RATE // 2 - 1 and wrapped[480] == 0
    assert [f.pts for f in frames] == [960 * i for i in range(5)] and frames[0].sample_rate == RATE
    assert track.frames_sent == 5 and track.frames_silent == 1 and track.resyncs == 1
    stats = track.stats()
    assert stats["frames_sent"] == 5 and stats["resyncs"] == 1


def test_the_track_paces_itself_at_its_rate(request: pytest.FixtureRequest) -> None:
    async def main() -> float:
        track = SoundtrackTrack(_ramp_pcm(0.5), 0.5, lambda now_s: 0.0)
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
