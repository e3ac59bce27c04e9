"""`vvcast serve --processes 2` as real processes on 127.0.0.1 (a front and two workers, real renders, real
aiortc fake headsets at 320x240 @ 15 fps): sessions placed by open sessions, the box's /readyz and /metrics summed
from the workers', SIGTERM draining both workers while the front answers 503, and a worker killed with SIGKILL
started again while the other worker's session streams on."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import aiohttp
import pytest
from prometheus_client.parser import text_string_to_metric_families
from serve_kit import free_port, self_signed

from headset import ReplayConfig, ReplaySession
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate
from server.web.box.pool import START_WITHIN_S

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]
FPS = 15
#: the untouched session's frames while the other worker dies and starts again: at 15 fps one comes every 67 ms;
#: a second without one (15 frame times) is a stall of the session, not the box's load, and fails. The killed
#: worker's headset reconnects meanwhile onto this same worker (the only one up), whose event loop sets its new
#: session up beside the untouched one: that set-up, not the dead worker, is the largest gap seen
MAX_GAP_MS = 1000.0
TOKEN = "box-test-token-0123456789"
DRAIN_S = 2.0


def _serve(port: int, log: Path, *options: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--processes", "2", "--fps", str(FPS)]
    return subprocess.Popen(
        [*cmd, *options],
        stdout=log.open("ab"),
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


async def _get(url: str, **headers: str) -> tuple[int, dict | str] | None:
    with contextlib.suppress(aiohttp.ClientError, OSError, asyncio.TimeoutError):
        async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=2.0)) as http:
            async with http.get(url, headers=headers) as r:
                body = await r.json() if r.content_type == "application/json" else await r.text()
                return r.status, body
    return None


async def _until(check, within_s: float, what: str) -> None:
    deadline = time.monotonic() + within_s
    while not await check():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {within_s} s: {what}")
        await asyncio.sleep(0.1)


async def _ready(base: str) -> dict:
    async def up() -> bool:
        got = await _get(base + "/readyz")
        return got is not None and got[0] == 200

    await _until(up, 2 * START_WITHIN_S, "the box answering /readyz 200")
    got = await _get(base + "/readyz")
    assert got is not None
    return got[1]  # type: ignore[return-value]


def _series(text: str, name: str) -> float:
    return sum(s.value for f in text_string_to_metric_families(text) for s in f.samples if s.name == name)


def _replays(
    hololens_dir: Path, base: str, n: int, *, reconnect: bool, token: str | None = None
) -> list[ReplaySession]:
    out = []
    for i in range(n):
        trace = load_trace(hololens_dir / f"{i + 1}.csv")
        config = ReplayConfig(
            url=base,
            token=token,
            duration_s=90.0,
            width=320,
            height=240,
            warmup_s=0.5,
            reconnect=reconnect,
            late_drop_ms=None,  # every frame that comes is counted: the mechanism here, not how late it is
        )
        out.append(ReplaySession(trace, config, lambda t, trace=trace: interpolate(trace, t)))
    return out


def _stop(server: subprocess.Popen) -> None:
    if server.poll() is None:
        server.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            server.wait(30)
    if server.poll() is None:
        server.kill()
        server.wait()


def test_three_sessions_go_two_and_one_and_the_box_drains_as_one(hololens_dir: Path, tmp_path: Path):
    port, log = free_port(), tmp_path / "serve.log"
    base = f"http://127.0.0.1:{port}"

    async def main():
        server = _serve(port, log, "--drain-s", "5", "--token", TOKEN)
        try:
            ready = await _ready(base)
            assert ready["max_sessions"] == 8 and [w["max_sessions"] for w in ready["workers"]] == [4, 4]
            # the front is the box's one door: the web client, the token and the Origin as one process has them
            page = await _get(base + "/")
            assert page is not None and page[0] == 200 and "<html" in str(page[1]).lower()
            assert (await _get(base + "/metrics"))[0] == 401  # type: ignore[index]
            ws_url = base.replace("http", "ws") + "/ws"
            async with aiohttp.ClientSession() as http:
                for headers, status in (({}, 401), ({"Origin": "https://evil.example"}, 403)):
                    query = "" if status == 401 else f"?token={TOKEN}"
                    with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                        await http.ws_connect(ws_url + query, headers=headers)
                    assert refused.value.status == status
            # and a worker asked directly wants the token too: the front passes it on, the workers check it
            assert (await _get(ready["workers"][0]["url"] + "/metrics"))[0] == 401  # type: ignore[index]
            sessions = _replays(hololens_dir, base, 3, reconnect=False, token=TOKEN)
            replays = [asyncio.ensure_future(r.run()) for r in sessions]

            async def streaming() -> bool:
                return all(r.live().shown >= 10 for r in sessions)

            await _until(streaming, 90, "every replay streaming")
            status, box = await _get(base + "/readyz")  # type: ignore[misc]
            assert status == 200 and box["sessions"] == 3, box
            assert sorted(w["sessions"] for w in box["workers"]) == [1, 2], box
            # each worker's own count says the same: the sessions are really there, not only counted by the front
            own = [await _get(w["url"] + "/readyz") for w in box["workers"]]
            assert sorted(o[1]["sessions"] for o in own) == [1, 2], own  # type: ignore[index]
            auth = {"Authorization": f"Bearer {TOKEN}"}
            worker_metrics = [(await _get(w["url"] + "/metrics", **auth))[1] for w in box["workers"]]  # type: ignore[index]
            _, front_metrics = await _get(base + "/metrics", **auth)  # type: ignore[misc]
            assert _series(front_metrics, "vvcast_sessions_open") == 3
            assert _series(front_metrics, "vvcast_sessions_opened_total") == 3
            assert [_series(t, "vvcast_sessions_open") for t in worker_metrics] in ([1, 2], [2, 1])
            # a counter read after the workers' own: at least their sum
            sent = sum(_series(t, "vvcast_frames_sent_total") for t in worker_metrics)
            assert sent > 0 and _series(front_metrics, "vvcast_frames_sent_total") >= sent
            assert _series(front_metrics, "vvcast_box_workers") == 2

            server.send_signal(signal.SIGTERM)
            seen: list[tuple[int, str]] = []
            while (got := await _get(base + "/readyz")) is not None:
                seen.append((got[0], got[1]["status"]))  # type: ignore[index]
                await asyncio.sleep(0.02)
            results = await asyncio.gather(*replays)
            await asyncio.to_thread(server.wait, 30)
            return seen, results
        finally:
            _stop(server)

    seen, results = asyncio.run(main())
    text = log.read_text()
    assert seen and all(s == (503, "draining") for s in seen), seen
    for result in results:  # each heard its worker's 1012 ("service restart": reconnect), passed on by the front
        assert result.summary["aborted"] == "the server closed the WebSocket (code 1012)", result.summary["aborted"]
    asked = sorted(int(line.split("draining: ")[1].split()[0]) for line in text.splitlines() if "draining: " in line)
    assert asked == [1, 2], text[-3000:]  # both workers drained their own sessions
    assert server_exit_ok(text)


def server_exit_ok(text: str) -> bool:
    return "Traceback" not in text


def test_a_killed_worker_is_started_again_and_the_other_streams_on(hololens_dir: Path, tmp_path: Path):
    port, log = free_port(), tmp_path / "serve.log"
    base = f"http://127.0.0.1:{port}"

    async def main():
        server = _serve(port, log)
        try:
            await _ready(base)
            sessions = _replays(hololens_dir, base, 2, reconnect=True)
            replays = [asyncio.ensure_future(r.run()) for r in sessions]

            async def streaming() -> bool:
                return all(r.live().shown >= 10 and r.live().connected for r in sessions)

            await _until(streaming, 90, "both replays streaming")
            _, box = await _get(base + "/readyz")  # type: ignore[misc]
            assert [w["sessions"] for w in box["workers"]] == [1, 1], box
            victim = box["workers"][0]
            killed_ms = time.monotonic() * 1000.0
            os.kill(victim["pid"], signal.SIGKILL)
            states: list[str] = []
            seen: dict[str, tuple[int, dict]] = {}

            async def worker0(want) -> bool:
                got = await _get(base + "/readyz")
                if got is None:
                    return False
                w = got[1]["workers"][0]  # type: ignore[index]
                states.append(w["state"])
                if want(w):
                    seen[w["state"]] = (got[0], got[1])  # type: ignore[assignment]
                    return True
                return False

            # started again: killed once more while it starts, it is a worker that failed to start, named in
            # /readyz while the box stays ready on the other; then it is started again
            await _until(
                lambda: worker0(lambda w: w["state"] == "starting" and w["pid"] not in (None, victim["pid"])),
                30,
                "the killed worker being started again",
            )
            os.kill(seen["starting"][1]["workers"][0]["pid"], signal.SIGKILL)
            await _until(lambda: worker0(lambda w: w["state"] == "failed"), 30, "the worker that failed its start")
            await _until(
                lambda: worker0(lambda w: w["state"] == "up" and w["restarts"] == 2),
                2 * START_WITHIN_S,
                "the killed worker started again",
            )

            async def both_back() -> bool:
                return all(r.live().connected for r in sessions) and sum(r.live().reconnects for r in sessions) == 1

            await _until(both_back, 60, "the killed worker's headset streaming again")
            await asyncio.sleep(2.0)
            _, after = await _get(base + "/readyz")  # type: ignore[misc]
            restarted_ms = time.monotonic() * 1000.0
            for r in sessions:
                r.stop("the test is done")
            return killed_ms, restarted_ms, states, seen, after, await asyncio.gather(*replays)
        finally:
            _stop(server)

    killed_ms, restarted_ms, states, seen, after, results = asyncio.run(main())
    text = log.read_text()
    assert {"exited", "starting", "failed"} <= set(states), states  # /readyz said it was down before it was back
    status, failed = seen["failed"]
    assert status == 200 and failed["status"] == "ready", failed  # the other worker serves
    assert failed["workers"][0]["error"].startswith("did not start (killed by SIGKILL)"), failed
    assert failed["max_sessions"] == 4, failed  # the box's capacity is the workers' that are up
    assert "worker 0: did not start (killed by SIGKILL)" in text, text[-3000:]
    assert "worker 0: exited (killed by SIGKILL)" in text, text[-3000:]
    assert after["status"] == "ready" and all(w["state"] == "up" for w in after["workers"]), after
    reconnects = sorted(len(r.summary["reconnects"]) for r in results)
    assert reconnects == [0, 1], [r.summary["reconnects"] for r in results]
    untouched = next(r for r in results if not r.summary["reconnects"])
    shown = sorted(f.shown_ms for f in untouched.frames if f.shown_ms is not None)
    during = [t for t in shown if killed_ms <= t <= restarted_ms]
    gaps = [b - a for a, b in zip(during, during[1:], strict=False)]
    print(f"the other worker's session: {len(during)} frames while worker 0 restarted, largest gap {max(gaps):.0f} ms")
    assert len(during) >= 2 and max(gaps) <= MAX_GAP_MS, max(gaps)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie, ended but not yet reaped by its new parent, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def test_tls_ends_at_the_front_a_session_streams_through_it_and_no_worker_outlives_it(
    hololens_dir: Path, tmp_path: Path
):
    import ssl

    cert, key = self_signed(tmp_path)
    port, log = free_port(), tmp_path / "serve.log"
    base = f"https://127.0.0.1:{port}"
    ctx = ssl.create_default_context(cafile=str(cert))

    async def main():
        server = _serve(port, log, "--cert", str(cert), "--key", str(key), "--token", TOKEN, "--drain-s", str(DRAIN_S))
        try:
            deadline = time.monotonic() + 2 * START_WITHIN_S
            box = None
            async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(ssl=ctx)) as http:
                while box is None and time.monotonic() < deadline:
                    with contextlib.suppress(aiohttp.ClientError, OSError):
                        async with http.get(base + "/readyz") as r:
                            box = await r.json() if r.status == 200 else None
                    await asyncio.sleep(0.2)
            assert box is not None, log.read_text()[-2000:]
            assert all(w["url"].startswith("http://127.0.0.1:") for w in box["workers"]), box
            trace = load_trace(hololens_dir / "1.csv")
            config = ReplayConfig(
                url=base, token=TOKEN, duration_s=60.0, width=320, height=240, warmup_s=0.5, ssl_context=ctx
            )
            replay = ReplaySession(trace, config, lambda t: interpolate(trace, t))
            task = asyncio.ensure_future(replay.run())

            async def streaming() -> bool:
                return replay.live().shown >= 10 or task.done()

            await _until(streaming, 90, "the replay streaming over wss:// through the front")
            replay.stop("the test is done")
            result = await task
            # a front killed outright takes its workers with it (they hear SIGTERM and drain): none outlives it
            server.kill()
            server.wait()
            pids = [w["pid"] for w in box["workers"]]

            async def workers_gone() -> bool:
                return not any(_alive(pid) for pid in pids)

            await _until(workers_gone, DRAIN_S + 10.0, f"the workers {pids} ending with their front")
            return result
        finally:
            _stop(server)

    result = asyncio.run(main())
    assert result.summary["aborted"] == "the test is done", result.summary["aborted"]
    assert result.summary["frames_received_total"] >= 10
