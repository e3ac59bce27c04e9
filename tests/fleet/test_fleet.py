"""Issue 18's targets on a fleet of three render nodes (capacity 2 each) behind HAProxy, all processes on this
machine (tests/fleet/fleet.py): placement 2/2/2 and a clear "full" for a 7th headset; a node stopped with SIGTERM
(drain) or killed with SIGKILL, its sessions back on other nodes within 3 s / 5 s; a rolling restart of all three
with no gap over 3 s. Replays are real: aiortc peers, real renders, 320x240 at 15 fps so that it fits on 2 cores.

Needs Debian's haproxy (scripts/install.sh installs it); skipped with the reason without it."""

from __future__ import annotations

import asyncio
import math
import signal
import time
from pathlib import Path

import pytest
from fleet_kit import CAPACITY, DRAIN_S, HEIGHT, WIDTH, Fleet, gap_after, haproxy_binary
from needs import require
from timed_bounds import record_bound

from headset import ReplayConfig, ReplaySession
from headset.link import ReplayError
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate

pytestmark = [pytest.mark.slow, pytest.mark.fleet, pytest.mark.timeout(300)]

SIGTERM_BACK_MS = 3000.0  # issue 18's targets
SIGKILL_BACK_MS = 5000.0
ROLLING_GAP_MS = 3000.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    require(haproxy_binary(), "haproxy", "apt-get install haproxy; scripts/install.sh does")
    fleet = Fleet(tmp_path_factory.mktemp("fleet"))
    try:
        fleet.start()
        yield fleet
    finally:
        fleet.stop()
        print(f"fleet logs in {fleet.workdir}")


@pytest.fixture(scope="module")
def trace(hololens_dir: Path):
    return load_trace(hololens_dir / "1.csv")


def _replay(trace, url: str, duration_s: float, reconnect: bool = True) -> ReplaySession:
    # no sound: placement and drains are what is tested, and seven headsets' sound decoded in this one process (one
    # interpreter, beside three nodes on the box's two cores) took the time their frames needed
    config = ReplayConfig(
        url=url, duration_s=duration_s, width=WIDTH, height=HEIGHT, warmup_s=0.5, reconnect=reconnect, audio=False
    )
    return ReplaySession(trace, config, lambda t: interpolate(trace, t))


def _shown(result) -> list[float]:
    return [f.shown_ms for f in result.frames]


def _logs(fleet: Fleet) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-2500:]}" for p in sorted(fleet.workdir.glob("*.log")))


def test_six_sessions_land_two_per_node_and_a_seventh_is_told_full(
    fleet: Fleet, trace, request: pytest.FixtureRequest
) -> None:
    async def main():
        # five long replays and one that ends early, freeing a slot for the seventh
        long = [asyncio.ensure_future(_replay(trace, fleet.url, 24.0).run()) for _ in range(5)]
        await asyncio.sleep(0.3)
        short = asyncio.ensure_future(_replay(trace, fleet.url, 10.0).run())
        placement = await fleet.wait_placement(6, 60)
        status = await asyncio.to_thread(fleet.server_status)
        t0 = time.monotonic()
        with pytest.raises(ReplayError) as refused:
            await _replay(trace, fleet.url, 5.0, reconnect=False).run()
        full_answer_s = time.monotonic() - t0
        front_door = await asyncio.to_thread(fleet.upgrade_answer)
        await short
        # the slot the short one freed: the seventh gets in (a headset would retry; so does this, each second)
        seventh = None
        t1 = time.monotonic()
        while seventh is None and time.monotonic() - t1 < 10:
            try:
                seventh = await _replay(trace, fleet.url, 6.0, reconnect=False).run()
            except ReplayError as exc:
                print(f"7th at +{time.monotonic() - t1:.2f} s: {exc}; placement {fleet.placement()}")
                await asyncio.sleep(1.0)
        # from the slot freeing to the seventh's first frame shown
        admitted_s = (min(_shown(seventh)) / 1000.0 - t1) if seventh is not None and seventh.frames else None
        results = await asyncio.gather(*long)
        return placement, status, str(refused.value), full_answer_s, front_door, seventh, admitted_s, results

    placement, status, refusal, full_answer_s, front_door, seventh, admitted_s, results = asyncio.run(main())
    print(f"placement {placement}, front door {status}")
    print(f"7th: refused in {full_answer_s:.2f} s: {refusal!r}; first frame {admitted_s} s after a slot freed")
    assert sorted(placement.values()) == [CAPACITY] * 3, placement
    print(f"the front door's answer to a WebSocket upgrade while full: {front_door}")
    assert "HTTP 503" in refusal, refusal
    status_code, reason, body = front_door
    assert status_code == 503 and "full" in reason.lower() and body["status"] == "full", front_door
    record_bound(request.node.nodeid, "full_answer_s", full_answer_s, 3.0, "max")
    assert full_answer_s < 3.0
    assert seventh is not None, _logs(fleet)
    record_bound(request.node.nodeid, "seventh_frames", seventh.summary["frames_received_total"], 30.0, "min")
    assert seventh.summary["frames_received_total"] > 30, seventh.summary
    for r in results:
        assert not r.summary["aborted"] and len(r.summary["sessions"]) == 1, r.summary["reconnects"]


