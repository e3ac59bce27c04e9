"""The per-session quality controller: what resolution scale, frame rate and bitrate the stream runs at.

Pure (no clocks, no I/O, like the session's planner): the session feeds it each frame's render and encode times
(:meth:`QualityController.frame_rendered`, :meth:`QualityController.frame_sent`) and, about once a second, what the
network said (:class:`NetworkReport`: the receiver's REMB estimate, RTCP loss fraction, round trip), and calls
:meth:`QualityController.decide`, which answers the :class:`QualityState` to run at and, when it changed something,
why.

Compute (the asked frame rate is kept first, as a headset's compositor needs it; the resolution gives way):

- **over budget**: frames sent per second under 93 % of the rate asked for, or the slower of render and encode
  (p50, each runs in its own thread, so the stream goes at the slower one's pace) over 85 % of the frame period,
  for :data:`DOWN_AFTER` intervals in a row after :data:`WARMUP` (the shortfall counts when that load is over 50 %;
  a **severe** one, under :data:`SEVERE_FPS` of the rate with frames taking over :data:`SEVERE_LOAD` periods, for
  :data:`SEVERE_AFTER` intervals after the first, and the next step after one settling interval: a Quest-3-class
  request on the 2-core box took 11 s at 7-35 fps to come down to a size it could hold):
  the scale steps down by the measured overload (area ~ cost; from the scale of the pixels rendered, which for
  content boxes smaller than their budget is their frame's: :meth:`QualityController.frame_used`), by a factor of
  0.35 at most and 0.9 at least; at the smallest scale the frame rate steps down instead;
- **under budget** for :data:`UP_AFTER` intervals in a row (slower of render and encode under 55 % of the period
  and the rate kept): the frame rate steps back up first, then the scale (by 10 %), never above what was asked,
  and only to where the recent **peak** frame time would still fit (under 85 % of the period). A frame's cost
  follows the content: along a HoloLens trace the demo's render time at one size varied 3x (3.5 to 11 ms), as the
  figure filled more or less of the view, so a size chosen in a quiet stretch falls behind in the next busy one
  and the controller went down and up with the content, losing frames each time. The peak is the highest frame
  time per rendered pixel of the last :data:`PEAK_WINDOW` intervals, scaled to the size and rate an up-step would
  go to (cost taken as proportional to pixels: conservative, as part of it is not); WebRTC's CPU adaptation holds
  back its ramp-ups after an overuse in the same spirit. A minute without busy content and it climbs again;
- after a change it waits :data:`SETTLE` intervals before the next (the samples are of the new size by then).

``prefer`` (``hello.prefer``) says which gives way first. ``framerate`` (the default, above): the resolution, the
frame rate only at the smallest scale. ``resolution``: the frame rate first, down to the lowest of
:func:`fps_levels` with ``lowest`` :data:`RESOLUTION_LOWEST` (just over half the rate asked for: half is the floor a
headset's own reprojection needs, as it re-shows each frame at the display's rate, and the margin keeps the frames
a busy box drops from taking the shown rate under it), and the scale only for the overload the frame rate cannot
cover (one change that does both); under budget the scale steps up first, the frame rate once the scale is at its
ceiling. The seen-picture score finds the picture's error set mostly by the resolution down to that floor
(docs/measurements.md, the grid of fixed settings), so a headset that reprojects is better served this way.

Bitrate (when ``adapt``): loss-based like WebRTC's GCC: RTCP loss (smoothed over intervals) over 10 % cuts the
target by half the loss
fraction and (when the encoder was sending about its target) to 95 % of what got through (sent x (1 - loss): the
link's capacity as last seen; a cut for a queue or by the receiver's estimate, below, sets it too: what was sent,
or what the receiver says arrives), loss under 2 % ramps
it up 8 % an interval (kept under aiortc's 10 % encoder-restart threshold) but no further than 95 % of that capacity,
which itself grows 1 % an interval while about that much is sent without loss (the link may have got better; an
encoder sending less proves nothing), nor past 1.5 times what was sent (libwebrtc's
AIMD rule: an x264 that undershoots its target let the target climb past a 3 Mbit/s cap, untested, and meet it
all at once 17 s in), and only while the encoder sends at least half
its target (application-limited, as GCC has it: a still scene sends a few kbit/s whatever the target, so a ramp
then would go untested past a bottleneck and meet it all at once when the content moves: the 3 Mbit/s cap's
target climbed to 3.4 Mbit/s while 25 kbit/s were sent); an RTCP round trip that rises more than 60 ms
over the lowest of the last 10 intervals means a queue is building (a bandwidth cap): 15 % down. The target never
exceeds the receiver's REMB estimate (when it says less arrives than is sent, with loss or a queue), the range,
or a ceiling of 0.2 bit per rendered pixel at the rate (but at least the start bitrate). Without ``adapt`` nothing
moves: the asked size, rate and start bitrate.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

from server.protocol import frametag

#: the smallest scale the controller goes to before it lowers the frame rate (a Quest 3's eye: 258x276): with the
#: decoded-frame cache and x264's faster preset smaller frames are cheaper on llvmpipe, and a Quest-3-class request
#: holds 72 fps there where a floor of 0.25 did not (docs/measurements.md, "a smaller floor")
MIN_SCALE = 0.125
SCALE_STEP_UP = 1.1
MAX_STEP_DOWN = 0.35  # the largest step down, as a factor of the scale (a 12x overload: about 1/8 of the pixels)
OVER_FPS_FRACTION = 0.93
OVER_LOAD = 0.85
UNDER_LOAD = 0.55
UP_AFTER = 3
DOWN_AFTER = 3
SETTLE = 2
WARMUP = 3
SEVERE_FPS = 0.6
SEVERE_LOAD = 1.5
SEVERE_AFTER = 2
SEVERE_WARMUP = 1
SEVERE_SETTLE = 1
#: "behind" counts only when this session's own work is a real part of the frame period (else the shortfall is
#: not its frames' cost: a stalled network, a starved process)
BEHIND_MIN_LOAD = 0.5
MIN_SAMPLES = 5
#: intervals over which the peak frame time is remembered
PEAK_WINDOW = 60
FPS_FLOOR = 20.0
LOSS_HIGH = 0.10
LOSS_LOW = 0.02
RAMP = 1.08
#: sending under this share of the target is application-limited (still content): the target does not ramp
APP_LIMITED = 0.5
CAPACITY_GROWTH = 1.01
#: a ramp goes at most this many times what was sent over the interval (+ 10 kbit/s): libwebrtc's AimdRateControl
RAMP_OVER_SENT = 1.5
RTT_QUEUE_MS = 60.0
RTT_BACKOFF = 0.85
RTT_WINDOW = 10
BITS_PER_PIXEL_CEILING = 0.2
PREFER_FRAMERATE = "framerate"
PREFER_RESOLUTION = "resolution"
PREFERENCES = (PREFER_FRAMERATE, PREFER_RESOLUTION)
#: with ``prefer`` resolution, the lowest frame rate as a share of the one asked for (see the module docstring)
RESOLUTION_LOWEST = 0.55
#: the bitrate range when neither the hello nor the server's configuration gives one (kbit/s)
DEFAULT_MIN_KBPS = 300
DEFAULT_MAX_KBPS = 50_000


@dataclass(frozen=True)
class NetworkReport:
    """What the network said over the last interval; None: not known."""

    remb_kbps: float | None = None
    sent_kbps: float | None = None  # what the sender actually sent over the interval
    loss_fraction: float | None = None  # RTCP receiver report's fraction lost, 0..1
    rtt_ms: float | None = None


@dataclass(frozen=True)
class QualityState:
    """The stream's settings now; ``reason``: why they last changed."""

    scale: float
    width: int
    height: int
    fps: float
    bitrate_kbps: int
    reason: str = "start"
    changes: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "scale": round(self.scale, 4),
            "width": self.width,
            "height": self.height,
            "fps": self.fps,
            "bitrate_kbps": self.bitrate_kbps,
            "reason": self.reason,
            "changes": self.changes,
        }


