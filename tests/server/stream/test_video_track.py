"""The steady-rate track: frames on the tick, the newest one handed over, stale and late frames dropped.

The frame source here is a small real one (numpy frames with a frame number, a chosen render time), standing in
for the session, which the end-to-end tests in test_server.py use with the real renderer."""

from __future__ import annotations

import asyncio
import time

import av
import numpy as np
import pytest
from timed_bounds import record_bound

from server.stream.video_track import VIDEO_CLOCK_HZ, RenderedFrame, SteadyRateVideoTrack

pytestmark = pytest.mark.timeout(60)


class TimedSource:
    def __init__(self, render_s: float) -> None:
        self.render_s = render_s
        self.rendered: list[int] = []
        self.sent: list[int] = []
        self.dropped: dict[str, int] = {"stale": 0, "late": 0}
        self.ticks: list[float] = []

    async def render_frame(self, number: int, tick_s: float) -> RenderedFrame:
        self.ticks.append(tick_s)
        await asyncio.sleep(self.render_s)
        rgb = np.full((16, 16, 3), number % 256, np.uint8)
        self.rendered.append(number)
        return RenderedFrame(number, av.VideoFrame.from_ndarray(rgb, format="rgb24"), tick_s, self.render_s)

    def frame_sent(self, frame: RenderedFrame, encode_s: float | None) -> None:
        self.sent.append(frame.number)

    def frame_dropped(self, frame: RenderedFrame | None, reason: str, count: int = 1) -> None:
        self.dropped[reason] += count


def test_steady_rate_when_everything_keeps_up(request: pytest.FixtureRequest):
    async def main():
        source = TimedSource(render_s=0.005)
        track = SteadyRateVideoTrack(source, fps=25)
        t0 = time.monotonic()
        frames = [await track.recv() for _ in range(25)]
        elapsed = time.monotonic() - t0
        await track.wait_stopped()
        late = source.dropped["late"]  # a busy shared machine may oversleep a tick now and then
        assert late <= 10 and source.dropped["stale"] == 0
        # 24 ticks of 40 ms after the first: 0.96 s; the margins are on the pacing error, early (no pacing at all is
        # early by 0.96 s; load cannot make it early) and late (what load does; each late tick allows its 40 ms)
        record_bound(request.node.nodeid, "early_s", max(0.0, 0.96 - elapsed), 0.06, "max")
        record_bound(request.node.nodeid, "late_s", max(0.0, elapsed - 0.96), 0.14 + late * 0.04, "max")
        assert 0.9 <= elapsed <= 1.1 + late * 0.04
        assert source.sent == list(range(1, 26))
        period = VIDEO_CLOCK_HZ / 25
        assert all(abs(f.pts / period - round(f.pts / period)) < 0.01 for f in frames)  # pts on the tick grid
        assert sum(np.isclose(np.diff(source.ticks), 0.04)) >= 24 - 2 * late

    asyncio.run(main())


def test_slow_consumer_gets_the_newest_frame_and_stale_ones_are_dropped():
    async def main():
        source = TimedSource(render_s=0.002)
        track = SteadyRateVideoTrack(source, fps=50)
        for _ in range(8):
            frame = await track.recv()
            # the frame handed over is the newest one rendered so far: no queue of older ones
            assert source.sent[-1] == source.rendered[-1]
            await asyncio.sleep(0.1)  # an encoder five times slower than the frame rate
        await track.wait_stopped()
        assert source.dropped["stale"] >= 8  # at least one superseded frame per slow "encode"
        assert source.sent == sorted(source.sent) and source.sent[-1] - source.sent[0] >= 8 + 7
        assert frame.pts > 0

    asyncio.run(main())


def test_slow_renderer_skips_ticks_and_renders_at_once(request: pytest.FixtureRequest):
    async def main():
        source = TimedSource(render_s=0.05)  # 50 ms per frame at 50 fps (20 ms ticks)
        track = SteadyRateVideoTrack(source, fps=50)
        t0 = time.monotonic()
        for _ in range(10):
            await track.recv()
        elapsed = time.monotonic() - t0
        await track.wait_stopped()
        assert source.dropped["late"] >= 10
        # back to back renders (their own time is 10 x 50 ms), no catching up on the missed ticks; the bound leaves a
        # loaded box's oversleeping its margin, the tick grid below is what shows the ticks skipped
        record_bound(request.node.nodeid, "elapsed_s", elapsed, 2.0, "max")
        assert elapsed < 2.0
        gaps = np.diff(source.ticks)
        assert np.all(gaps >= 0.04 - 1e-6) and 0.04 - 1e-6 <= np.median(gaps) <= 0.08  # on the grid, no waits

    asyncio.run(main())


def test_a_frame_is_handed_over_once_what_it_waits_for_is_done():
    """A frame whose message still waits for work off the render thread (its depth grid): the encoder gets it, and
    the source announces it, only once that work is done; a failure there still hands it over."""

    class WaitingSource(TimedSource):
        def __init__(self) -> None:
            super().__init__(render_s=0.001)
            self.done_at: dict[int, float] = {}
            self.sent_at: dict[int, float] = {}

        async def render_frame(self, number: int, tick_s: float) -> RenderedFrame:
            frame = await super().render_frame(number, tick_s)

            async def finish() -> None:
                await asyncio.sleep(0.03)
                self.done_at[number] = time.monotonic()
                if number == 2:
                    raise RuntimeError("the depth grid failed")

            frame.ready = asyncio.ensure_future(finish())
            return frame

        def frame_sent(self, frame: RenderedFrame, encode_s: float | None) -> None:
            super().frame_sent(frame, encode_s)
            self.sent_at[frame.number] = time.monotonic()

    async def main():
        source = WaitingSource()
        track = SteadyRateVideoTrack(source, fps=10)
        for _ in range(3):
            await track.recv()
        await track.wait_stopped()
        assert source.sent == [1, 2, 3]
        assert all(source.sent_at[n] >= source.done_at[n] for n in source.sent)

    asyncio.run(main())
