"""A trace played longer than it was recorded: forward, then backward, then forward again (a soak run of minutes
from a recording of one). Going back over the same samples keeps the head's path continuous where a jump back to
the start would teleport it; the motion is the recording's, reversed in time on the way back."""

from __future__ import annotations

import dataclasses

import numpy as np

from predictor.traces.types import Trace


def ping_pong(trace: Trace, duration_s: float) -> Trace:
    """``trace`` forward, backward, forward, ... until it covers at least ``duration_s`` s from its first sample
    (the same trace when it already does). Times stay strictly increasing: each leg backward repeats the forward
    leg's intervals in reverse order; quaternions scalar last, as given."""
    if len(trace.t_s) < 2:
        raise ValueError("a trace of fewer than two samples cannot be played back and forth")
    t0 = float(trace.t_s[0])
    span_s = float(trace.t_s[-1]) - t0
    if span_s >= duration_s:
        return trace
    legs = int(np.ceil(duration_s / span_s))
    forward = np.arange(len(trace.t_s))
    index, times = [forward], [trace.t_s - t0]
    for leg in range(1, legs):
        order = forward[::-1] if leg % 2 else forward
        offsets = span_s - (trace.t_s[order] - t0) if leg % 2 else trace.t_s[order] - t0
        index.append(order[1:])  # the turning sample is the last leg's end
        times.append(leg * span_s + offsets[1:])
    idx = np.concatenate(index)
    return dataclasses.replace(
        trace,
        name=f"{trace.name} (back and forth)",
        t_s=t0 + np.concatenate(times),
        position_m=trace.position_m[idx],
        orientation_xyzw=trace.orientation_xyzw[idx],
        start_ticks=None,
    )
