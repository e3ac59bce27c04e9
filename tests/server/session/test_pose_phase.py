"""server/session/pose_phase.py: ticks move to just after the poses arrive when the poses come at the frame rate
or a multiple of it, the stream's rate holds, and poses at an unrelated rate leave the ticks alone. Simulated
clocks: poses on a grid with late-only jitter (network and event-loop delays), ticks advanced as the video track
advances them."""

from __future__ import annotations

import random
import statistics

import pytest

from server.session.pose_phase import MAX_STEP, PosePhase


def simulate(pose_hz: float, fps: float, ticks: int, phase: PosePhase | None, seed: int = 1, start_s: float = 0.0123):
    """(age of the newest arrived pose at each tick (s), tick intervals (s)) over ``ticks`` ticks."""
    rng = random.Random(seed)
    g, period = 1.0 / pose_hz, 1.0 / fps
    arrivals = [0.5 + k * g + rng.expovariate(1.0 / 0.0008) for k in range(int((ticks * period + 2) * pose_hz))]
    arrivals.sort()
    ages, intervals = [], []
    fed = 0
    tick = 0.5 + start_s + 10 * g
    previous = None
    for _ in range(ticks):
        while fed < len(arrivals) and arrivals[fed] <= tick:
            if phase is not None:
                phase.pose_arrived(arrivals[fed])
            fed += 1
        ages.append(tick - arrivals[fed - 1])
        if previous is not None:
            intervals.append(tick - previous)
        previous = tick
        tick += period + (phase.adjustment_s(tick, period) if phase is not None else 0.0)
    return ages, intervals


@pytest.mark.parametrize(("pose_hz", "fps"), [(60.0, 30.0), (60.0, 60.0), (72.0, 72.0), (90.0, 45.0)])
def test_ticks_lock_just_after_the_poses(pose_hz: float, fps: float) -> None:
    g, period = 1.0 / pose_hz, 1.0 / fps
    free_ages, locked_ages = [], []
    for start in (k * g / 6 for k in range(6)):  # ticks starting anywhere in the pose interval
        free, _ = simulate(pose_hz, fps, 400, None, start_s=start)
        locked, intervals = simulate(pose_hz, fps, 400, PosePhase(), start_s=start)
        settled = locked[150:]
        assert statistics.median(settled) <= 0.0035, (start, statistics.median(settled))
        # the share of ticks that came before that period's pose had arrived (then the pose is one interval old)
        assert sum(a > 0.5 * g for a in settled) <= 0.12 * len(settled)
        assert all(abs(i - period) <= MAX_STEP * period + 1e-9 for i in intervals)
        assert abs(statistics.mean(intervals[150:]) - period) < 0.002 * period  # the rate holds
        free_ages += free[150:]
        locked_ages += settled
    # on the server's own clock the newest pose is on average about half an interval old
    assert statistics.median(free_ages) > 0.35 * g
    assert statistics.median(locked_ages) < 0.5 * statistics.median(free_ages)


def test_poses_at_another_rate_leave_the_ticks_alone() -> None:
    phase = PosePhase()
    _, intervals = simulate(60.0, 72.0, 200, phase)
    assert phase.last_error_s is None
    assert all(i == pytest.approx(1.0 / 72.0) for i in intervals)


def test_too_few_poses_leave_the_ticks_alone() -> None:
    phase = PosePhase()
    for k in range(5):
        phase.pose_arrived(k / 60.0)
    assert phase.adjustment_s(0.2, 1.0 / 60.0) == 0.0 and phase.pose_interval_s() is None
