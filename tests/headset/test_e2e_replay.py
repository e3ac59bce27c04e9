"""The fake headset against the real server: `server.web.app` on a real 127.0.0.1 port, real aiortc peers, real
renders (Mesa), real HoloLens trace segments from ../shared, replayed at their recorded timing."""

from __future__ import annotations

import asyncio
import json
import subprocess
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aiohttp import web
from scipy.spatial.transform import Rotation
from serve_kit import VVCAST, serve_subprocess
from timed_bounds import record_bound

from headset import ReplayConfig, ReplayError, ReplayResult, ReplaySession
from predictor.traces.loader import load_trace
from predictor.traces.pose_csv import write_trace
from predictor.traces.sampling import interpolate
from predictor.traces.types import Trace
from server.config import ServerConfig
from server.web.app import create_app

pytestmark = pytest.mark.slow

SEGMENT_S = 5.0


def _fastest_segment(trace: Trace, length_s: float) -> float:
    """Start (s after the first sample) of the ``length_s`` window in which the head turns fastest."""
    rot = Rotation.from_quat(trace.orientation_xyzw)
    speed_deg_s = np.degrees((rot[:-1].inv() * rot[1:]).magnitude()) / np.diff(trace.t_s)
    n = int(round(length_s / np.median(np.diff(trace.t_s))))
    mean_speed = np.convolve(speed_deg_s, np.ones(n) / n, mode="valid")
    return float(trace.t_s[int(np.argmax(mean_speed))] - trace.t_s[0])


async def _with_server(config: ServerConfig, body: Callable[[str], Awaitable[Any]]) -> Any:
    """Run ``body(url)`` against a real server (server.web.app) on a free 127.0.0.1 port."""
    runner = web.AppRunner(create_app(config))
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
    try:
        return await body(f"http://127.0.0.1:{port}")
    finally:
        await runner.cleanup()


async def _replay(trace: Trace, url: str, **options: Any) -> ReplayResult:
    config = ReplayConfig(url=url, **options)
    return await ReplaySession(trace, config, lambda t_s: interpolate(trace, t_s)).run()


@pytest.fixture(scope="module")
def moving_segment(hololens_dir: Path) -> tuple[Trace, float]:
    """Trace 2 of the HoloLens recordings and the start of its 5 s of fastest head turning."""
    trace = load_trace(hololens_dir / "2.csv")
    return trace, _fastest_segment(trace, SEGMENT_S)


