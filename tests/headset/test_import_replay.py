"""An imported capture of each kind served by the real server (server.web.app on 127.0.0.1) and watched by the
fake headset (headset.ReplaySession) for a few seconds: frames arrive, tagged and in order, at a usable
rate. That the mesh shown is the one of its texture is checked frame by frame in tests/asset and tests/render."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from aiohttp import web
from timed_bounds import record_bound

from assets.export import demo_frames, export
from headset import ReplayConfig, ReplaySession
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate
from server.asset.importer import ImportOptions, import_sequence
from server.config import ServerConfig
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
def test_replay_against_an_imported_capture(
    kind: str, imported, hololens_dir: Path, request: pytest.FixtureRequest
) -> None:
    out = asyncio.run(_serve_and_replay(imported[kind], hololens_dir / "1.csv"))
    s = out["summary"]
    assert s["aborted"] is None and s["server_errors"] == {}, s
    assert (s["width"], s["height"]) == (640, 480)
    # the imported capture streams: a fifth of the server's 30 fps at least. The rate itself is
    # benchmarks/bench_serve_memory.py's to measure (README): a point cloud's render on a loaded 2-core box, which
    # shares its cores with this test's client, sets it here, and a bound near half the rate left it no margin
    record_bound(request.node.nodeid, "fps", s["fps"], 6.0, "min")
    assert s["fps"] >= 6, s
    numbers = out["frames"]
    assert len(numbers) > 15 and numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    assert s["frames_out_of_order"] == 0
    assert s["frames_measured"] >= 0.5 * s["frames"]


# mesh i shifted by SHIFT_M * i in x, its texture all one colour COLOURS[i]: a picture shows the pair it was drawn
# with, so a mesh shown with another frame's texture is caught
COLOURS = [(230, 30, 30), (30, 200, 30), (40, 60, 230), (230, 220, 30), (220, 40, 220), (30, 210, 220)]
SHIFT_M = 0.12


@pytest.fixture(scope="module")
def coded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from assets.export import DemoFrame
    from server.asset.types import MeshFrame

    root = tmp_path_factory.mktemp("coded")
    frames = []
    for i, (fr, colour) in enumerate(zip(demo_frames(len(COLOURS)), COLOURS, strict=True)):
        pos = fr.mesh.positions_m + np.array([SHIFT_M * i, 0, 0], np.float32)
        tex = np.zeros_like(fr.texture)
        tex[:] = colour
        frames.append(DemoFrame(i, MeshFrame(pos, fr.mesh.uv, fr.mesh.faces), tex))
    export("glb", root / "src", frames)
    # 6 fps: each pair is on screen for 5 rendered frames, and every picture must show one pair
    import_sequence(root / "src", root / "out", ImportOptions(fps=6))
    return root / "out"


def test_each_picture_shows_a_mesh_with_its_own_texture(coded: Path) -> None:
    from server_testkit import Peer, running_server

    async def main() -> dict[int, np.ndarray]:
        async with running_server(ServerConfig(fps=30, asset=coded)) as (url, _):
            peer = Peer(url, keep_pictures=True)
            await peer.connect()
            await peer.hello(width=320, height=240)
            await peer.start_video()
            await peer.wait_frames(60, timeout_s=60)
            await peer.close()
            return peer.pictures

    pictures = asyncio.run(main())
    expected = _centroids_px(coded)
    seen = set()
    for number, rgb in pictures.items():
        body = rgb[16:].astype(int)  # below the frame tag
        fg = body.max(axis=-1) > 60
        if fg.sum() < 200:
            continue
        mean = body[fg].mean(axis=0)
        by_colour = int(np.argmin([np.abs(mean - c).sum() for c in COLOURS]))
        x_px = np.nonzero(fg)[1].mean()
        by_shift = int(np.argmin([abs(x_px - x) for x in expected]))
        assert by_colour == by_shift, (number, by_colour, by_shift, mean.round(), round(x_px, 1), expected)
        seen.add(by_colour)
    assert len(seen) >= 4, seen  # the pairs really changed while we watched


def _centroids_px(asset: Path) -> list[float]:
    """Each frame's silhouette x-centroid (px, 320x240) from the server's initial head pose, rendered here."""
    from predictor.pose import Pose
    from server.protocol.constants import DEFAULT_HEAD_POSITION_M
    from server.render.renderer import Renderer
    from server.render.view import View

    out = []
    with Renderer(asset, tag=False) as r:
        for i in range(len(COLOURS)):
            img = r.render(Pose(0.0, DEFAULT_HEAD_POSITION_M, [0, 0, 0, 1]), View.mono(320, 240), t_s=(i + 0.5) / 6)
            out.append(float(np.nonzero(img[16:].max(axis=-1) > 60)[1].mean()))
    assert min(np.diff(out)) > 8, out  # 0.12 m at 2 m is 12 px apart
    return out
