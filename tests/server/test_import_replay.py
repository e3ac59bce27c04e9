"""An imported capture of each kind served by the real server (server.web.app on 127.0.0.1) and watched by the
fake headset (server.headset.ReplaySession) for a few seconds: frames arrive, tagged and in order, at a usable
rate. That the mesh shown is the one of its texture is checked frame by frame in tests/asset and tests/render."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from aiohttp import web

from assets.export import demo_frames, export
from predictor.trace import interpolate, load_trace
from server.asset.importer import ImportOptions, import_sequence
from server.config import ServerConfig
from server.headset import ReplayConfig, ReplaySession
from server.web.app import create_app

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("captures")
    frames = demo_frames(8)
    out = {}
    for kind, points in (("obj", 0), ("points", 150_000)):
        export(kind, root / f"src-{kind}", frames, points=points)
        import_sequence(root / f"src-{kind}", root / kind, ImportOptions(fps=30))
        out[kind] = root / kind
    return out


async def _serve_and_replay(asset: Path, trace_path: Path) -> dict:
    runner = web.AppRunner(create_app(ServerConfig(port=0, asset=asset, predictor="kalman")))
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = runner.addresses[0][1]
    try:
        trace = load_trace(trace_path)
        config = ReplayConfig(url=f"http://127.0.0.1:{port}", duration_s=4.0, warmup_s=0.5)
        result = await ReplaySession(trace, config, lambda t_s: interpolate(trace, t_s)).run()
    finally:
        await runner.cleanup()
    return {"summary": result.summary, "frames": [r.frame for r in result.frames]}


@pytest.mark.parametrize("kind", ["obj", "points"])
def test_replay_against_an_imported_capture(kind: str, imported, hololens_dir: Path) -> None:
    out = asyncio.run(_serve_and_replay(imported[kind], hololens_dir / "1.csv"))
    s = out["summary"]
    assert s["aborted"] is None and s["server_errors"] == {}, s
    assert (s["width"], s["height"]) == (640, 480)
    assert s["fps"] > 10, s
    numbers = out["frames"]
    assert len(numbers) > 30 and numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    assert s["frames_out_of_order"] == 0
    assert s["frames_measured"] >= 0.5 * s["frames"]