def frame_size(full_width: int, full_height: int, scale: float, views: int) -> tuple[int, int]:
    """The frame at ``scale`` of ``full_width x full_height``: each eye's width and the height rounded down to a
    multiple of 8 (encoders' blocks), at least 64 high and wide enough for the frame tag (docs/frametag.md); at
    scale 1 exactly the size asked for."""
    if scale >= 1.0:
        return full_width, full_height
    h = max(64, int(full_height * scale) // 8 * 8)
    min_w = frametag.N_BLOCKS * frametag.block_side_px(h)
    eye_min = (-(-min_w // views) + 7) // 8 * 8
    eye_w = max(eye_min, int(full_width / views * scale) // 8 * 8)
    return eye_w * views, h


def fps_levels(asked_fps: float, lowest: float = 0.5) -> list[float]:
    """The frame rates the controller steps through: the one asked for, 3/4 of it and ``lowest`` of it, those not
    under :data:`FPS_FLOOR`."""
    levels = [asked_fps]
    for f in (asked_fps * 0.75, asked_fps * lowest):
        if f >= FPS_FLOOR - 1e-9:
            levels.append(round(f, 2))
    return levels


@dataclass
class QualityController:
    """See the module docstring. ``full_width x full_height`` is the frame at full resolution (both eyes side by
    side with ``views`` 2); ``scale`` the scale asked for (the ceiling); ``bitrate_range_kbps`` (min, max);
    ``start_kbps`` where the bitrate starts."""

    full_width: int
    full_height: int
    views: int
    asked_fps: float
    bitrate_range_kbps: tuple[int, int]
    start_kbps: int
    scale: float = 1.0
    adapt: bool = True
    #: which gives way first when over budget: "framerate" (the resolution gives way) or "resolution" (the frame
    #: rate, down to the lowest level); see the module docstring
    prefer: str = PREFER_FRAMERATE
    #: the largest frame the server renders (scales down from the start to fit)
    max_size: tuple[int, int] | None = None
    state: QualityState = field(init=False)
    _render_ms: list[float] = field(default_factory=list, init=False)
    _encode_ms: list[float] = field(default_factory=list, init=False)
    _sent: int = field(default=0, init=False)
    _under: int = field(default=0, init=False)
    _over: int = field(default=0, init=False)
    _intervals: int = field(default=0, init=False)
    _settle: int = field(default=0, init=False)
    _fps_level: int = field(default=0, init=False)
    _min_rtt_ms: float | None = field(default=None, init=False)
    _capacity_kbps: float | None = field(default=None, init=False)
    _rtts: list[float] = field(default_factory=list, init=False)
    _loss: float | None = field(default=None, init=False)  # what got through at the last loss
    _used_scale: float | None = field(default=None, init=False)  # the scale of the pixels rendered (frame_used)
    # frame time per rendered pixel, per interval, the last PEAK_WINDOW of them
    _ms_per_px: deque[float] = field(default_factory=lambda: deque(maxlen=PEAK_WINDOW), init=False)
    last_measured: dict[str, Any] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        lo, hi = self.bitrate_range_kbps
        if not 0 < lo <= hi:
            raise ValueError(f"bitrate range {lo}..{hi} kbit/s")
        if self.prefer not in PREFERENCES:
            raise ValueError(f"prefer {self.prefer!r}: choose from {', '.join(PREFERENCES)}")
        self.max_scale = self.scale
        if self.max_size is not None:  # scale down until the frame fits
            mw, mh = self.max_size
            self.max_scale = min(self.max_scale, mw / self.full_width, mh / self.full_height)
        self.levels = fps_levels(self.asked_fps, RESOLUTION_LOWEST if self.prefer == PREFER_RESOLUTION else 0.5)
        start = int(min(max(self.start_kbps, lo), hi))
        scale = self.max_scale
        w, h = frame_size(self.full_width, self.full_height, scale, self.views)
        reason = "start" if scale == self.scale else f"start: scaled to fit {self.max_size[0]}x{self.max_size[1]}"  # type: ignore[index]
        self.state = QualityState(scale, w, h, self.asked_fps, start, reason)

    # ---- what the session feeds it ----------------------------------------------------------------------

    def frame_rendered(self, render_ms: float) -> None:
        self._render_ms.append(render_ms)

    def frame_sent(self, encode_ms: float | None) -> None:
        self._sent += 1
        if encode_ms is not None:
            self._encode_ms.append(encode_ms)

    def frame_used(self, width: int, height: int) -> None:
        """The frame the stream rendered this interval (pixels), when it is not the scale's own: content boxes,
        whose frame has at most their own eye-pixel size, use less than the scale's pixel budget while they are
        small. A step down then starts from the scale those pixels are (``_used``), since the cost follows the
        pixels rendered: a step from the unused budget lowered the budget and hardly the frame, so the controller
        took several steps, seconds apart, to reach a frame the box holds (docs/measurements.md)."""
        self._used_scale = math.sqrt(width * height / (self.full_width * self.full_height))

    # ---- the decision -----------------------------------------------------------------------------------

    def decide(self, interval_s: float, network: NetworkReport | None = None) -> QualityState:
        """The settings for the next interval, from the samples of the one just ended (``interval_s`` long)."""
        render, encode, sent = self._render_ms, self._encode_ms, self._sent
        self._render_ms, self._encode_ms, self._sent = [], [], 0
        if not self.adapt:
            return self.state
        network = network or NetworkReport()
        s = self.state
        fps_sent = sent / interval_s if interval_s > 0 else 0.0
        period_ms = 1000.0 / s.fps
        busy = max(_median(render), _median(encode))
        load = busy / period_ms
        if self._settle == 0:  # right after a change the samples still mix the old size's frames in
            self._note_peak(s, busy)
        self.last_measured = {
            "fps_sent": round(fps_sent, 2),
            "render_ms": round(_median(render), 2),
            "encode_ms": round(_median(encode), 2),
            "load": round(load, 3),
            # the last minute's peak frame time at this size and rate: an up-step waits until it would fit
            "peak_load": round(self.peak_load(s.scale, s.fps), 3),
            "remb_kbps": None if network.remb_kbps is None else round(network.remb_kbps),
            "loss": network.loss_fraction,
            "rtt_ms": network.rtt_ms,
        }
        new = self._compute(s, fps_sent, load, len(render) + len(encode))
        new = self._bitrate(new, network)
        if (new.scale, new.fps) != (s.scale, s.fps):  # ``changes`` counts size and rate changes, not bitrate
            new = replace(new, changes=s.changes + 1)
        self.state = new
        return new

    def _used(self, s: QualityState) -> float:
        """The scale a step down starts from: the state's, or the frame's own when it renders fewer pixels."""
        return s.scale if self._used_scale is None else min(s.scale, self._used_scale)

    def _note_peak(self, s: QualityState, busy_ms: float) -> None:
        self._ms_per_px.append(busy_ms / (s.width * s.height))

    def peak_load(self, scale: float, fps: float) -> float:
        """The peak frame time of the last :data:`PEAK_WINDOW` intervals, at ``scale`` and ``fps``, as a share of
        the frame period."""
        w, h = frame_size(self.full_width, self.full_height, scale, self.views)
        return max(self._ms_per_px, default=0.0) * w * h * fps / 1000.0

    def _compute(self, s: QualityState, fps_sent: float, load: float, samples: int) -> QualityState:
        self._intervals += 1
        # too few samples to judge only while the frames come fast enough (a box at 2 fps gives 2 samples a second)
        few = samples < MIN_SAMPLES and fps_sent >= 0.5 * s.fps
        severe = fps_sent < SEVERE_FPS * s.fps and load > SEVERE_LOAD
        behind = fps_sent < OVER_FPS_FRACTION * s.fps and (load > BEHIND_MIN_LOAD or fps_sent < 1.0)
        if self._settle > 0 or self._intervals <= (SEVERE_WARMUP if severe else WARMUP) or few:
            self._settle = max(0, self._settle - 1)
            if not (behind or load > OVER_LOAD):  # over-budget intervals count only in a row
                self._over = 0
            return s
        if behind or load > OVER_LOAD:
            self._under = 0
            self._over += 1
            if self._over < (SEVERE_AFTER if severe else DOWN_AFTER):
                return s
            self._over = 0
            overload = max(load / (OVER_LOAD * 0.9), s.fps / max(fps_sent, 1.0) if behind else 0.0)
            why = f"{fps_sent:.1f} of {s.fps:g} fps" if behind else f"frame time {load * 100:.0f}% of the period"
            if self.prefer == PREFER_RESOLUTION and self._fps_level + 1 < len(self.levels):
                return self._rate_first_down(s, overload, why, severe)
            if s.scale > MIN_SCALE + 1e-6:
                factor = min(0.9, max(MAX_STEP_DOWN, math.sqrt(1.0 / overload)))
                scale = max(MIN_SCALE, self._used(s) * factor)
                why = f"down: {why}: scale {s.scale:.2f} -> {scale:.2f}"
                return self._changed(s, scale, s.fps, why, settle=SEVERE_SETTLE if severe else SETTLE)
            if self._fps_level + 1 < len(self.levels):
                self._fps_level += 1
                fps = self.levels[self._fps_level]
                return self._changed(s, s.scale, fps, f"down: {why} at the smallest scale: {s.fps:g} -> {fps:g} fps")
            return replace(s, reason=f"behind: {why}, at the smallest scale and frame rate")
        self._over = 0
        if load < UNDER_LOAD and not behind:
            self._under += 1
            if self._under >= UP_AFTER:
                self._under = 0
                return self._step_up(s, load)
        else:
            self._under = 0
        return s

    def _step_up(self, s: QualityState, load: float) -> QualityState:
        """Under budget: one step back up, the frame rate or the scale, whichever ``prefer`` keeps first and can
        still go up; only where the recent peak would fit at the new setting (else nothing this time)."""
        for what in ("scale", "fps") if self.prefer == PREFER_RESOLUTION else ("fps", "scale"):
            if what == "fps" and self._fps_level > 0:
                fps = self.levels[self._fps_level - 1]
                if self.peak_load(s.scale, fps) > OVER_LOAD:
                    return s
                self._fps_level -= 1
                return self._changed(s, s.scale, fps, f"up: load {load * 100:.0f}%: {s.fps:g} -> {fps:g} fps")
            if what == "scale" and s.scale < self.max_scale - 1e-6:
                scale = min(self.max_scale, s.scale * SCALE_STEP_UP)
                if self.peak_load(scale, s.fps) > OVER_LOAD:
                    return s
                return self._changed(s, scale, s.fps, f"up: load {load * 100:.0f}%: scale {s.scale:.2f} -> {scale:.2f}")
        return s

    def _rate_first_down(self, s: QualityState, overload: float, why: str, severe: bool) -> QualityState:
        """``prefer`` resolution, over budget: the frame rate down to the level that covers ``overload`` (cost taken
        as proportional to the rate), at most to the lowest; the scale only for what remains."""
        level = self._fps_level + 1
        while level + 1 < len(self.levels) and s.fps / self.levels[level] < overload:
            level += 1
        self._fps_level = level
        fps = self.levels[level]
        remaining = overload * fps / s.fps
        scale = s.scale
        if remaining > 1.0 / 0.9 and s.scale > MIN_SCALE + 1e-6:
            scale = max(MIN_SCALE, self._used(s) * min(0.9, max(MAX_STEP_DOWN, math.sqrt(1.0 / remaining))))
        size = f", scale {s.scale:.2f} -> {scale:.2f}" if scale != s.scale else ""
        why = f"down: {why}: {s.fps:g} -> {fps:g} fps{size}"
        return self._changed(s, scale, fps, why, settle=SEVERE_SETTLE if severe else SETTLE)

    def _changed(self, s: QualityState, scale: float, fps: float, reason: str, settle: int = SETTLE) -> QualityState:
        self._settle = settle
        w, h = frame_size(self.full_width, self.full_height, scale, self.views)
        return replace(s, scale=scale, width=w, height=h, fps=fps, reason=reason)

    def _bitrate(self, s: QualityState, net: NetworkReport) -> QualityState:
        lo, hi = self.bitrate_range_kbps
        ceiling = max(min(hi, self.start_kbps), BITS_PER_PIXEL_CEILING * s.width * s.height * s.fps / 1000.0)
        ceiling = min(ceiling, hi)
        target = float(s.bitrate_kbps)
        why = None
        if net.rtt_ms is not None:  # the lowest of the last RTT_WINDOW intervals: a queue is a rise over it
            self._rtts.append(net.rtt_ms)
            del self._rtts[:-RTT_WINDOW]
            self._min_rtt_ms = min(self._rtts)
        loss = net.loss_fraction
        if loss is not None:  # smoothed: one receiver report of a few hundred packets is noisy at 2 % random loss
            self._loss = loss if self._loss is None else 0.5 * self._loss + 0.5 * loss
            loss = self._loss
        if loss is not None and loss > LOSS_HIGH:
            target *= 1.0 - 0.5 * loss
            # what got through is the link's capacity only when the encoder was sending about its target
            if net.sent_kbps is not None and net.sent_kbps >= 0.8 * s.bitrate_kbps:
                self._capacity_kbps = net.sent_kbps * (1.0 - loss)
                target = min(target, 0.95 * self._capacity_kbps)
            why = f"loss {loss * 100:.0f}%"
        elif net.rtt_ms is not None and self._min_rtt_ms is not None and net.rtt_ms > self._min_rtt_ms + RTT_QUEUE_MS:
            target *= RTT_BACKOFF
            if net.sent_kbps is not None and net.sent_kbps >= 0.8 * s.bitrate_kbps:
                self._capacity_kbps = net.sent_kbps  # a queue builds: more was sent than the link carries
            why = f"round trip {net.rtt_ms:.0f} ms (lowest {self._min_rtt_ms:.0f}): a queue"
        elif (loss is None or loss < LOSS_LOW) and not (
            net.sent_kbps is not None and net.sent_kbps < APP_LIMITED * s.bitrate_kbps
        ):  # a ramp only while the encoder uses its target: still content proves nothing about the link
            target *= RAMP
            if self._capacity_kbps is not None:  # near the last capacity seen, slowly (it may have grown) ...
                if net.sent_kbps is None or net.sent_kbps >= 0.9 * self._capacity_kbps:  # ... when sent near it
                    self._capacity_kbps *= CAPACITY_GROWTH
                target = min(target, max(0.95 * self._capacity_kbps, float(s.bitrate_kbps)))
            if net.sent_kbps is not None:  # never far past what was sent (untested), as libwebrtc's AIMD
                target = min(target, max(RAMP_OVER_SENT * net.sent_kbps + 10.0, float(s.bitrate_kbps)))
        # the receiver's estimate binds only when it says less arrives than is sent (an encoder that undershoots
        # its target on still content would otherwise drag the target down to what it happens to send)
        remb, sent = net.remb_kbps, net.sent_kbps
        congested = (loss is not None and loss >= LOSS_LOW) or why is not None
        if remb is not None and sent is not None and remb < 0.9 * sent and target > remb and congested:
            target = remb
            self._capacity_kbps = remb  # what arrives, as the receiver measured it while the link was congested
            why = why or f"receiver estimate {remb:.0f} kbit/s under the {sent:.0f} sent"
        new = int(round(min(max(target, lo), ceiling)))
        if new < s.bitrate_kbps and why is not None:
            return replace(s, bitrate_kbps=new, reason=f"bitrate {s.bitrate_kbps} -> {new} kbit/s: {why}")
        if new != s.bitrate_kbps:
            return replace(s, bitrate_kbps=new)
        return s

    def to_json(self) -> dict[str, Any]:
        """``stats.quality``: the state, what was asked, what it measured last."""
        out = self.state.to_json()
        out.update(
            adapt=self.adapt,
            prefer=self.prefer,
            asked={
                "width": self.full_width,
                "height": self.full_height,
                "scale": self.scale,
                "fps": self.asked_fps,
                "bitrate_kbps": list(self.bitrate_range_kbps),
            },
            measured=self.last_measured,
        )
        return out


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else 0.0
