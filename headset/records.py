"""What the fake headset measured per shown frame: the server's ``frame`` metadata joined with the frame's shown
time and the trace's true pose (times on the client clock in ms; poses Unity, quaternions scalar last x, y, z, w)."""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from headset.registration import registration_error
from headset.trace_clock import TraceClock
from server.protocol import FrameMessage


class Arrival(enum.Enum):
    """What the headset did with a video frame that arrived."""

    SHOWN = "shown"
    LATE = "late"  # dropped: past its target time (reported as ``shown`` with ``dropped``: its timing is the server's)
    STALE = "stale"  # dropped: from a pose too old, or unverifiable after an outage (not reported)


@dataclass
class ShownFrame:
    """One received video frame, as the replay saw it (client clock, ms)."""

    frame: int | None  # the tag's number, None when the tag did not decode
    shown_ms: float
    index: int  # order of arrival, from 0
    session: int = 0  # which of the replay's sessions (links) it came on, from 0: frame numbers restart in each


@dataclass(frozen=True)
class FrameRecord:
    """Everything measured about one shown frame (times on the client clock in ms; poses Unity, xyzw)."""

    frame: int
    shown_ms: float
    warmup: bool
    session: int = 0  # which of the replay's sessions it came on (ShownFrame.session)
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
    # the trace's pose at pose_t_ms, i.e. what the frame would have shown with no prediction, and its error against
    # the true pose at the shown time (the registration error without prediction: the scale for the one above)
    pose_position_m: list[float] | None = None
    pose_orientation_xyzw: list[float] | None = None
    unpredicted_angle_error_deg: float | None = None
    unpredicted_position_error_m: float | None = None


