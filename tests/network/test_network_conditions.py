"""The stream under the network conditions of python -m benchmarks.network, CI-sized (10-20 s each): `vvcast serve`
and `vvcast replay` in a loopback-only network namespace of their own (headset/network_faults.py makes the loss,
cap and blackout and measures the replay), each against the behaviour it guards:

- 2 % loss each way: no gap over 500 ms, >= 95 % of the frames the server sent shown (the video's loss recovery);
- the poses on the unordered data channel under 10 % loss each way (from 4 s in, once the session is up): the
  oldest pose a frame was rendered from under 200 ms (on the WebSocket's TCP a lost segment whose retransmission is
  lost too holds every later pose for the retransmission timeout, 200 ms at least and doubling: at 60 poses a second
  that comes several times in 12 s at 10 %, and about once in 40 s at 2 %);
- a 3 s blackout: the same session back within 2 s of the network's return, no frame shown over 500 ms late;
- a 3 Mbit/s cap on the HoloLens-2-class request: the bitrate under the cap within 10 s;
- the quality controller with `adapt` on: a Quest-3-class request this box cannot hold steps down within 10 s, and
  then >= 80 % of its rate is shown (more than a controller that stops at its first step shows).

Bounds are loose for a loaded 2-core CI box and still fail without the fix each guards (docs/measurements.md)."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from needs import require_root, tool
from timed_bounds import record_bound

from headset.network_faults import (
    HOLOLENS2,
    QUEST3,
    VGA,
    Condition,
    Network,
    cap_rule,
    loss_rule,
    run_condition,
    settle_s,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

REPO = Path(__file__).resolve().parents[2]
PORT = 18790  # inside the test's own namespace: nothing else listens there
# the blackout's and the pose test's stream: small enough that a loaded 2-core box renders, encodes and decodes it
# with time to spare, so what the network does is what is measured
SMALL = ["--width", "320", "--height", "240", "--codec", "vp8"]


@pytest.fixture(scope="module")
def network() -> Iterator[Network]:
    """A network namespace with only ``lo``, up; commands run in it through ``ip netns exec``."""
    require_root("a network namespace, iptables and tc need root")
    for name in ("ip", "iptables", "tc"):
        tool(name)
    ns = f"vvcast-net-{os.getpid()}"
    subprocess.run(["ip", "netns", "delete", ns], capture_output=True)  # a leftover from a killed run
    subprocess.run(["ip", "netns", "add", ns], check=True, capture_output=True)
    try:
        subprocess.run(["ip", "-n", ns, "link", "set", "lo", "up"], check=True, capture_output=True)
        yield Network(["ip", "netns", "exec", ns])
    finally:
        subprocess.run(["ip", "netns", "delete", ns], capture_output=True)


def _replay(
    network: Network, trace: Path, out: Path, c: Condition, duration_s: float, warmup_s: float, **kw: Any
) -> dict[str, Any]:
    # not niced below this test (no delayer here): at the priority the suite runs at
    r = run_condition(c, trace, duration_s, warmup_s, out, port=PORT, cwd=REPO, network=network, nice=False, **kw)
    assert "error" not in r, r
    brief = {k: v for k, v in r.items() if k not in ("bitrate_series", "quality_series")}
    print(c.name, brief, r.get("quality_series"), r.get("bitrate_series"))
    return r


@pytest.fixture(scope="module")
def loss2(network: Network, hololens_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    # 640x480: a few hundred packets a second, so that a lost retransmission (about one loss in 25) comes in 12 s
    c = Condition("loss2", "640x480 @ 30, 2% loss each way", VGA, [loss_rule(0.02)])
    return _replay(network, hololens_dir / "2.csv", tmp_path_factory.mktemp("loss2"), c, 12.0, 3.0)


def test_two_percent_loss_keeps_the_video_coming(loss2: dict[str, Any], request: pytest.FixtureRequest) -> None:
    # the margin is on what was lost (a loaded box loses more frames, it cannot show more than it rendered)
    record_bound(request.node.nodeid, "lost_of_rendered", 1.0 - loss2["shown_of_rendered"], 0.05, "max")
    record_bound(request.node.nodeid, "max_gap_ms", loss2["max_gap_ms"], 500.0, "max")
    assert loss2["shown_of_rendered"] >= 0.95, loss2
    assert loss2["max_gap_ms"] <= 500, loss2


def test_poses_on_the_data_channel_stay_fresh_under_loss(
    network: Network, hololens_dir: Path, tmp_path, request: pytest.FixtureRequest
) -> None:
    # the loss starts once the session and its data channel are up: what is measured is a running session's poses,
    # not how soon a data channel opens under 10 % loss (the fake headset sends on the WebSocket until it is open)
    c = Condition("loss10", "320x240 @ 30, 10% loss each way from 4 s", SMALL, [loss_rule(0.10)], setup_at_s=4.0)
    r = _replay(network, hololens_dir / "2.csv", tmp_path, c, 12.0, 4.0)
    # a TCP hold lasts the retransmission timeout (200 ms at least) on top of the frame's own time, so the bound
    # leaves a loaded box's render and encode time to the data channel (what each gave: docs/measurements.md)
    oldest = r["pose_to_encoder_max"]
    record_bound(request.node.nodeid, "pose_to_encoder_max_ms", oldest, 200.0, "max")
    assert oldest is not None and oldest < 200, r
    via = r["poses_via"]
    assert via["datachannel"] > 10 * via.get("websocket", 0), via


def test_a_three_second_blackout_resumes_the_same_session(
    network: Network, hololens_dir: Path, tmp_path, request: pytest.FixtureRequest
) -> None:
    c = Condition("blackout", "320x240 @ 30, 3 s blackout", SMALL, blackout_at_s=8.0, blackout_s=3.0)
    r = _replay(network, hololens_dir / "2.csv", tmp_path, c, 14.0, 2.0)
    assert r["sessions"] == 1 and r["aborted"] is None, r  # the session survived the blackout ...
    record_bound(request.node.nodeid, "resume_ms", r["resume_ms"], 2000.0, "max")
    assert r["resume_ms"] is not None and r["resume_ms"] <= 2000, r  # ... and its frames came back soon after
    assert r["late_500_after_blackout"] == 0, r


def test_the_bitrate_settles_under_a_three_mbit_cap(
    network: Network, hololens_dir: Path, tmp_path, request: pytest.FixtureRequest
) -> None:
    c = Condition("cap3", "2x 1440x936 @ 60, 3 Mbit/s cap", HOLOLENS2, [cap_rule(3)])
    r = _replay(network, hololens_dir / "2.csv", tmp_path, c, 15.0, 0.0)
    settle = settle_s(r, 3000.0)
    record_bound(request.node.nodeid, "settle_s", settle, 10.0, "max")
    assert settle is not None and settle <= 10, (settle, r["bitrate_series"])


def test_the_controller_steps_a_request_down_and_holds_its_rate(
    network: Network, hololens_dir: Path, tmp_path, request: pytest.FixtureRequest
) -> None:
    c = Condition("quest3", "2x 2064x2208 @ 72, H.264", QUEST3)
    r = _replay(network, hololens_dir / "2.csv", tmp_path, c, 10.0, 10.0)
    series = r["quality_series"]
    assert series, r
    t0 = series[0][0]
    down = [t for t, scale, fps, _ in series if (scale, fps) != (series[0][1], series[0][2])]
    record_bound(request.node.nodeid, "step_down_ms", down[0] - t0 if down else None, 10_000.0, "max")
    assert down and down[0] - t0 <= 10_000, series
    # >= 80 % of the rate tells a controller that steps to a size the box holds (89.7-99.9 % in 14 runs on the quiet
    # box, the trace's busy stretch included; 89.6 % in a CI run) from one that stops after its first step (38-56 fps
    # at 0.35 in the runs' per-second stats: 53-78 %) or never steps (6-12 fps); whether the stream holds the
    # class's 68 fps is benchmarks.network's to say, over 40 s (docs/measurements.md, 2026-12-25)
    record_bound(request.node.nodeid, "missed_fraction", 1.0 - r["shown_fraction"], 0.2, "max")  # as lost_of_rendered
    assert r["shown_fraction"] >= 0.8, (r["fps"], r["stream"], series)
