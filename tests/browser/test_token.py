"""A server with a token: the page without it is refused and says why; with `?token=` it streams."""

from __future__ import annotations

import pytest

from .harness import PageLog, running_server, wait_stats

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_token_in_the_page_url(browser_ctx, tmp_path):
    token = "t0k-3n_for+tests"
    with running_server(tmp_path, extra=["--token", token]) as server:
        page = browser_ctx.new_page()
        log = PageLog(page)
        page.goto(server.url + "/")
        s = wait_stats(page, "s.reconnectAttempts >= 1", 15, log, "refused without the token")
        assert s["connected"] is False and s["sessions"] == 0
        assert "token" in s["connectionDetail"], s["connectionDetail"]

        page.goto(server.url + "/?token=" + "t0k-3n_for%2Btests")
        s = wait_stats(page, "s.connected && s.framesShown >= 10", 60, log, "streaming with the token")
        assert s["sessions"] == 1
        # the token left the address bar (and the history) once the page had read it
        assert "token" not in page.evaluate("location.href"), page.evaluate("location.href")
        # asked from the page (Playwright's own request API runs outside the tests' network namespace)
        policy = page.evaluate("async () => (await fetch('/')).headers.get('referrer-policy')")
        assert policy == "no-referrer"
