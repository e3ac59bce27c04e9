"""A replay's summary (docs/replay.md): frames and fps in the measurement window, M2P and where it goes, the
registration and prediction errors; and its one-screen text form."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from headset.records import FrameRecord, ShownFrame, percentile
from headset.registration import ErrorSummary
from server import protocol as p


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
    numbered = [(s.session, s.frame) for s in shown if s.frame is not None]
    shown_in_window = sorted(s.shown_ms for s in in_window)
    gaps = [b - a for a, b in zip(shown_in_window, shown_in_window[1:], strict=False)]
    span_s = max(hi - lo, 0.0) / 1000.0
    m2p = [r.m2p_ms for r in measured if r.m2p_ms is not None]
    angles = [r.angle_error_deg for r in measured if r.angle_error_deg is not None]
    dists = [r.position_error_m for r in measured if r.position_error_m is not None]
    pred_angles = [r.prediction_angle_error_deg for r in measured if r.prediction_angle_error_deg is not None]
    pred_dists = [r.prediction_position_error_m for r in measured if r.prediction_position_error_m is not None]
    raw_angles = [r.unpredicted_angle_error_deg for r in measured if r.unpredicted_angle_error_deg is not None]
    raw_dists = [r.unpredicted_position_error_m for r in measured if r.unpredicted_position_error_m is not None]
    split = [r for r in measured if r.m2p_ms is not None and r.encoder_in_ms is not None]
    to_encoder = [r.encoder_in_ms - r.pose_t_ms for r in split]  # type: ignore[operator]
    to_shown = [r.shown_ms - r.encoder_in_ms for r in split]  # type: ignore[operator]
    summary: dict[str, Any] = {
        "frames": len(in_window),
        "fps": len(in_window) / span_s if span_s > 0 else None,
        "window_s": span_s,
        "window_ms": [lo, hi],
        "m2p_ms": {
            "p50": percentile(m2p, 50),
            "p95": percentile(m2p, 95),
            "mean": float(np.mean(m2p)) if m2p else None,
            "n": len(m2p),
        },
        "m2p_split_ms": {  # where the M2P goes: pose -> encoder input (tick wait, render), then -> shown
            "pose_to_encoder": {"p50": percentile(to_encoder, 50), "p95": percentile(to_encoder, 95)},
            "encoder_to_shown": {"p50": percentile(to_shown, 50), "p95": percentile(to_shown, 95)},
        },
        "registration_error": {
            "angle_deg": ErrorSummary.of(angles).as_dict(),
            "position_m": ErrorSummary.of(dists).as_dict(),
        },
        "prediction_error": {  # rendered pose against the true pose at the time the server aimed for
            "angle_deg": ErrorSummary.of(pred_angles).as_dict(),
            "position_m": ErrorSummary.of(pred_dists).as_dict(),
        },
        "unpredicted_error": {  # the pose each frame was rendered from (no prediction) against the true pose shown
            "angle_deg": ErrorSummary.of(raw_angles).as_dict(),
            "position_m": ErrorSummary.of(raw_dists).as_dict(),
        },
        "frames_measured": len(measured),
        "frames_untagged": sum(1 for s in in_window if s.frame is None),
        "frames_without_metadata": sum(1 for r in measured if r.pose_t_ms is None),
        "frames_received_total": len(shown),
        "frames_rendered_total": frames_rendered,
        # numbers restart in each new session (a reconnect): out of order within one session only
        "frames_out_of_order": sum(
            1 for a, b in zip(numbered, numbered[1:], strict=False) if a[0] == b[0] and b[1] <= a[1]
        ),
        # the longest time between two shown frames after warm-up (ms): a freeze, a reconnect
        "max_gap_ms": max(gaps) if gaps else None,
    }
    if extra:
        summary.update(extra)
    return summary


def stream_settled(welcome: p.Welcome, stats: list[dict[str, Any]]) -> dict[str, Any]:
    """``summary.stream``: the stream's size, frame rate and bitrate as the server's last ``stats.quality`` says
    (the welcome's before any), whether it was foveated, and what was asked for."""
    stream = dict(welcome.stream or {})
    quality = next((s["quality"] for s in reversed(stats) if isinstance(s.get("quality"), dict)), None)
    out: dict[str, Any] = {
        "width": welcome.width,
        "height": welcome.height,
        "fps": welcome.fps,
        "scale": stream.get("scale"),
        "foveated": bool(stream.get("foveated", False)),
        "encoded": None,  # the frame the encoder got ([w, h]; smaller than width x height when foveated)
        "bitrate_kbps": (stream.get("bitrate_kbps") or {}).get("start"),
        "adapt": stream.get("adapt"),
        "changes": 0,
        "reason": None,
    }
    if quality is not None:
        for key in ("width", "height", "fps", "scale", "foveated", "encoded", "bitrate_kbps", "changes", "reason"):
            if key in quality:
                out[key] = quality[key]
    out["asked"] = {
        "width": stream.get("full_width", welcome.width),
        "height": stream.get("full_height", welcome.height),
        "fps": stream.get("fps_asked", welcome.fps),
    }
    return out


def summed(names: Iterable[str], counts: Iterable[dict[str, int]]) -> dict[str, int]:
    """Each of ``names``' count summed over ``counts`` (every name present, 0 where no link counted it)."""
    out = dict.fromkeys(names, 0)
    for one in counts:
        for k, v in one.items():
            out[k] += v
    return out


def link_counts(links: Iterable[Any]) -> dict[str, dict[str, int]]:
    """``poses_via`` (poses sent on the data channel / the WebSocket) and ``video_recovery`` (headset/
    video_recovery.py's counts: lost packets given up on, NACKs repeated) summed over a replay's links."""
    from headset.video_recovery import COUNT_NAMES  # imports aiortc: only once a replay has run

    links = list(links)
    return {
        "poses_via": summed(("datachannel", "websocket"), (link.poses_via for link in links)),
        "video_recovery": summed(COUNT_NAMES, (link.recovery.counts() for link in links if link.recovery is not None)),
    }


def spread(values: list[float]) -> dict[str, float | None]:
    """p50, p95 and max of ``values`` (None for none)."""
    return {"p50": percentile(values, 50), "p95": percentile(values, 95), "max": max(values) if values else None}


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else a / b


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
    stream = summary.get("stream")
    if stream:
        asked = stream.get("asked") or {}
        lines.append(
            f"  stream settled at {stream.get('width')}x{stream.get('height')} @ {_fmt(stream.get('fps'), 'g')} fps, "
            f"{_fmt(stream.get('bitrate_kbps'), '.0f')} kbit/s (asked {asked.get('width')}x{asked.get('height')} @ "
            f"{_fmt(asked.get('fps'), 'g')}; {stream.get('changes', 0)} changes; last: {stream.get('reason')}); "
            f"dropped as late {summary.get('frames_dropped_late', 0)}; longest gap "
            f"{_fmt(summary.get('max_gap_ms'), '.0f')} ms"
        )
    audio = summary.get("audio")
    if audio:
        lines.append(
            f"  sound: {audio['received']} frames ({audio['gaps']} gaps), markers {audio['matched']} of "
            f"{audio['markers']} matched: offset p50 {_fmt(audio['offset_ms_p50'], '.1f')} ms, |offset| p95 "
            f"{_fmt(audio['abs_offset_ms_p95'], '.1f')} ms, drift {_fmt(audio['drift_ms'], '.1f')} ms (> 0: late)"
        )
    errors = summary.get("server_errors") or {}
    if errors:
        lines.append("  server errors: " + ", ".join(f"{k} x{v}" for k, v in sorted(errors.items())))
    reconnects = summary.get("reconnects") or []
    if reconnects:
        back = [r["back_ms"] - r["lost_ms"] for r in reconnects if r.get("back_ms") is not None]
        lines.append(
            f"  reconnects {len(reconnects)} (back after {', '.join(f'{b:.0f}' for b in back) or '-'} ms; "
            f"longest gap in shown frames {_fmt(summary.get('max_gap_ms'), '.0f')} ms)"
        )
    raw = summary.get("unpredicted_error")
    if raw and raw["angle_deg"]["n"]:
        ratio = [_ratio(summary["registration_error"][k]["mean"], raw[k]["mean"]) for k in ("angle_deg", "position_m")]
        lines.append(
            f"  without prediction: angle deg mean {_fmt(raw['angle_deg']['mean'], '.3f')}; position m mean "
            f"{_fmt(raw['position_m']['mean'], '.4f')} (registration error {_fmt(ratio[0], '.2f')}x, "
            f"{_fmt(ratio[1], '.2f')}x of it)"
        )
    if summary.get("aborted"):
        lines.append(f"  ABORTED: {summary['aborted']}")
    return "\n".join(lines)