def percentile(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (None for none)."""
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else None


def too_late_ms(
    meta: FrameMessage | None, shown_ms: float, silent_ms: float, limit_ms: float, max_pose_age_ms: float
) -> float | None:
    """How late (ms) a frame arriving at ``shown_ms`` is when the headset must drop it rather than show it, else
    None: ``limit_ms`` past its target time, or its pose over ``max_pose_age_ms`` old; or unverifiable: no metadata
    yet while the session's WebSocket has been silent for ``silent_ms`` > ``max_pose_age_ms`` (after an outage the
    video, on UDP, comes back before TCP's backed-off retransmissions: those frames are rendered from poses the
    server got before the outage)."""
    if meta is not None:
        late = meta.target_t_ms is not None and shown_ms - meta.target_t_ms > limit_ms
        stale = meta.pose_t_ms is not None and shown_ms - meta.pose_t_ms > max_pose_age_ms
        return shown_ms - (meta.target_t_ms or meta.pose_t_ms or shown_ms) if late or stale else None
    return silent_ms if silent_ms > max_pose_age_ms else None


#: ``true_poses(t_s (M,)) -> (position_m (M, 3), orientation_xyzw (M, 4))``: the trace interpolated at trace
#: times (s), as ``predictor.traces.sampling.interpolate`` with the trace bound.
TruePoses = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def build_records(
    shown: list[ShownFrame],
    metas: dict[tuple[int, int], FrameMessage],
    clock: TraceClock,
    true_poses: TruePoses,
    trace_span_s: tuple[float, float],
    warmup_end_ms: float,
    clock_offset_ms: dict[int, float] | float | None = None,
) -> list[FrameRecord]:
    """Join shown frames with the server's ``frame`` metadata and the trace's true pose.

    ``true_poses`` is asked once, only for trace times inside ``trace_span_s``: at the shown time (the
    registration error), at the metadata's target time (the prediction error) and at its pose time (the pose the
    frame was rendered from, before prediction: the error it would have had with no prediction). Frames without a
    decodable tag, and repeats of a tag already seen in the same session, are left out. ``metas`` is keyed by (session,
    frame number). ``clock_offset_ms`` (client minus server clock, as the server's ``stats`` report it; one number,
    or one per session) maps the metadata's ``server_ms`` to ``encoder_in_ms``.
    """
    offsets = clock_offset_ms if isinstance(clock_offset_ms, dict) else None
    rows: list[dict[str, Any]] = []
    wanted: list[tuple[int, float, np.ndarray, np.ndarray]] = []  # (row, trace time, rendered pos, quat)
    aimed: list[tuple[int, float, np.ndarray, np.ndarray]] = []  # the same at the target time
    posed: list[tuple[int, float]] = []  # (row, trace time of the pose the frame was rendered from)
    seen: set[tuple[int, int]] = set()
    t_lo, t_hi = trace_span_s
    for s in shown:
        if s.frame is None or (s.session, s.frame) in seen:
            continue
        seen.add((s.session, s.frame))
        meta = metas.get((s.session, s.frame))
        rec: dict[str, Any] = {
            "frame": s.frame,
            "shown_ms": s.shown_ms,
            "warmup": s.shown_ms < warmup_end_ms,
            "session": s.session,
        }
        offset = offsets.get(s.session) if offsets is not None else clock_offset_ms
        if meta is not None:
            for key in ("pose_seq", "pose_t_ms", "lookahead_ms", "target_t_ms"):
                value = getattr(meta, key)
                if value is not None:
                    rec[key] = value
            if "pose_t_ms" in rec:
                rec["m2p_ms"] = s.shown_ms - rec["pose_t_ms"]
            if offset is not None and meta.server_ms is not None:
                rec["encoder_in_ms"] = meta.server_ms + offset
            rendered = (np.asarray(meta.position_m, dtype=float), np.asarray(meta.orientation_xyzw, dtype=float))
            trace_t = clock.trace_s(s.shown_ms)
            if t_lo <= trace_t <= t_hi:
                wanted.append((len(rows), trace_t, rendered[0], rendered[1]))
            target_t = clock.trace_s(rec["target_t_ms"]) if "target_t_ms" in rec else math.nan
            if t_lo <= target_t <= t_hi:
                aimed.append((len(rows), target_t, rendered[0], rendered[1]))
            pose_t = clock.trace_s(rec["pose_t_ms"]) if "pose_t_ms" in rec else math.nan
            if t_lo <= pose_t <= t_hi:
                posed.append((len(rows), pose_t))
        rows.append(rec)
    times = [w[1] for w in wanted + aimed] + [t for _, t in posed]
    true_all = true_poses(np.array(times)) if times else None
    shown_true: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if aimed:
        assert true_all is not None
        for (row, _, r_pos, r_quat), t_pos, t_quat in zip(
            aimed,
            true_all[0][len(wanted) : len(wanted) + len(aimed)],
            true_all[1][len(wanted) : len(wanted) + len(aimed)],
            strict=True,
        ):
            err = registration_error(r_pos, r_quat, t_pos, t_quat)
            rows[row].update(prediction_angle_error_deg=err.angle_deg, prediction_position_error_m=err.position_m)
    if wanted:
        assert true_all is not None
        true_pos, true_quat = true_all[0][: len(wanted)], true_all[1][: len(wanted)]
        for (row, _, r_pos, r_quat), t_pos, t_quat in zip(wanted, true_pos, true_quat, strict=True):
            shown_true[row] = (t_pos, t_quat)
            err = registration_error(r_pos, r_quat, t_pos, t_quat)
            rows[row].update(
                rendered_position_m=r_pos.tolist(),
                rendered_orientation_xyzw=r_quat.tolist(),
                true_position_m=np.asarray(t_pos, dtype=float).tolist(),
                true_orientation_xyzw=np.asarray(t_quat, dtype=float).tolist(),
                angle_error_deg=err.angle_deg,
                position_error_m=err.position_m,
            )
    if posed:
        assert true_all is not None
        k = len(wanted) + len(aimed)
        for (row, _), p_pos, p_quat in zip(posed, true_all[0][k:], true_all[1][k:], strict=True):
            rows[row].update(
                pose_position_m=np.asarray(p_pos, dtype=float).tolist(),
                pose_orientation_xyzw=np.asarray(p_quat, dtype=float).tolist(),
            )
            if row in shown_true:
                err = registration_error(p_pos, p_quat, *shown_true[row])
                rows[row].update(unpredicted_angle_error_deg=err.angle_deg, unpredicted_position_error_m=err.position_m)
    return [FrameRecord(**rec) for rec in rows]


def finite_only(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN or infinity)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_only(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_only(v) for v in value]
    return value
