"""The fake headset: replays a recorded head-motion trace against a vvcast server and measures what it sees.

It speaks docs/protocol.md like any headset: a WebSocket client (aiohttp) for the control channel and an
aiortc peer that receives the video. Poses go out at the trace's recorded timing; each received frame's tag
(server.protocol.frametag) is decoded and reported back as ``shown``; per frame it measures the motion-to-photon
latency (M2P) and the registration error (server.headset.registration) between the pose the frame was rendered for
and the trace's true pose at the moment the frame was shown.

Clocks: the client clock is ``time.monotonic()`` in milliseconds. :class:`TraceClock` aligns the trace to
it, so a pose recorded at trace time ``t_s`` is sent at, and stamped with, client time
``client_start_ms + (t_s - trace_start_s) * 1000``, and a frame shown at client time ``c`` is compared with
the trace interpolated at the inverse mapping.

A trace shorter than the requested duration ends the replay at its last sample (no looping: the jump from the
end back to the start would be a head motion that never happened). Poses are in the HoloLens/Unity convention
(``"unity"`` in ``hello``), quaternions scalar last ``(x, y, z, w)``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import aiohttp
import numpy as np

from server.headset.registration import ErrorSummary, registration_error
from server.protocol import frametag

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
CODECS = ("vp8", "h264")


class ReplayError(Exception):
    """A replay that could not run (server unreachable, refused, no video); ``str()`` is the reason."""

    def __init__(self, message: str, exit_code: int = 3) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def client_clock_ms() -> float:
    """The replay client's clock: ``time.monotonic()`` in milliseconds."""
    return time.monotonic() * 1000.0


@dataclass(frozen=True)
class TraceClock:
    """Maps trace time (s, the trace's own clock) to client time (ms) and back.

    Attributes:
        trace_start_s: the trace time that maps to ``client_start_ms``.
        client_start_ms: client clock (ms) at which the replay's first pose is measured.
    """

    trace_start_s: float
    client_start_ms: float

    def client_ms(self, trace_t_s: float) -> float:
        """Client time (ms) of trace time ``trace_t_s`` (s)."""
        return self.client_start_ms + (trace_t_s - self.trace_start_s) * 1000.0

    def trace_s(self, client_t_ms: float) -> float:
        """Trace time (s) of client time ``client_t_ms`` (ms)."""
        return self.trace_start_s + (client_t_ms - self.client_start_ms) / 1000.0


