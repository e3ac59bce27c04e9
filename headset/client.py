"""The fake headset's client: replays a recorded head-motion trace against a vvcast server and measures what it
sees.

It speaks docs/protocol.md (through server.protocol) like any headset: a WebSocket client (aiohttp) for the control
channel and an aiortc peer that receives the video. Poses go out at the trace's recorded timing
(headset.trace_clock); each received frame's tag (server.protocol.frametag) is decoded and reported back as
``shown``; per frame it measures the motion-to-photon latency (M2P) and the registration error between the pose the
frame was rendered for and the trace's true pose at the moment the frame was shown (headset.records).

A trace shorter than the requested duration ends the replay at its last sample (no looping: the jump from the end
back to the start would be a head motion that never happened). Poses are in the HoloLens/Unity convention
(``"unity"`` in ``hello``), quaternions scalar last ``(x, y, z, w)``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import aiohttp
import numpy as np

from headset.display import DisplayClock, display_rate_hz
from headset.link import Link, ReplayError, audio_summary, ws_url  # noqa: F401 (headset/__init__ takes ReplayError here)
from headset.reconnect import reconnect
from headset.records import (
    Arrival,
    FrameRecord,
    ShownFrame,
    TruePoses,
    build_records,
    finite_only,
    too_late_ms,
)
from headset.status import LiveStatus
from headset.summary import link_counts, spread, stream_settled, summarize
from headset.trace_clock import TraceClock, client_clock_ms, pose_schedule
from server import protocol as p
from server.protocol import frametag

if TYPE_CHECKING:
    from headset.score.capture import ScoreCapture
    from headset.score.wiring import ScoreSetup

log = logging.getLogger(__name__)


#: where a HoloLens trace's tracking origin (the head's start pose) is put in the content, Unity frame, m: standing
#: eye height, so that the demo figure (docs/assets.md) is in view as it would be for a person wearing the headset.
STANDING_ORIGIN_M: tuple[float, float, float] = p.DEFAULT_HEAD_POSITION_M


#: a frame that could be shown only this long (ms) after the time it was rendered for (``frame.target_t_ms``: its
#: pose's time + the look-ahead, which follows the measured M2P) is dropped instead: a backlog, not the steady delay
LATE_DROP_MS = 150.0
#: a frame rendered from a pose older than this when it could be shown is dropped too: the look-ahead aims at the
#: shown time, so after an uplink stall (TCP's retransmission backoff after a blackout holds the poses back for up to
#: seconds) a frame can be "on time" for its target and yet predicted from a pose far beyond any predictor's horizon
MAX_POSE_AGE_MS = 500.0
#: each eye's offset from the head with two views (Unity, m: left eye first)
HALF_IPD_M = 0.032


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay and how (units in the names)."""

    url: str
    token: str | None = None
    duration_s: float | None = None
    start_s: float = 0.0
    predictor: str | None = None
    codec: str = "vp8"
    lat_ms: float | None = None
    width: int = 640
    height: int = 480
    warmup_s: float = 1.0
    connect_timeout_s: float = 20.0
    drain_s: float = 0.3
    reconnect: bool = False  # after a lost session, open a new one and go on (headset.reconnect)
    origin_m: tuple[float, float, float] = STANDING_ORIGIN_M  # hello.origin_m (docs/protocol.md)
    relay_only: bool = False  # ICE through welcome's TURN relay only (iceTransportPolicy "relay")
    #: send the poses on the unordered poses' data channel once it is open (docs/protocol.md); False: WebSocket only
    pose_channel: bool = True
    # the stream asked for: None/1 view = one mono frame width x height; 2 views = two eyes of
    # width x height side by side (``--views 2 --eye-size WxH``); fps None: the server's
    views: int = 1
    fps: float | None = None
    scale: float = 1.0  # hello.scale: the resolution scale asked for (with adapt: the ceiling)
    adapt: bool = True
    prefer: str = "framerate"  # hello.prefer: what the server keeps when it cannot keep up
    foveation: bool = False  # hello.foveation: the server's default layout (docs/foveation.md)
    content_viewport: bool = False  # hello.content_viewport: only each eye's content box (vvcast replay asks it)
    depth: bool = False  # hello.depth: each frame's depth grid (--reprojection depth)
    audio: bool = True  # hello.audio: the content's sound, where it has one (--no-audio: none)
    vfov_deg: float = 60.0
    # a frame shown more than this long after its target time is dropped, not shown (a late frame in MR is a
    # wrong image); None: show every frame
    late_drop_ms: float | None = LATE_DROP_MS
    score: ScoreSetup | None = None  # --score: keep what the seen-picture score needs (headset.score.wiring)
    ssl_context: Any = None  # --cacert: an ssl.SSLContext trusting the server's certificate (None: the default)


