"""The quality controller end to end against a render that slows down mid-stream: the real server (server.web.app
on 127.0.0.1, the real Renderer on Mesa) with its one documented seam for the renderer, ``create_app``'s
``renderer_factory``, handing out the real renderer wrapped so that once the switch is set each frame takes
``SLOW_MS`` more per 640x480 of its pixels (the render thread sleeps it: a GPU that got that much slower, the same on
any box, so the stream asked for cannot be held at its size and a smaller one can); the fake headset
(headset.ReplaySession) watches with `adapt` on. The slower render is seen (``stats.quality`` steps down, saying
why) and answered (the stream comes back to >= 90 % of the rate the controller then keeps)."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest
from server_testkit import running_server
from timed_bounds import record_bound

from headset import ReplayConfig, ReplaySession
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate
from server.asset import load as load_asset
from server.asset.default import default_asset_path
from server.config import ServerConfig
from server.render.worker import DefaultRendererFactory

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

SLOW_MS = 50.0  # once slowed, each frame takes this much longer per 640x480 pixels (a 30 fps period is 33 ms)
SLOW_AT_S = 6.0  # after the replay starts
DURATION_S = 20.0


class Slowed:
    """A real renderer whose frames take ``slow_ms[0]`` ms more per 640x480 pixels (the render thread sleeps it)."""

    def __init__(self, real: Any, slow_ms: list[float]) -> None:
        self._real = real
        self._slow_ms = slow_ms

    def _sleep(self, pixels: int) -> None:
        time.sleep(self._slow_ms[0] / 1000.0 * pixels / (640 * 480))

    def render(self, *args: Any, **kw: Any) -> Any:
        rgb = self._real.render(*args, **kw)
        self._sleep(rgb.shape[0] * rgb.shape[1])
        return rgb

    def render_yuv420(self, planes: Any, *args: Any, **kw: Any) -> Any:
        out = self._real.render_yuv420(planes, *args, **kw)
        self._sleep(planes[0].size)
        return out

    def render_rgba(self, rows: Any, *args: Any, **kw: Any) -> Any:
        """The real renderer's way on Mesa (into the video frame's rows, 4 bytes a pixel): slowed as the others."""
        out = self._real.render_rgba(rows, *args, **kw)
        self._sleep(rows.size // 4)
        return out

    def close(self) -> None:
        self._real.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


def test_a_slowed_render_is_seen_and_answered(hololens_dir: Path, request: pytest.FixtureRequest) -> None:
    slow_ms = [0.0]
    real = DefaultRendererFactory(load_asset(default_asset_path()), "auto", 256)
    trace = load_trace(hololens_dir / "2.csv")

    async def main() -> tuple[Any, float]:
        async with running_server(ServerConfig(adapt=True), renderer_factory=lambda: Slowed(real(), slow_ms)) as (
            url,
            _,
        ):
            config = ReplayConfig(url=url, duration_s=DURATION_S, warmup_s=1.0)
            replay = asyncio.create_task(ReplaySession(trace, config, lambda t_s: interpolate(trace, t_s)).run())
            await asyncio.sleep(SLOW_AT_S)
            slow_ms[0] = SLOW_MS
            slowed_ms = time.monotonic() * 1000.0  # the server's clock (server.session.clock), this process's
            return await replay, slowed_ms

    result, slowed_ms = asyncio.run(main())
    quality = [(st["server_ms"], st["quality"]) for st in result.stats if st.get("quality")]
    print([(round(t - slowed_ms), q["scale"], q["fps"], q["reason"], q.get("measured")) for t, q in quality])
    before = [q for t, q in quality if t < slowed_ms]
    after = [(t, q) for t, q in quality if t >= slowed_ms]
    assert before and after, quality
    start = (before[-1]["scale"], before[-1]["fps"])
    # seen and answered: a step down (smaller or slower) within 10 s of the slowdown
    down = [t for t, q in after if q["scale"] * q["fps"] < start[0] * start[1]]
    record_bound(request.node.nodeid, "step_down_ms", down[0] - slowed_ms if down else None, 10_000.0, "max")
    assert down and down[0] - slowed_ms <= 10_000, (start, [(t - slowed_ms, q) for t, q in after])
    assert next(q for t, q in after if t == down[0])["reason"].startswith("down"), after  # says why
    # and then held: the frames shown over the last 5 s are >= 90 % of the rate the controller asked for then
    end_ms = max(f.shown_ms for f in result.frames)
    last = [f for f in result.frames if f.shown_ms > end_ms - 5000]
    asked = [q["fps"] for t, q in after if t > after[-1][0] - 5000]
    # the margin is on the shortfall from the asked rate (the rate itself cannot exceed what was asked)
    record_bound(request.node.nodeid, "held_shortfall", 1.0 - len(last) / 5.0 / min(asked), 0.1, "max")
    assert len(last) / 5.0 >= 0.9 * min(asked), (len(last) / 5.0, asked, after[-5:])