def test_recorded_trace_round_trip_frames_in_order_with_m2p(
    moving_segment: tuple[Trace, float], tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """Write a real segment in the project's format, read it back, replay it through a server with a token."""
    trace, start_s = moving_segment
    i0 = int(np.searchsorted(trace.t_s, trace.t_s[0] + start_s))
    i1 = int(np.searchsorted(trace.t_s, trace.t_s[0] + start_s + SEGMENT_S))
    segment = load_trace(write_trace(trace.slice(i0, i1), tmp_path / "segment.csv"))
    assert len(segment) == i1 - i0

    result = asyncio.run(
        _with_server(
            ServerConfig(port=0, token="s3cret", predictor="baseline"),
            lambda url: _replay(segment, url, token="s3cret", predictor="kalman-paper"),
        )
    )
    s = result.summary
    assert s["aborted"] is None and s["server_errors"] == {}
    assert s["predictor"] == "kalman-paper" and s["codec"] == "vp8" and (s["width"], s["height"]) == (640, 480)
    assert s["poses_sent"] == len(segment)
    # on the poses' data channel once it is open (docs/protocol.md), which is before the first pose or nearly
    assert s["poses_via"]["datachannel"] >= len(segment) - 10 and sum(s["poses_via"].values()) == len(segment), s
    assert s["last_stats"]["poses"]["datachannel"] >= len(segment) // 2, s["last_stats"]  # up to 1 s before the end
    # 640x480 @ 30 (the server's default) streams at half its rate at least, and the frames' tags decode in order.
    # The rate itself (README's claim) is python -m benchmarks.e2e.run_e2e's to measure on a quiet box: a bound near
    # the asked rate leaves a loaded box no margin at all, while 40 % of it (2x under the slowest fresh-clone run's
    # 28.3 fps) still fails a stalled stream or a 2.5x regression
    record_bound(request.node.nodeid, "fps", s["fps"], 12.0, "min")
    assert s["fps"] >= 12, s
    numbers = [r.frame for r in result.frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    assert s["frames_out_of_order"] == 0
    assert s["frames_measured"] >= 0.5 * s["frames"]  # see docs/replay.md: 8 px tag blocks vs VP8
    # M2P is measured for the shown frames, from the server's metadata for the same frame number
    lo, hi = s["window_ms"]
    measured = [r for r in result.frames if lo <= r.shown_ms <= hi and r.m2p_ms is not None]
    assert len(measured) >= 0.9 * s["frames_measured"]
    assert s["m2p_ms"]["n"] == len(measured)
    # and no backlog: a stream that queued frames instead of handing over the newest would climb past this bound
    # within the run. How low M2P is (README's claim, its p95 target) is python -m benchmarks.e2e.run_e2e's to measure
    # on a quiet box: on a loaded one it moves with the load, and a bound near the claim failed correct code
    record_bound(request.node.nodeid, "m2p_p95_ms", s["m2p_ms"]["p95"], 750.0, "max")
    assert 0 < s["m2p_ms"]["p50"] <= s["m2p_ms"]["p95"] <= 750, s["m2p_ms"]
    # shown at the display's refreshes (30 Hz: the rate asked for), the display time the protocol's `shown` says
    period_ms = 1000.0 / s["stream"]["asked"]["fps"]
    steps = [(r.shown_ms - measured[0].shown_ms) / period_ms for r in measured]
    assert max(abs(k - round(k)) for k in steps) < 1e-6, steps[:10]
    for r in measured:
        assert r.m2p_ms == pytest.approx(r.shown_ms - r.pose_t_ms)
        assert r.angle_error_deg is not None and 0 <= r.angle_error_deg < 90
    assert result.stats and result.stats[-1]["predictor"] == "kalman-paper"


def test_prediction_lowers_the_registration_error(moving_segment: tuple[Trace, float]) -> None:
    """The same fast-turning segment, replayed with no prediction and with `kalman`."""
    trace, start_s = moving_segment

    async def both(url: str) -> dict[str, ReplayResult]:
        return {
            name: await _replay(trace, url, predictor=name, start_s=start_s, duration_s=SEGMENT_S)
            for name in ("baseline", "kalman")
        }

    results = asyncio.run(_with_server(ServerConfig(port=0, adapt=False), both))  # the same stream for both
    angle = {k: r.summary["registration_error"]["angle_deg"]["mean"] for k, r in results.items()}
    n = {k: r.summary["registration_error"]["angle_deg"]["n"] for k, r in results.items()}
    assert min(n.values()) >= 30, n
    assert angle["kalman"] < 0.8 * angle["baseline"], angle


def test_bad_token_is_refused_with_a_clear_error(moving_segment: tuple[Trace, float]) -> None:
    trace, _ = moving_segment

    async def attempt(url: str) -> list[str]:
        messages = []
        for token in ("wrong", None):
            with pytest.raises(ReplayError) as exc:
                await _replay(trace, url, token=token, duration_s=1.0)
            assert exc.value.exit_code == 3
            messages.append(str(exc.value))
        return messages

    for message in asyncio.run(_with_server(ServerConfig(port=0, token="s3cret"), attempt)):
        assert "refused the token (HTTP 401)" in message


@pytest.fixture(scope="module")
def serve_process() -> Iterator[str]:
    """`vvcast serve` as its own process on a free 127.0.0.1 port, with a token; yields its URL."""
    with serve_subprocess("--token", "s3cret") as url:
        yield url


def test_cli_replays_a_hololens_file_and_writes_json(
    serve_process: str, moving_segment: tuple[Trace, float], tmp_path: Path
) -> None:
    """`vvcast replay` against `vvcast serve`: both as the commands a user runs; a HoloLens-format file."""
    trace, start_s = moving_segment
    i0 = int(np.searchsorted(trace.t_s, trace.t_s[0] + start_s))
    raw = write_trace(trace.slice(i0, i0 + 200), tmp_path / "raw.csv", fmt="hololens")  # about 3.3 s
    out = tmp_path / "out" / "replay.json"
    cmd = [
        VVCAST,
        "replay",
        str(raw),
        "--url",
        serve_process,
        "--token",
        "s3cret",
        "--predictor",
        "baseline",
        "--poses-over",
        "websocket",  # the other way (the default, the data channel, is in the round trip test above)
        "--json",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "M2P ms: p50" in done.stdout and len(done.stdout.splitlines()) < 20
    data = json.loads(out.read_text())
    s = data["summary"]
    assert s["predictor"] == "baseline" and s["trace"] == "raw" and s["frames"] > 0
    assert s["poses_via"] == {"datachannel": 0, "websocket": s["poses_sent"]}, s["poses_via"]
    assert s["last_stats"]["poses"]["datachannel"] == 0 and s["last_stats"]["poses"]["websocket"] > 0
    for key in ("frames", "fps", "predictor"):
        assert key in s
    assert set(s["m2p_ms"]) >= {"p50", "p95"}
    assert set(s["registration_error"]["angle_deg"]) >= {"mean", "p95"}
    assert set(s["registration_error"]["position_m"]) >= {"mean", "p95"}
    assert data["frames"] and {"frame", "shown_ms", "m2p_ms", "angle_error_deg"} <= set(data["frames"][0])

    bad = subprocess.run([*cmd[:-2], "--token", "nope"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 3
    assert "refused the token" in bad.stderr and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1

    refused = subprocess.run([*cmd[:-2], "--predictor", "nosuch"], capture_output=True, text=True, timeout=60)
    assert refused.returncode == 3
    assert "unknown_predictor" in refused.stderr and "nosuch" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1, refused.stderr  # no asyncio noise either