@dataclass
class ReplayResult:
    """Per-frame records and the summary of one replay."""

    frames: list[FrameRecord]
    summary: dict[str, Any]
    stats: list[dict[str, Any]] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers become ``None``: JSON has no NaN)."""
        return finite_only({"frames": [asdict(r) for r in self.frames], "summary": self.summary, "stats": self.stats})


class ReplaySession:
    """One replay of one trace against one server (build it, then ``await run()`` once).

    ``trace`` is a ``predictor.traces.types.Trace`` (``name``, ``t_s``, ``position_m``, ``orientation_xyzw``);
    ``true_poses(t_s)`` interpolates it (``predictor.traces.sampling.interpolate`` with the trace bound). With
    ``config.reconnect`` a lost session is replaced by a new one (jittered exponential backoff) and the trace goes
    on; the poses measured while no session is up are not sent, as a headset's would not be.
    """

    def __init__(
        self,
        trace: Any,
        config: ReplayConfig,
        true_poses: TruePoses,
        clock_ms: Callable[[], float] = client_clock_ms,
        rng: random.Random | None = None,
    ) -> None:
        if config.codec not in p.CODECS:
            raise ValueError(f"codec {config.codec!r}: choose from {', '.join(p.CODECS)}")
        self._trace = trace
        self._cfg = config
        self._true_poses = true_poses
        self._now = clock_ms
        self._rng = rng or random.Random()
        self._t_s = np.asarray(trace.t_s, dtype=float)
        self._schedule = pose_schedule(self._t_s, config.start_s, config.duration_s)
        self._metas: dict[tuple[int, int], p.FrameMessage] = {}
        self._last_message_ms: dict[int, float] = {}  # per session: when its WebSocket last brought anything
        self._shown: list[ShownFrame] = []
        self._stats: list[dict[str, Any]] = []
        self._offsets: dict[int, float] = {}  # clock offset (client - server, ms) per link, from its stats
        self._server_errors: dict[str, int] = {}
        self._link: Link | None = None
        self._epochs = 0  # links opened, failed attempts included: each link's epoch numbers its frames
        self._sessions: list[str] = []
        self._reconnects: list[dict[str, Any]] = []
        self._stop = asyncio.Event()
        self._aborted: str | None = None
        self._poses_sent = 0
        self._poses_unsent = 0
        self._pose_late_ms: list[float] = []
        self._dropped_late: list[float] = []  # how late (ms after its pose) each frame dropped as late was
        self._clock: TraceClock | None = None
        self._display: DisplayClock | None = None  # the headset's display, from the replay's start (headset/display.py)
        self._decoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-tag")
        self._links: list[Link] = []  # every session's link, in order
        self._capture: ScoreCapture | None = None  # with config.score, from the first welcome on

    # ----- what the links hear -----
    def _on_message(self, epoch: int, msg: p.ServerMessage) -> None:
        self._last_message_ms[epoch] = self._now()
        if isinstance(msg, p.FrameMessage):
            self._metas[(epoch, msg.frame % (1 << frametag.NUMBER_BITS))] = msg
        elif isinstance(msg, p.Stats):
            self._stats.append(msg.to_json())
            if msg.clock_offset_ms is not None:
                self._offsets[epoch] = msg.clock_offset_ms
        elif isinstance(msg, p.ErrorMessage):
            self._server_errors[msg.code] = self._server_errors.get(msg.code, 0) + 1
            log.warning("server error %s: %s", msg.code, msg.reason)

    def _on_shown(self, epoch: int, number: int | None, shown_ms: float) -> Arrival:
        """A frame arrived: shown, or dropped as too late: LATE when ``late_drop_ms`` past its target time, STALE
        when its pose is over MAX_POSE_AGE_MS old or it is unverifiable: no metadata yet while the session's
        WebSocket has been silent for over MAX_POSE_AGE_MS (after an outage the video, on UDP, comes back before
        TCP's backed-off retransmissions: those frames are rendered from poses the server got before the outage)."""
        limit = self._cfg.late_drop_ms
        if number is not None and limit is not None:
            silent_ms = shown_ms - self._last_message_ms.get(epoch, shown_ms)
            meta = self._metas.get((epoch, number))
            late_ms = too_late_ms(meta, shown_ms, silent_ms, limit, MAX_POSE_AGE_MS)
            if late_ms is not None:
                self._dropped_late.append(late_ms)
                stale = meta is None or (meta.pose_t_ms is not None and shown_ms - meta.pose_t_ms > MAX_POSE_AGE_MS)
                return Arrival.STALE if stale else Arrival.LATE
        self._shown.append(ShownFrame(frame=number, shown_ms=shown_ms, index=len(self._shown), session=epoch))
        return Arrival.SHOWN

    # ----- poses -----
    async def _send_poses(self) -> None:
        assert self._clock is not None
        pos = np.asarray(self._trace.position_m, dtype=float)
        quat = np.asarray(self._trace.orientation_xyzw, dtype=float)
        for seq, i in enumerate(self._schedule, start=1):
            if self._stop.is_set():
                return
            t_ms = self._clock.client_ms(float(self._t_s[i]))
            delay_s = (t_ms - self._now()) / 1000.0
            if delay_s > 0:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), delay_s)
                if self._stop.is_set():
                    return
            self._pose_late_ms.append(self._now() - t_ms)  # this client's own scheduling delay
            px, py, pz = (float(v) for v in pos[i])
            qx, qy, qz, qw = (float(v) for v in quat[i])
            link = self._link
            if link is not None and await link.send_pose(p.PoseMessage(seq, t_ms, (px, py, pz), (qx, qy, qz, qw))):
                self._poses_sent += 1
            else:
                self._poses_unsent += 1

    # ----- links -----
    def _hello(self) -> p.Hello:
        cfg = self._cfg
        views = None
        width = cfg.width
        if cfg.score is not None:  # a scored replay says its field of view (the references are drawn with it)
            from headset.score.wiring import mono_views

            views = mono_views(cfg.vfov_deg)
        if cfg.views == 2:
            width = 2 * cfg.width
            views = tuple(p.ViewSpec(None, cfg.vfov_deg, (side * HALF_IPD_M, 0.0, 0.0)) for side in (-1, 1))
        return p.Hello(
            client="replay",
            convention=p.UNITY.name,
            width=width,
            height=cfg.height,
            views=views,
            predictor=cfg.predictor or None,
            codec=cfg.codec,
            origin_m=cfg.origin_m,
            fps=cfg.fps,
            scale=cfg.scale,
            adapt=cfg.adapt,
            prefer=cfg.prefer,
            foveation=p.FoveationSettings() if cfg.foveation else None,
            content_viewport=cfg.content_viewport,
            depth=cfg.depth,
            audio=cfg.audio,
        )

    async def _open_link(self, http: aiohttp.ClientSession) -> Link:
        """A new session; ReplayError when it cannot be had."""
        cfg = self._cfg
        link = Link(self._epochs, self._now, self._on_message, self._on_shown, self._decoder)
        self._epochs += 1
        link.on_picture = lambda *shown: self._capture.on_picture(*shown) if self._capture is not None else None
        link.display = self._display  # a reconnection's frames are seen on the same display
        try:
            welcome = await link.open(
                http,
                ws_url(cfg.url),
                cfg.token,
                self._hello(),
                cfg.connect_timeout_s,
                relay_only=cfg.relay_only,
                pose_channel=cfg.pose_channel,
            )
            if cfg.lat_ms is not None:
                await link.send(p.SetLookahead(cfg.lat_ms))
        except BaseException:
            await link.close()
            raise
        self._sessions.append(welcome.session)
        self._link = link
        self._links.append(link)
        return link

    async def _reconnect(self, http: aiohttp.ClientSession, lost: Link, until_ms: float) -> Link | None:
        """Replace ``lost`` with a new session (headset.reconnect's schedule); None when the replay ends first."""
        event: dict[str, Any] = {"lost_ms": self._now(), "reason": lost.reason, "attempts": 0}
        self._reconnects.append(event)
        self._link = None
        await lost.close()
        return await reconnect(lambda: self._open_link(http), event, self._now, self._stop, until_ms, self._rng)

    def stop(self, reason: str = "interrupted") -> None:
        """End the replay early (Ctrl-C): ``run()`` returns what was measured so far, marked aborted and partial."""
        if self._aborted is None:
            self._aborted = reason
        self._stop.set()

    def live(self) -> LiveStatus:
        """What the live status line shows now (headset.status)."""
        m2p = ((self._stats[-1] if self._stats else {}).get("m2p_ms") or {}).get("p50")
        start_ms = None if self._clock is None else self._clock.client_start_ms
        return LiveStatus(self._now(), start_ms, len(self._shown), m2p, len(self._reconnects), self._link is not None)

    def _display_hz(self, welcome: p.Welcome) -> float:
        """The display's refresh rate: the score capture's (the refreshes it samples), else the rate asked for, else
        the stream's."""
        if self._capture is not None:
            return self._capture.settings.display_hz
        return display_rate_hz(None, self._cfg.fps, (welcome.stream or {}).get("fps_asked"), welcome.fps)

    # ----- the run -----
    async def run(self) -> ReplayResult:
        """Connect, replay, disconnect; the measurements. Raises :class:`ReplayError` when it cannot run."""
        from headset.link import prepare_process

        prepare_process(self._cfg.url)

        cfg = self._cfg
        timeout = aiohttp.ClientTimeout(total=None, connect=cfg.connect_timeout_s)
        pose_task: asyncio.Task[None] | None = None
        connector = None if cfg.ssl_context is None else aiohttp.TCPConnector(ssl=cfg.ssl_context)
        async with aiohttp.ClientSession(timeout=timeout, connector=connector) as http:
            try:
                link = await self._open_link(http)
                assert link.welcome is not None
                welcome = link.welcome
                start_ms = self._now() + 20.0  # the first pose is measured 20 ms from now
                self._clock = TraceClock(trace_start_s=float(self._t_s[self._schedule[0]]), client_start_ms=start_ms)
                end_ms = self._clock.client_ms(float(self._t_s[self._schedule[-1]]))
                if cfg.score is not None:
                    from headset.score.wiring import start_capture

                    self._capture = start_capture(cfg.score, self._hello(), welcome)
                    self._capture.start(start_ms, (start_ms + cfg.warmup_s * 1000.0, end_ms))
                self._display = DisplayClock.at_rate(start_ms, self._display_hz(welcome))
                link.display = self._display
                pose_task = asyncio.ensure_future(self._send_poses())
                until_ms = end_ms + cfg.drain_s * 1000.0
                current: Link | None = link
                while current is not None and self._now() < until_ms:
                    await current.wait_lost(self._stop, max(until_ms - self._now(), 0.0) / 1000.0)
                    if not current.lost.is_set() or self._stop.is_set():
                        break
                    if not cfg.reconnect:
                        self._aborted = current.reason
                        break
                    current = await self._reconnect(http, current, end_ms)
                if self._stop.is_set():  # stop(): what was measured so far, up to now
                    end_ms = max(start_ms, min(end_ms, self._now()))
                self._stop.set()
                predictor = welcome.predictor
                if self._stats and self._stats[-1].get("predictor"):
                    predictor = self._stats[-1]["predictor"]
                result = self._result(welcome, predictor, start_ms, end_ms)
            finally:
                self._stop.set()
                if pose_task is not None:
                    pose_task.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await pose_task
                if self._link is not None:
                    await self._link.close()
                self._decoder.shutdown(wait=True)
        return result

    def _result(self, welcome: p.Welcome, predictor: Any, start_ms: float, end_ms: float) -> ReplayResult:
        assert self._clock is not None
        cfg = self._cfg
        warmup_end_ms = start_ms + cfg.warmup_s * 1000.0
        span = (float(self._t_s[self._schedule[0]]), float(self._t_s[self._schedule[-1]]))
        records = build_records(
            self._shown, self._metas, self._clock, self._true_poses, span, warmup_end_ms, clock_offset_ms=self._offsets
        )
        extra = {
            "predictor": predictor,
            "trace": getattr(self._trace, "name", None),
            "url": cfg.url,
            "session": welcome.session,
            "sessions": list(self._sessions),
            "reconnects": list(self._reconnects),
            "codec": welcome.codec,
            "width": welcome.width,
            "height": welcome.height,
            "server_fps": welcome.fps,
            "lat_ms": cfg.lat_ms,
            "start_s": cfg.start_s,
            "clock": asdict(self._clock),  # trace time (s) <-> client time (ms), TraceClock
            "duration_s": (end_ms - start_ms) / 1000.0,
            "warmup_s": cfg.warmup_s,
            "poses_sent": self._poses_sent,
            "poses_unsent": self._poses_unsent,  # measured while no session was up
            **link_counts(self._links),  # poses_via (data channel / WebSocket), video_recovery
            "pose_send_late_ms": spread(self._pose_late_ms),  # how late this client sent poses after their time
            "server_errors": dict(self._server_errors),
            "aborted": self._aborted,
            "partial": self._aborted is not None,  # ended early (stop(), a lost session): the results so far
            "last_stats": self._stats[-1] if self._stats else None,
            "stream": stream_settled(welcome, self._stats),
            "frames_dropped_late": len(self._dropped_late),  # arrived too late to show (late_drop_ms)
            "late_drop_ms": cfg.late_drop_ms,
            "audio": audio_summary(welcome, self._links, self._shown, self._metas, warmup_end_ms),  # the sound's sync
        }
        if self._capture is not None:  # the pictures were written during the run; the frames file now
            extra["score_data"] = str(self._capture.finish(end_ms, self._metas, self._clock, self._true_poses, span))
        summary = summarize(
            records, self._shown, (warmup_end_ms, end_ms), frames_rendered=len(self._metas), extra=extra
        )
        return ReplayResult(frames=records, summary=summary, stats=self._stats)