def pose_schedule(t_s: np.ndarray, start_s: float = 0.0, duration_s: float | None = None) -> np.ndarray:
    """Indices of the trace samples to replay: from ``start_s`` s after the first sample, for ``duration_s``.

    Samples whose time does not increase over the previous kept one are left out (equal timestamps carry no
    new information). Raises ``ValueError`` when nothing is left or the arguments are out of range.
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError("the trace has no samples")
    if not math.isfinite(start_s) or start_s < 0:
        raise ValueError(f"start {start_s} s must be a finite number >= 0")
    if duration_s is not None and (not math.isfinite(duration_s) or duration_s <= 0):
        raise ValueError(f"duration {duration_s} s must be a finite number > 0")
    t0 = t[0] + start_s
    t1 = math.inf if duration_s is None else t0 + duration_s
    keep: list[int] = []
    last = -math.inf
    for i in np.flatnonzero((t >= t0) & (t <= t1)):
        if t[i] > last:
            keep.append(int(i))
            last = t[i]
    if not keep:
        span = t[-1] - t[0]
        raise ValueError(f"no trace samples from {start_s} s on (the trace spans {span:.3f} s)")
    return np.asarray(keep, dtype=int)


#: where a HoloLens trace's tracking origin (the head's start pose) is put in the content, Unity frame, m: standing
#: eye height, so that the demo figure (docs/assets.md) is in view as it would be for a person wearing the headset.
STANDING_ORIGIN_M: tuple[float, float, float] = (0.0, 1.6, 0.0)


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
    origin_m: tuple[float, float, float] = STANDING_ORIGIN_M  # hello.origin_m (docs/protocol.md)


@dataclass
class ShownFrame:
    """One received video frame, as the replay saw it (client clock, ms)."""

    frame: int | None  # the tag's number, None when the tag did not decode
    shown_ms: float
    index: int  # order of arrival, from 0


@dataclass(frozen=True)
class FrameRecord:
    """Everything measured about one shown frame (times on the client clock in ms; poses Unity, xyzw)."""

    frame: int
    shown_ms: float
    warmup: bool
    pose_seq: int | None = None
    pose_t_ms: float | None = None
    lookahead_ms: float | None = None
    target_t_ms: float | None = None
    m2p_ms: float | None = None
    encoder_in_ms: float | None = None  # when the server handed the frame to its encoder (client clock)
    rendered_position_m: list[float] | None = None
    rendered_orientation_xyzw: list[float] | None = None
    true_position_m: list[float] | None = None
    true_orientation_xyzw: list[float] | None = None
    angle_error_deg: float | None = None
    position_error_m: float | None = None
    # the predictor's own error: rendered pose against the true pose at target_t_ms (the time it aimed for)
    prediction_angle_error_deg: float | None = None
    prediction_position_error_m: float | None = None


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else None


def _finite_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _meta_pose(meta: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    pos, quat = meta.get("position"), meta.get("orientation")
    if not (isinstance(pos, list) and len(pos) == 3 and all(_finite_number(v) for v in pos)):
        return None
    if not (isinstance(quat, list) and len(quat) == 4 and all(_finite_number(v) for v in quat)):
        return None
    quat_arr = np.asarray(quat, dtype=float)
    if np.linalg.norm(quat_arr) < 1e-9:
        return None
    return np.asarray(pos, dtype=float), quat_arr


#: ``true_poses(t_s (M,)) -> (position_m (M, 3), orientation_xyzw (M, 4))``: the trace interpolated at trace
#: times (s), as ``predictor.trace.interpolate`` with the trace bound.
TruePoses = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def build_records(
    shown: list[ShownFrame],
    metas: dict[int, dict[str, Any]],
    clock: TraceClock,
    true_poses: TruePoses,
    trace_span_s: tuple[float, float],
    warmup_end_ms: float,
    clock_offset_ms: float | None = None,
) -> list[FrameRecord]:
    """Join shown frames with the server's ``frame`` metadata and the trace's true pose.

    ``true_poses`` is asked once, only for trace times inside ``trace_span_s``: at the shown time (the
    registration error) and at the metadata's target time (the prediction error). Frames without a decodable
    tag, and repeats of a tag already seen, are left out. ``clock_offset_ms`` (client minus server clock, as
    the server's ``stats`` report it) maps the metadata's ``server_ms`` to ``encoder_in_ms``.
    """
    rows: list[dict[str, Any]] = []
    wanted: list[tuple[int, float, np.ndarray, np.ndarray]] = []  # (row, trace time, rendered pos, quat)
    aimed: list[tuple[int, float, np.ndarray, np.ndarray]] = []  # the same at the target time
    seen: set[int] = set()
    t_lo, t_hi = trace_span_s
    for s in shown:
        if s.frame is None or s.frame in seen:
            continue
        seen.add(s.frame)
        meta = metas.get(s.frame)
        rec: dict[str, Any] = {"frame": s.frame, "shown_ms": s.shown_ms, "warmup": s.shown_ms < warmup_end_ms}
        if meta is not None:
            for key in ("pose_seq", "pose_t_ms", "lookahead_ms", "target_t_ms"):
                if _finite_number(meta.get(key)):
                    rec[key] = int(meta[key]) if key == "pose_seq" else float(meta[key])
            if "pose_t_ms" in rec:
                rec["m2p_ms"] = s.shown_ms - rec["pose_t_ms"]
            if clock_offset_ms is not None and _finite_number(meta.get("server_ms")):
                rec["encoder_in_ms"] = float(meta["server_ms"]) + clock_offset_ms
            rendered = _meta_pose(meta)
            trace_t = clock.trace_s(s.shown_ms)
            if rendered is not None and t_lo <= trace_t <= t_hi:
                wanted.append((len(rows), trace_t, rendered[0], rendered[1]))
            target_t = clock.trace_s(rec["target_t_ms"]) if "target_t_ms" in rec else math.nan
            if rendered is not None and t_lo <= target_t <= t_hi:
                aimed.append((len(rows), target_t, rendered[0], rendered[1]))
        rows.append(rec)
    true_all = true_poses(np.array([w[1] for w in wanted + aimed])) if wanted or aimed else None
    if aimed:
        assert true_all is not None
        for (row, _, r_pos, r_quat), t_pos, t_quat in zip(
            aimed, true_all[0][len(wanted) :], true_all[1][len(wanted) :], strict=True
        ):
            err = registration_error(r_pos, r_quat, t_pos, t_quat)
            rows[row].update(prediction_angle_error_deg=err.angle_deg, prediction_position_error_m=err.position_m)
    if wanted:
        assert true_all is not None
        true_pos, true_quat = true_all[0][: len(wanted)], true_all[1][: len(wanted)]
        for (row, _, r_pos, r_quat), t_pos, t_quat in zip(wanted, true_pos, true_quat, strict=True):
            err = registration_error(r_pos, r_quat, t_pos, t_quat)
            rows[row].update(
                rendered_position_m=r_pos.tolist(),
                rendered_orientation_xyzw=r_quat.tolist(),
                true_position_m=np.asarray(t_pos, dtype=float).tolist(),
                true_orientation_xyzw=np.asarray(t_quat, dtype=float).tolist(),
                angle_error_deg=err.angle_deg,
                position_error_m=err.position_m,
            )
    return [FrameRecord(**rec) for rec in rows]


def summarize(
    records: list[FrameRecord],
    shown: list[ShownFrame],
    window_ms: tuple[float, float],
    *,
    frames_rendered: int,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The run's summary (docs/replay.md): frames and fps in the measurement window, M2P, registration error.

    ``window_ms`` is the measurement window on the client clock (after warm-up, up to the last pose); frames
    shown outside it are in ``records`` but not in these numbers. ``frames``/``fps`` count every frame
    received in the window, tag or not (a headset displays them all); M2P and registration error are over the
    ``frames_measured`` ones, whose tag decoded.
    """
    lo, hi = window_ms
    measured = [r for r in records if not r.warmup and lo <= r.shown_ms <= hi]
    in_window = [s for s in shown if lo <= s.shown_ms <= hi]
    numbers = [s.frame for s in shown if s.frame is not None]
    span_s = max(hi - lo, 0.0) / 1000.0
    m2p = [r.m2p_ms for r in measured if r.m2p_ms is not None]
    angles = [r.angle_error_deg for r in measured if r.angle_error_deg is not None]
    dists = [r.position_error_m for r in measured if r.position_error_m is not None]
    pred_angles = [r.prediction_angle_error_deg for r in measured if r.prediction_angle_error_deg is not None]
    pred_dists = [r.prediction_position_error_m for r in measured if r.prediction_position_error_m is not None]
    split = [r for r in measured if r.m2p_ms is not None and r.encoder_in_ms is not None]
    to_encoder = [r.encoder_in_ms - r.pose_t_ms for r in split]  # type: ignore[operator]
    to_shown = [r.shown_ms - r.encoder_in_ms for r in split]  # type: ignore[operator]
    summary: dict[str, Any] = {
        "frames": len(in_window),
        "fps": len(in_window) / span_s if span_s > 0 else None,
        "window_s": span_s,
        "window_ms": [lo, hi],
        "m2p_ms": {
            "p50": _percentile(m2p, 50),
            "p95": _percentile(m2p, 95),
            "mean": float(np.mean(m2p)) if m2p else None,
            "n": len(m2p),
        },
        "m2p_split_ms": {  # where the M2P goes: pose -> encoder input (tick wait, render), then -> shown
            "pose_to_encoder": {"p50": _percentile(to_encoder, 50), "p95": _percentile(to_encoder, 95)},
            "encoder_to_shown": {"p50": _percentile(to_shown, 50), "p95": _percentile(to_shown, 95)},
        },
        "registration_error": {
            "angle_deg": ErrorSummary.of(angles).as_dict(),
            "position_m": ErrorSummary.of(dists).as_dict(),
        },
        "prediction_error": {  # rendered pose against the true pose at the time the server aimed for
            "angle_deg": ErrorSummary.of(pred_angles).as_dict(),
            "position_m": ErrorSummary.of(pred_dists).as_dict(),
        },
        "frames_measured": len(measured),
        "frames_untagged": sum(1 for s in in_window if s.frame is None),
        "frames_without_metadata": sum(1 for r in measured if r.pose_t_ms is None),
        "frames_received_total": len(shown),
        "frames_rendered_total": frames_rendered,
        "frames_out_of_order": sum(1 for a, b in zip(numbers, numbers[1:], strict=False) if b <= a),
    }
    if extra:
        summary.update(extra)
    return summary


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_summary(summary: dict[str, Any]) -> str:
    """A one-screen text summary of :func:`summarize`'s output."""
    m2p = summary["m2p_ms"]
    split = summary["m2p_split_ms"]
    pred = summary["prediction_error"]
    ang = summary["registration_error"]["angle_deg"]
    pos = summary["registration_error"]["position_m"]
    lines = [
        f"vvcast replay: {summary.get('trace', '?')} against {summary.get('url', '?')}",
        f"  predictor {summary.get('predictor', '?')}, codec {summary.get('codec', '?')}, "
        f"{summary.get('width', '?')}x{summary.get('height', '?')}, look-ahead "
        f"{'measured M2P' if summary.get('lat_ms') is None else str(summary['lat_ms']) + ' ms fixed'}",
        f"  poses sent {summary.get('poses_sent', 0)} over {_fmt(summary.get('duration_s'), '.1f')} s, late "
        f"p95 {_fmt((summary.get('pose_send_late_ms') or {}).get('p95'), '.1f')} ms "
        f"(measured window {summary['window_s']:.1f} s, after {_fmt(summary.get('warmup_s'), '.1f')} s "
        "warm-up)",
        f"  frames shown {summary['frames']} ({_fmt(summary['fps'], '.1f')} fps), measured "
        f"{summary['frames_measured']}, tag unreadable {summary['frames_untagged']}, without metadata "
        f"{summary['frames_without_metadata']}; out of order {summary['frames_out_of_order']}",
        f"  M2P ms: p50 {_fmt(m2p['p50'], '.1f')}  p95 {_fmt(m2p['p95'], '.1f')}  "
        f"mean {_fmt(m2p['mean'], '.1f')}  (p50 pose->encoder {_fmt(split['pose_to_encoder']['p50'], '.1f')}, "
        f"encoder->shown {_fmt(split['encoder_to_shown']['p50'], '.1f')})",
        f"  registration error: angle deg mean {_fmt(ang['mean'], '.3f')} p95 {_fmt(ang['p95'], '.3f')}; "
        f"position m mean {_fmt(pos['mean'], '.4f')} p95 {_fmt(pos['p95'], '.4f')}",
        f"  prediction error at the target time: angle deg mean {_fmt(pred['angle_deg']['mean'], '.3f')}; "
        f"position m mean {_fmt(pred['position_m']['mean'], '.4f')}",
    ]
    errors = summary.get("server_errors") or {}
    if errors:
        lines.append("  server errors: " + ", ".join(f"{k} x{v}" for k, v in sorted(errors.items())))
    if summary.get("aborted"):
        lines.append(f"  ABORTED: {summary['aborted']}")
    return "\n".join(lines)


def ws_url(url: str) -> str:
    """The session WebSocket URL for a server URL: ``http://h:p`` -> ``ws://h:p/ws`` (``https`` -> ``wss``).

    A ``ws://``/``wss://`` URL is used as given (``/ws`` added when it has no path). Raises ``ValueError`` for
    any other scheme or a URL without a host.
    """
    parts = urlsplit(url)
    schemes = {"http": "ws", "https": "wss", "ws": "ws", "wss": "wss"}
    if parts.scheme not in schemes or not parts.hostname:
        raise ValueError(f"server URL {url!r}: need http://HOST:PORT (or https, ws, wss)")
    path = parts.path.rstrip("/")
    if parts.scheme in ("http", "https") or not path:
        path = path + "/ws"
    return urlunsplit((schemes[parts.scheme], parts.netloc, path, "", ""))


def _ice_servers(welcome: dict[str, Any]) -> list[Any]:
    """The STUN/TURN servers the server's ``welcome`` hands to clients, as ``server.config.IceServer``."""
    from server.config import IceServer

    out = []
    for srv in welcome.get("ice_servers") or []:
        if not isinstance(srv, dict) or not srv.get("urls"):
            continue
        urls = srv["urls"]
        urls = (urls,) if isinstance(urls, str) else tuple(str(u) for u in urls)
        out.append(IceServer(urls=urls, username=srv.get("username"), credential=srv.get("credential")))
    return out


@dataclass
class ReplayResult:
    """Per-frame records and the summary of one replay."""

    frames: list[FrameRecord]
    summary: dict[str, Any]
    stats: list[dict[str, Any]] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers become ``None``: JSON has no NaN)."""
        return _finite_only({"frames": [asdict(r) for r in self.frames], "summary": self.summary, "stats": self.stats})


def _finite_only(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_only(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_only(v) for v in value]
    return value


class ReplaySession:
    """One replay of one trace against one server (build it, then ``await run()`` once).

    ``trace`` is a ``predictor.trace.Trace`` (``name``, ``t_s``, ``position_m``, ``orientation_xyzw``);
    ``true_poses(t_s)`` interpolates it (``predictor.trace.interpolate`` with the trace bound).
    """

    def __init__(
        self,
        trace: Any,
        config: ReplayConfig,
        true_poses: TruePoses,
        clock_ms: Callable[[], float] = client_clock_ms,
    ) -> None:
        if config.codec not in CODECS:
            raise ValueError(f"codec {config.codec!r}: choose from {', '.join(CODECS)}")
        self._trace = trace
        self._cfg = config
        self._true_poses = true_poses
        self._now = clock_ms
        self._t_s = np.asarray(trace.t_s, dtype=float)
        self._schedule = pose_schedule(self._t_s, config.start_s, config.duration_s)
        self._metas: dict[int, dict[str, Any]] = {}
        self._shown: list[ShownFrame] = []
        self._stats: list[dict[str, Any]] = []
        self._server_errors: dict[str, int] = {}
        self._welcome: asyncio.Future[dict[str, Any]] | None = None
        self._answer: asyncio.Future[dict[str, Any]] | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._stop = asyncio.Event()
        self._aborted: str | None = None
        self._poses_sent = 0
        self._pose_late_ms: list[float] = []
        self._clock: TraceClock | None = None
        self._decoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-tag")
        self._tasks: list[asyncio.Task[Any]] = []

    # ----- WebSocket -----
    async def _send(self, message: dict[str, Any]) -> None:
        ws = self._ws
        if ws is None or ws.closed:
            return
        with contextlib.suppress(ConnectionError, RuntimeError):
            await ws.send_str(json.dumps(message))

    def _on_message(self, msg: dict[str, Any]) -> None:
        kind = msg.get("type")
        if kind == "frame":
            number = msg.get("frame")
            if isinstance(number, int) and not isinstance(number, bool):
                self._metas[number % (1 << frametag.NUMBER_BITS)] = msg
        elif kind == "ping":
            pong = {
                "type": "pong",
                "id": msg.get("id"),
                "server_ms": msg.get("server_ms"),
                "client_ms": self._now(),
            }
            self._tasks.append(asyncio.ensure_future(self._send(pong)))
        elif kind == "stats":
            self._stats.append(msg)
        elif kind == "welcome":
            if self._welcome is not None and not self._welcome.done():
                self._welcome.set_result(msg)
        elif kind == "answer":
            if self._answer is not None and not self._answer.done():
                self._answer.set_result(msg)
        elif kind == "error":
            code = str(msg.get("code"))
            self._server_errors[code] = self._server_errors.get(code, 0) + 1
            log.warning("server error %s: %s", code, msg.get("reason"))
            for fut in (self._welcome, self._answer):
                if fut is not None and not fut.done():
                    fut.set_exception(ReplayError(f"server refused the session: {code}: {msg.get('reason')}"))

    async def _read_ws(self) -> None:
        assert self._ws is not None
        async for msg in self._ws:
            if msg.type == aiohttp.WSMsgType.TEXT:
                try:
                    data = json.loads(msg.data)
                except ValueError:
                    log.warning("server sent a message that is not JSON: %.80r", msg.data)
                    continue
                if isinstance(data, dict):
                    self._on_message(data)
            elif msg.type in (aiohttp.WSMsgType.ERROR, aiohttp.WSMsgType.CLOSE):
                break
        if not self._stop.is_set():
            self._aborted = f"the server closed the WebSocket (code {self._ws.close_code})"
            self._stop.set()
        for fut in (self._welcome, self._answer):
            if fut is not None and not fut.done():
                fut.set_exception(ReplayError(f"the server closed the WebSocket (code {self._ws.close_code})"))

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
            await self._send(
                {
                    "type": "pose",
                    "seq": seq,
                    "t_ms": t_ms,
                    "position": pos[i].tolist(),
                    "orientation": quat[i].tolist(),
                }
            )
            self._poses_sent = seq

    # ----- video -----
    @staticmethod
    def _decode_tag(frame: Any) -> int | None:
        return frametag.decode(frame.to_ndarray(format="rgb24"))

    async def _receive_video(self, track: Any) -> None:
        from aiortc.mediastreams import MediaStreamError

        loop = asyncio.get_running_loop()
        index = 0
        while not self._stop.is_set():
            try:
                frame = await track.recv()
            except MediaStreamError:
                return
            shown_ms = self._now()  # the decoded frame is available to display now
            number = await loop.run_in_executor(self._decoder, self._decode_tag, frame)
            self._shown.append(ShownFrame(frame=number, shown_ms=shown_ms, index=index))
            index += 1
            if number is not None:
                await self._send({"type": "shown", "frame": number, "t_ms": shown_ms})

    # ----- the run -----
    async def run(self) -> ReplayResult:
        """Connect, replay, disconnect; the measurements. Raises :class:`ReplayError` when it cannot run."""
        from aiortc import RTCPeerConnection, RTCRtpReceiver, RTCSessionDescription

        from server.stream.dtls import cap_dtls_at_1_2
        from server.stream.ice import prepare_loopback_ice_for_url, rtc_configuration

        cap_dtls_at_1_2()  # process-wide start-up configuration, idempotent (server/stream/dtls.py)
        prepare_loopback_ice_for_url(self._cfg.url)  # 127.0.0.1 host candidates for a loopback server

        cfg = self._cfg
        loop = asyncio.get_running_loop()
        self._welcome = loop.create_future()
        self._answer = loop.create_future()
        url = ws_url(cfg.url)
        params = {"token": cfg.token} if cfg.token else None
        timeout = aiohttp.ClientTimeout(total=None, connect=cfg.connect_timeout_s)
        pc: RTCPeerConnection | None = None
        reader: asyncio.Task[None] | None = None
        video_tasks: list[asyncio.Task[None]] = []
        async with aiohttp.ClientSession(timeout=timeout) as http:
            try:
                self._ws = await http.ws_connect(url, params=params, max_msg_size=0)
            except aiohttp.WSServerHandshakeError as exc:
                if exc.status in (401, 403):
                    raise ReplayError(f"{url}: the server refused the token (HTTP {exc.status})") from None
                raise ReplayError(f"{url}: WebSocket upgrade refused (HTTP {exc.status} {exc.message})") from None
            except (TimeoutError, aiohttp.ClientError, OSError) as exc:
                raise ReplayError(f"{url}: cannot reach the server ({exc or type(exc).__name__})") from None
            try:
                reader = asyncio.ensure_future(self._read_ws())
                hello: dict[str, Any] = {
                    "type": "hello",
                    "version": PROTOCOL_VERSION,
                    "client": "replay",
                    "convention": "unity",
                    "width": cfg.width,
                    "height": cfg.height,
                    "codec": cfg.codec,
                    "origin_m": list(cfg.origin_m),
                }
                if cfg.predictor:
                    hello["predictor"] = cfg.predictor
                await self._send(hello)
                welcome = await asyncio.wait_for(self._welcome, cfg.connect_timeout_s)
                if cfg.lat_ms is not None:
                    await self._send({"type": "set_lookahead", "lat_ms": cfg.lat_ms})

                pc = RTCPeerConnection(rtc_configuration(_ice_servers(welcome)))
                transceiver = pc.addTransceiver("video", direction="recvonly")
                codecs = [
                    c
                    for c in RTCRtpReceiver.getCapabilities("video").codecs
                    if c.mimeType.lower() in (f"video/{cfg.codec}", "video/rtx")
                ]
                transceiver.setCodecPreferences(codecs)
                tracks: asyncio.Queue[Any] = asyncio.Queue()
                pc.on("track", lambda track: tracks.put_nowait(track) if track.kind == "video" else None)
                await pc.setLocalDescription(await pc.createOffer())
                await self._send({"type": "offer", "sdp": pc.localDescription.sdp})
                answer = await asyncio.wait_for(self._answer, cfg.connect_timeout_s)
                await pc.setRemoteDescription(RTCSessionDescription(sdp=answer["sdp"], type="answer"))
                try:
                    track = await asyncio.wait_for(tracks.get(), cfg.connect_timeout_s)
                except TimeoutError:
                    raise ReplayError("the server's answer carried no video track") from None

                video_tasks.append(asyncio.ensure_future(self._receive_video(track)))
                await self._wait_connected(pc, self._now() + cfg.connect_timeout_s * 1000.0)
                start_ms = self._now() + 20.0  # the first pose is measured 20 ms from now
                self._clock = TraceClock(trace_start_s=float(self._t_s[self._schedule[0]]), client_start_ms=start_ms)
                end_ms = self._clock.client_ms(float(self._t_s[self._schedule[-1]]))
                video_tasks.append(asyncio.ensure_future(self._send_poses()))
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), max(end_ms - self._now(), 0.0) / 1000.0 + cfg.drain_s)
                self._stop.set()
                predictor = welcome.get("predictor")
                if self._stats and self._stats[-1].get("predictor"):
                    predictor = self._stats[-1]["predictor"]
                result = self._result(welcome, predictor, start_ms, end_ms)
            finally:
                self._stop.set()
                for task in video_tasks:
                    task.cancel()
                if pc is not None:
                    await pc.close()
                if self._ws is not None:
                    await self._ws.close()
                if reader is not None:
                    reader.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await reader
                for task in self._tasks:
                    task.cancel()
                for fut in (self._welcome, self._answer):  # mark failures seen: no "never retrieved" noise
                    if fut.done() and not fut.cancelled():
                        fut.exception()
                    fut.cancel()
                self._decoder.shutdown(wait=True)
        return result

    async def _wait_connected(self, pc: Any, deadline_ms: float) -> None:
        """Wait until the peer connection is connected; ReplayError when it fails or the deadline passes."""
        while pc.connectionState != "connected":
            if pc.connectionState in ("failed", "closed"):
                raise ReplayError(f"WebRTC connection {pc.connectionState} (ICE {pc.iceConnectionState})")
            if self._now() > deadline_ms:
                raise ReplayError(
                    f"WebRTC did not connect within {self._cfg.connect_timeout_s:.0f} s "
                    f"(ICE {pc.iceConnectionState}, connection {pc.connectionState})"
                )
            if self._stop.is_set() and self._aborted:
                raise ReplayError(self._aborted)
            await asyncio.sleep(0.02)

    def _result(self, welcome: dict[str, Any], predictor: Any, start_ms: float, end_ms: float) -> ReplayResult:
        assert self._clock is not None
        cfg = self._cfg
        warmup_end_ms = start_ms + cfg.warmup_s * 1000.0
        span = (float(self._t_s[self._schedule[0]]), float(self._t_s[self._schedule[-1]]))
        offsets = [m["clock_offset_ms"] for m in self._stats if _finite_number(m.get("clock_offset_ms"))]
        records = build_records(
            self._shown,
            self._metas,
            self._clock,
            self._true_poses,
            span,
            warmup_end_ms,
            clock_offset_ms=offsets[-1] if offsets else None,
        )
        extra = {
            "predictor": predictor,
            "trace": getattr(self._trace, "name", None),
            "url": cfg.url,
            "session": welcome.get("session"),
            "codec": welcome.get("codec", cfg.codec),
            "width": welcome.get("width", cfg.width),
            "height": welcome.get("height", cfg.height),
            "server_fps": welcome.get("fps"),
            "lat_ms": cfg.lat_ms,
            "start_s": cfg.start_s,
            "clock": asdict(self._clock),  # trace time (s) <-> client time (ms), TraceClock
            "duration_s": (end_ms - start_ms) / 1000.0,
            "warmup_s": cfg.warmup_s,
            "poses_sent": self._poses_sent,
            "pose_send_late_ms": {  # how late this client sent poses after their measured time
                "p50": _percentile(self._pose_late_ms, 50),
                "p95": _percentile(self._pose_late_ms, 95),
                "max": max(self._pose_late_ms) if self._pose_late_ms else None,
            },
            "server_errors": dict(self._server_errors),
            "aborted": self._aborted,
            "last_stats": self._stats[-1] if self._stats else None,
        }
        summary = summarize(
            records, self._shown, (warmup_end_ms, end_ms), frames_rendered=len(self._metas), extra=extra
        )
        return ReplayResult(frames=records, summary=summary, stats=self._stats)
