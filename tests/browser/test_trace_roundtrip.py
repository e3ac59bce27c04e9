"""Record in the page, download, replay: a real HoloLens trace played as the page's head motion is recorded back to
a HoloLens raw trace (Unity convention, .NET ticks), downloaded through the browser, read by predictor/traces/,
and replayed against the server by `vvcast replay`."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate

from . import netns
from .harness import REPO_ROOT, PageLog, stats, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]

DOTNET_TICKS_AT_UNIX_EPOCH = 621355968000000000


def test_recorded_trace_round_trips_through_vvcast_replay(vv_server, browser_ctx, hololens_dir, tmp_path):
    source = hololens_dir / "1.csv"
    original = load_trace(source)
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/?stats=1")
    wait_stats(page, "s.connected", 60, log, "connected")

    page.set_input_files("#trace-file", str(source))  # the real trace, read in place
    s = wait_stats(page, "s.trace !== null", 10, log, "trace loaded")
    assert s["trace"]["poses"] == len(original) and s["trace"]["name"] == "1.csv"
    player_start_unix_ms = page.evaluate("() => performance.timeOrigin + window.vvcast.app.playerStartMs")
    page.click("#record")
    wait_stats(page, "s.recordedPoses >= 200", 30, log, "200 poses recorded")
    page.click("#record")  # stop
    assert stats(page)["recording"] is False
    with page.expect_download(timeout=10_000) as dl:
        page.click("#download")
    download = dl.value
    assert download.suggested_filename.startswith("vvcast-trace-") and download.suggested_filename.endswith(".csv")
    recorded_path = tmp_path / download.suggested_filename
    download.save_as(recorded_path)
    offset_webxr = np.array(stats(page)["trace"]["offsetM"])

    # the file is a HoloLens raw trace that the project's reader takes
    text = recorded_path.read_text()
    assert text.startswith("timestamp,x,y,z,qx,qy,qz,qw\n")
    recorded = load_trace(recorded_path)
    assert len(recorded) >= 200
    # its poses are the played trace: same orientation at the same trace time, position moved by the offset
    rec_unix_ms = (recorded.start_ticks - DOTNET_TICKS_AT_UNIX_EPOCH) / 1e4 + recorded.t_s * 1e3
    elapsed_s = (rec_unix_ms - player_start_unix_ms) / 1e3
    assert elapsed_s[0] >= 0 and elapsed_s[-1] < original.t_s[-1] - original.t_s[0]
    pos, quat = interpolate(original, original.t_s[0] + elapsed_s)
    angle_deg = np.degrees((Rotation.from_quat(quat).inv() * Rotation.from_quat(recorded.orientation_xyzw)).magnitude())
    assert angle_deg.max() < 0.05, f"orientation differs by up to {angle_deg.max():.3f} deg"
    offset_unity = offset_webxr * [1, 1, -1]
    np.testing.assert_allclose(recorded.position_m - pos, np.tile(offset_unity, (len(pos), 1)), atol=1e-4)
    # and the motion was real head motion, not a still head
    assert np.degrees((Rotation.from_quat(quat[:1]).inv() * Rotation.from_quat(quat)).magnitude()).max() > 0.5

    # `vvcast replay` plays the recorded file against the server
    out = tmp_path / "replay.json"
    r = subprocess.run(
        netns.wrap(
            [
                sys.executable,
                "-m",
                "server.cli",
                "replay",
                str(recorded_path),
                "--url",
                vv_server.url,
                "--duration",
                "3",
                "--warmup",
                "0.5",
                "--json",
                str(out),
                "--quiet",
            ]
        ),
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, f"vvcast replay failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    summary = json.loads(out.read_text())["summary"]
    assert summary["frames"] >= 20, summary
    assert summary["m2p_ms"]["n"] >= 10, summary
