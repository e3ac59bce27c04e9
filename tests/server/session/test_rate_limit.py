from __future__ import annotations

from server.session.rate_limit import RateLimiter, Verdict


def test_token_bucket_refuses_answers_once_and_flags_a_flood():
    now = [0.0]
    rl = RateLimiter(rate_per_s=10, flood_refusals_per_s=5, clock=lambda: now[0])
    assert [rl.check() for _ in range(10)] == [Verdict.ACCEPT] * 10
    assert rl.check() is Verdict.REFUSE
    assert [rl.check() for _ in range(4)] == [Verdict.REFUSE_SILENTLY] * 4
    assert rl.check() is Verdict.FLOOD
    now[0] = 1.5  # a second and a half later the bucket is full again and the flood window reset
    assert [rl.check() for _ in range(10)] == [Verdict.ACCEPT] * 10
    assert rl.check() is Verdict.REFUSE