async def _wait_then(seconds: float) -> None:
    await asyncio.sleep(seconds)


def _busiest(fleet: Fleet):
    placement = fleet.placement()
    name = max(placement, key=lambda k: placement[k] or 0)
    return next(n for n in fleet.nodes if n.name == name), placement


def test_sigterm_drain_and_sigkill_move_sessions_to_other_nodes(
    fleet: Fleet, trace, request: pytest.FixtureRequest
) -> None:
    fleet.wait_all_ready(60)
    events: list[tuple[str, str, float, dict]] = []

    async def stop_and_restart(sig: int) -> None:
        node, placement = await asyncio.to_thread(_busiest, fleet)
        assert placement[node.name] == CAPACITY, placement
        at_ms = time.monotonic() * 1000.0
        node.signal(sig)
        events.append((signal.Signals(sig).name, node.name, at_ms, placement))
        await asyncio.to_thread(node.wait_exit, DRAIN_S + 15)
        node.start()
        await asyncio.to_thread(fleet.wait_node_ready, node, 90)

    async def main():
        # 4 sessions: 2 on one node, 1 on each other, so the busiest node's 2 have somewhere to go
        replays = [asyncio.ensure_future(_replay(trace, fleet.url, 60.0).run()) for _ in range(4)]
        await fleet.wait_placement(4, 60)
        await asyncio.sleep(4.0)
        await stop_and_restart(signal.SIGTERM)
        await fleet.wait_placement(4, 20)
        await asyncio.sleep(2.0)
        await stop_and_restart(signal.SIGKILL)
        assert not any(r.done() for r in replays), "the replays ended before the node killed came back"
        return await asyncio.gather(*replays)

    results = asyncio.run(main())
    report = []
    for i, (kind, node, at_ms, placement) in enumerate(events):
        limit = SIGTERM_BACK_MS if kind == "SIGTERM" else SIGKILL_BACK_MS
        # a reconnect is this event's when it came within 5 s after it and before the next event (the SIGKILL can
        # follow the SIGTERM by under 5 s when the drained node restarts quickly)
        end_ms = min(at_ms + 5000.0, events[i + 1][2] if i + 1 < len(events) else math.inf)
        moved = [r for r in results if any(at_ms <= e["lost_ms"] < end_ms for e in r.summary["reconnects"])]
        gaps = [gap_after(_shown(r), at_ms) for r in moved]
        report.append((kind, node, placement, [round(g) for g in gaps], limit))
        print(f"{kind} {node} (placement before {placement}): moved {len(moved)}, gaps {[round(g) for g in gaps]} ms")
    for r in results:
        print(
            "reconnects",
            [
                (round(e["back_ms"] - e["lost_ms"]) if e["back_ms"] else None, e["attempts"], e["reason"])
                for e in r.summary["reconnects"]
            ],
        )
    for r in results:
        assert not r.summary["aborted"], r.summary["aborted"]
        assert all(e["back_ms"] is not None for e in r.summary["reconnects"]), r.summary["reconnects"]
    for kind, node, _placement, gaps, limit in report:
        assert len(gaps) == CAPACITY, (kind, node, gaps, _logs(fleet))
        record_bound(request.node.nodeid, f"{kind.lower()}_gap_ms", max(gaps), limit, "max")
        assert max(gaps) < limit, (kind, node, gaps)


def test_rolling_restart_with_drain_keeps_every_replay_running(
    fleet: Fleet, trace, request: pytest.FixtureRequest
) -> None:
    fleet.wait_all_ready(60)

    async def main():
        # 3 sessions, one per node: each drain moves one; fewer clients keep the restarts short on 2 cores
        replays = [asyncio.ensure_future(_replay(trace, fleet.url, 75.0).run()) for _ in range(3)]
        await fleet.wait_placement(3, 60)
        await asyncio.sleep(3.0)
        restarts = []
        for node in fleet.nodes:
            t0 = time.monotonic()
            node.signal(signal.SIGTERM)
            await asyncio.to_thread(node.wait_exit, DRAIN_S + 15)
            node.start()
            await asyncio.to_thread(fleet.wait_node_ready, node, 90)
            restarts.append((node.name, round(time.monotonic() - t0, 1)))
        assert not any(r.done() for r in replays), "the replays ended before the rolling restart did"
        return restarts, await asyncio.gather(*replays)

    restarts, results = asyncio.run(main())
    print(f"restarts (node, s from SIGTERM to ready): {restarts}")
    for r in results:
        s = r.summary
        back = [round(e["back_ms"] - e["lost_ms"]) for e in s["reconnects"] if e["back_ms"]]
        print(f"sessions {len(s['sessions'])}, back after {back} ms, max gap {s['max_gap_ms']:.0f} ms")
    for r in results:
        s = r.summary
        assert not s["aborted"], s["aborted"]
        record_bound(request.node.nodeid, "max_gap_ms", s["max_gap_ms"], ROLLING_GAP_MS, "max")
        assert s["max_gap_ms"] < ROLLING_GAP_MS, (s["max_gap_ms"], s["reconnects"])
