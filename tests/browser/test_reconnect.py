"""The page reconnects by itself: after the server restarts (same port) and after a server that goes silent."""

from __future__ import annotations

import signal

import pytest

from .harness import PageLog, free_port, start_server, stats, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_reconnects_after_server_restart(browser_ctx, tmp_path):
    port = free_port()
    server = start_server(tmp_path, port=port)
    try:
        page = browser_ctx.new_page()
        log = PageLog(page)
        page.goto(server.url + "/?stats=1")
        s = wait_stats(page, "s.connected && s.framesShown >= 20", 60, log, "first session streaming")
        first_session = s["session"]

        server.stop()
        s = wait_stats(page, "!s.connected && s.connectionState === 'reconnecting'", 15, log, "drop noticed")
        assert "reconnecting" in page.inner_text("#status")

        server = start_server(tmp_path, port=port)
        s = wait_stats(
            page, f"s.connected && s.session !== {first_session!r}", 60, log, "reconnected to the new server"
        )
        shown = s["framesShown"]
        s = wait_stats(page, f"s.framesShown >= {shown + 20}", 30, log, "frames flow again")
        assert s["sessions"] == 2 and s["reconnectAttempts"] >= 1
        frames = page.evaluate(
            f"() => window.vvcast.shownLog.filter((x) => x.session === {s['session']!r}).map((x) => x.frame)"
        )
        assert len(frames) >= 20 and all(b > a for a, b in zip(frames, frames[1:], strict=False))
        assert stats(page)["framesOutOfOrder"] == 0

        # a network drop that closes nothing: the server freezes (SIGSTOP), the socket stays open but silent
        second_session = s["session"]
        server.proc.send_signal(signal.SIGSTOP)
        try:
            s = wait_stats(page, "s.connectionState === 'reconnecting'", 15, log, "silence noticed")
            assert "no message from the server" in s["connectionDetail"], s["connectionDetail"]
        finally:
            server.proc.send_signal(signal.SIGCONT)
        s = wait_stats(page, f"s.connected && s.session !== {second_session!r}", 60, log, "reconnected after the drop")
        shown = s["framesShown"]
        wait_stats(page, f"s.framesShown >= {shown + 10}", 30, log, "frames flow after the drop")
    finally:
        server.stop()
