"""The look-ahead aimed from the render tick, end to end: `server.web.app` on a real 127.0.0.1 port, the real replay
client (headset/, real aiortc, real Mesa renders) replaying the fastest-turning 5 s of a real HoloLens
trace from ../shared. Checks the server aims each frame at its shown time (so the look-ahead tracks the measured
M2P on average), and that prediction to that time beats no prediction by far. (On one box the replay's 60 Hz poses
and the server's 30 fps ticks keep a nearly constant phase over 5 s, so the pose-age jitter the tick-based aim
removes is small here; tests/server/session/test_lookahead_clock.py checks that part in simulation.)"""

from __future__ import annotations

import asyncio
import statistics
from pathlib import Path

import numpy as np
import pytest
from aiohttp import web
from scipy.spatial.transform import Rotation
from timed_bounds import record_bound

from headset import ReplayConfig, ReplayResult, ReplaySession
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate
from predictor.traces.types import Trace
from server.config import ServerConfig
from server.web.app import create_app

pytestmark = pytest.mark.slow

SEGMENT_S = 5.0


def _fastest_start_s(trace: Trace, length_s: float) -> float:
    rot = Rotation.from_quat(trace.orientation_xyzw)
    speed_deg_s = np.degrees((rot[:-1].inv() * rot[1:]).magnitude()) / np.diff(trace.t_s)
    n = int(round(length_s / np.median(np.diff(trace.t_s))))
    mean_speed = np.convolve(speed_deg_s, np.ones(n) / n, mode="valid")
    return float(trace.t_s[int(np.argmax(mean_speed))] - trace.t_s[0])


async def _replays(trace: Trace, start_s: float, names: tuple[str, ...]) -> dict[str, ReplayResult]:
    runner = web.AppRunner(create_app(ServerConfig(port=0)))
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
    try:
        out = {}
        for name in names:
            config = ReplayConfig(url=f"http://127.0.0.1:{port}", predictor=name, start_s=start_s, duration_s=SEGMENT_S)
            out[name] = await ReplaySession(trace, config, lambda t_s: interpolate(trace, t_s)).run()
        return out
    finally:
        await runner.cleanup()


@pytest.fixture(scope="module")
def results(hololens_dir: Path) -> dict[str, ReplayResult]:
    trace = load_trace(hololens_dir / "2.csv")
    return asyncio.run(_replays(trace, _fastest_start_s(trace, SEGMENT_S), ("baseline", "kalman")))


def test_lookahead_aims_at_the_shown_time(results: dict[str, ReplayResult], request: pytest.FixtureRequest) -> None:
    result = results["kalman"]
    s = result.summary
    assert s["aborted"] is None and s["server_errors"] == {}, s
    # the server has a (shown - tick) estimate and reports it
    last = result.stats[-1]
    record_bound(request.node.nodeid, "tick_to_shown_p50_ms", last["tick_to_shown_ms"]["p50"], 1000.0, "max")
    assert last["tick_to_shown_ms"]["n"] > 30 and 0 < last["tick_to_shown_ms"]["p50"] < 1000, last
    assert last["clock_offset_ms"] is not None
    # frames of the second half of the measured window: the estimate has settled there
    lo, hi = s["window_ms"]
    frames = [
        r
        for r in result.frames
        if not r.warmup and lo <= r.shown_ms <= hi and r.m2p_ms is not None and r.target_t_ms is not None
    ]
    frames = frames[len(frames) // 2 :]
    assert len(frames) >= 20, len(frames)
    m2p = [r.m2p_ms for r in frames]
    lookahead = [r.lookahead_ms for r in frames]
    # converges to the measured M2P on average (medians: on a loaded box a few frames are shown 100+ ms late)
    median_m2p = statistics.median(m2p)
    off_ms = abs(statistics.median(lookahead) - median_m2p)
    record_bound(request.node.nodeid, "lookahead_off_m2p_ms", off_ms, max(8.0, 0.15 * median_m2p), "max")
    assert statistics.median(lookahead) == pytest.approx(median_m2p, abs=max(8.0, 0.15 * median_m2p))
    # and centred on the shown time: half the frames are shown before the time they were predicted for
    miss_ms = [r.target_t_ms - r.shown_ms for r in frames]
    record_bound(request.node.nodeid, "median_miss_ms", abs(statistics.median(miss_ms)), 8.0, "max")
    assert abs(statistics.median(miss_ms)) < 8.0, miss_ms


def test_kalman_registration_error_well_below_baseline(results: dict[str, ReplayResult]) -> None:
    angle = {k: r.summary["registration_error"]["angle_deg"]["mean"] for k, r in results.items()}
    position = {k: r.summary["registration_error"]["position_m"]["mean"] for k, r in results.items()}
    n = {k: r.summary["registration_error"]["angle_deg"]["n"] for k, r in results.items()}
    assert min(n.values()) >= 30, n
    assert angle["kalman"] < 0.6 * angle["baseline"], angle
    assert position["kalman"] < 0.7 * position["baseline"], position
