"""The replay client's parts that need no server: registration maths, trace timing, tags, the summary."""

from __future__ import annotations

import json
import math

import av
import numpy as np
import pytest
from aiortc.jitterbuffer import JitterBuffer
from aiortc.rtp import RtpPacket
from pyquaternion import Quaternion
from scipy.spatial.transform import Rotation

from headset import (
    FrameRecord,
    ReplayResult,
    ShownFrame,
    TraceClock,
    build_records,
    format_summary,
    pose_schedule,
    summarize,
    ws_url,
)
from headset.link import Link
from headset.registration import ErrorSummary, geodesic_angle_deg, position_distance_m, registration_error
from server.protocol import FrameMessage, frametag


def _xyzw(q: Quaternion) -> np.ndarray:
    return np.r_[q.vector, q.scalar]


def test_geodesic_angle_matches_pyquaternion_on_random_rotations() -> None:
    rng = np.random.default_rng(7)
    qa = rng.normal(size=(200, 4))
    qb = rng.normal(size=(200, 4))
    ours = geodesic_angle_deg(qa, qb)
    for i in range(200):
        a = Quaternion(qa[i, 3], *qa[i, :3]).normalised
        b = Quaternion(qb[i, 3], *qb[i, :3]).normalised
        oracle = 2 * math.degrees(min(Quaternion.distance(a, b), Quaternion.distance(a, -b)))
        assert ours[i] == pytest.approx(oracle, abs=1e-6)
    assert np.all((ours >= 0) & (ours <= 180 + 1e-9))


def test_angle_is_the_rotation_between_and_ignores_the_quaternion_sign() -> None:
    a = _xyzw(Quaternion(axis=[0, 1, 0], degrees=30))
    b = _xyzw(Quaternion(axis=[0, 1, 0], degrees=42.5))
    assert float(geodesic_angle_deg(a, b)) == pytest.approx(12.5)
    assert float(geodesic_angle_deg(a, -b)) == pytest.approx(12.5)
    assert float(geodesic_angle_deg(a, -a)) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError):
        geodesic_angle_deg(a, np.zeros(4))


def test_registration_error_of_one_frame() -> None:
    err = registration_error(
        np.array([0.0, 1.6, 0.0]),
        _xyzw(Quaternion(axis=[1, 0, 0], degrees=10)),
        np.array([0.03, 1.6, 0.04]),
        _xyzw(Quaternion(axis=[1, 0, 0], degrees=-5)),
    )
    assert err.angle_deg == pytest.approx(15.0)
    assert err.position_m == pytest.approx(0.05)
    assert position_distance_m(np.zeros((2, 3)), np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])).tolist() == [
        5,
        1,
    ]


def test_error_summary_mean_p95_and_empty() -> None:
    values = np.arange(101, dtype=float)
    s = ErrorSummary.of(values)
    assert (s.mean, s.p95, s.n) == (50.0, 95.0, 101)
    assert ErrorSummary.of([]).as_dict() == {"mean": None, "p95": None, "n": 0}


def test_trace_clock_maps_both_ways() -> None:
    clock = TraceClock(trace_start_s=63723106.5, client_start_ms=1000.0)
    assert clock.client_ms(63723106.5) == 1000.0
    assert clock.client_ms(63723107.0) == pytest.approx(1500.0)
    assert clock.trace_s(clock.client_ms(63723110.25)) == pytest.approx(63723110.25)


def test_pose_schedule_start_duration_and_repeats() -> None:
    t = np.array([10.0, 10.016, 10.016, 10.033, 10.05, 10.066, 10.083, 10.1])
    assert pose_schedule(t).tolist() == [0, 1, 3, 4, 5, 6, 7]  # the repeated timestamp is left out
    assert pose_schedule(t, start_s=0.03).tolist() == [3, 4, 5, 6, 7]
    assert pose_schedule(t, start_s=0.03, duration_s=0.04).tolist() == [3, 4, 5]
    assert pose_schedule(t, duration_s=100.0).tolist() == [
        0,
        1,
        3,
        4,
        5,
        6,
        7,
    ]  # shorter trace: stop at its end
    with pytest.raises(ValueError, match="no trace samples from 5"):
        pose_schedule(t, start_s=5.0)
    with pytest.raises(ValueError, match="duration"):
        pose_schedule(t, duration_s=0.0)
    with pytest.raises(ValueError, match="start"):
        pose_schedule(t, start_s=-1.0)


def _turning_head(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A head turning about +y at 90 deg/s while walking along +x at 1 m/s (a test input), at times (M,)."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    quat = Rotation.from_euler("y", 90.0 * t[:, None], degrees=True).as_quat()  # scipy: scalar last
    return np.column_stack([t, np.full_like(t, 1.6), np.zeros_like(t)]), quat


def _meta(frame: int, pose_seq: int, pose_t_ms: float, lookahead_ms: float, rendered_t_s: float) -> FrameMessage:
    pos, quat = (a[0] for a in _turning_head(np.array([rendered_t_s])))
    return FrameMessage.parse(
        {
            "type": "frame",
            "frame": frame,
            "pose_seq": pose_seq,
            "pose_t_ms": pose_t_ms,
            "lookahead_ms": lookahead_ms,
            "target_t_ms": pose_t_ms + lookahead_ms,
            "position": pos.tolist(),
            "orientation": quat.tolist(),
            "server_ms": 0.0,
        }
    )


def test_build_records_joins_metadata_and_measures_m2p_and_error() -> None:
    clock = TraceClock(trace_start_s=0.0, client_start_ms=5000.0)
    # frame 1: rendered for the pose at trace 1.0 s (no prediction), shown 50 ms later -> 4.5 deg, 0.05 m
    # frame 2: predicted 50 ms ahead, to 1.15 s, when it is shown, but 20 ms too far -> 1.8 deg, 0.02 m
    metas = {
        (0, 1): _meta(1, 60, clock.client_ms(1.0), 0.0, rendered_t_s=1.0),
        (0, 2): _meta(2, 62, clock.client_ms(1.1), 50.0, rendered_t_s=1.17),  # aimed at 1.15 s, overshot by 20 ms
        (0, 4): _meta(4, 70, clock.client_ms(1.9), 0.0, rendered_t_s=1.9),
    }
    shown = [
        ShownFrame(frame=1, shown_ms=clock.client_ms(1.05), index=0),
        ShownFrame(frame=None, shown_ms=clock.client_ms(1.08), index=1),  # tag did not decode
        ShownFrame(frame=2, shown_ms=clock.client_ms(1.15), index=2),
        ShownFrame(frame=2, shown_ms=clock.client_ms(1.16), index=3),  # a repeat
        ShownFrame(frame=3, shown_ms=clock.client_ms(1.2), index=4),  # no metadata
        ShownFrame(frame=4, shown_ms=clock.client_ms(2.5), index=5),  # shown after the trace's end
    ]
    # the metadata's server_ms is 0.0 on the server clock: with this offset, 10 ms after frame 1's pose
    offset = clock.client_ms(1.01)
    recs = build_records(
        shown, metas, clock, _turning_head, (0.0, 2.0), warmup_end_ms=clock.client_ms(0.5), clock_offset_ms=offset
    )
    assert [r.frame for r in recs] == [1, 2, 3, 4]
    r1, r2, r3, r4 = recs
    assert r1.m2p_ms == pytest.approx(50.0) and r1.pose_seq == 60 and not r1.warmup
    assert r1.angle_error_deg == pytest.approx(4.5, abs=1e-6)
    assert r1.position_error_m == pytest.approx(0.05, abs=1e-9)
    assert r1.encoder_in_ms == pytest.approx(r1.pose_t_ms + 10.0)
    # frame 1 hit the time it aimed for (no look-ahead): all its error is latency the prediction did not cover
    assert r1.prediction_angle_error_deg == pytest.approx(0.0, abs=1e-5)
    assert r1.prediction_position_error_m == pytest.approx(0.0, abs=1e-9)
    assert r2.m2p_ms == pytest.approx(50.0) and r2.lookahead_ms == 50.0
    assert r2.angle_error_deg == pytest.approx(1.8) and r2.position_error_m == pytest.approx(0.02)
    assert r2.prediction_angle_error_deg == pytest.approx(1.8)  # shown exactly when it aimed for
    # without prediction each frame would have shown the pose it was rendered from (its pose time): the error
    # over its whole M2P, 50 ms of a 90 deg/s, 1 m/s head
    assert r1.pose_position_m == pytest.approx([1.0, 1.6, 0.0])
    assert r1.unpredicted_angle_error_deg == pytest.approx(4.5, abs=1e-6)
    assert r2.unpredicted_angle_error_deg == pytest.approx(4.5, abs=1e-6)
    assert r2.unpredicted_position_error_m == pytest.approx(0.05, abs=1e-9)
    assert r3.m2p_ms is None and r3.angle_error_deg is None and r3.unpredicted_angle_error_deg is None
    assert r4.m2p_ms == pytest.approx(600.0) and r4.angle_error_deg is None  # no true pose past the trace


def _record(frame: int, shown_ms: float, m2p: float, angle: float, dist: float, warmup: bool = False) -> FrameRecord:
    return FrameRecord(
        frame=frame,
        shown_ms=shown_ms,
        warmup=warmup,
        pose_t_ms=shown_ms - m2p,
        m2p_ms=m2p,
        encoder_in_ms=shown_ms - m2p + 12.0,
        angle_error_deg=angle,
        position_error_m=dist,
    )


def test_summary_counts_only_the_window_and_is_strict_json() -> None:
    recs = [_record(0, 900.0, 500.0, 50.0, 5.0, warmup=True)]  # warm-up: left out
    recs += [_record(i, 1000.0 + i * 100.0, 20.0 + i, 0.1 * i, 0.01 * i) for i in range(1, 21)]
    recs.append(_record(99, 5000.0, 1.0, 1.0, 1.0))  # after the window: left out
    shown = [ShownFrame(frame=r.frame, shown_ms=r.shown_ms, index=k) for k, r in enumerate(recs)]
    shown += [ShownFrame(frame=None, shown_ms=1050.0 + 100.0 * k, index=30 + k) for k in range(4)]  # no tag
    shown.insert(5, ShownFrame(frame=2, shown_ms=1460.0, index=99))  # tag 2 again, after tag 4
    summary = summarize(
        recs,
        shown,
        (1000.0, 3000.0),
        frames_rendered=30,
        extra={"predictor": "kalman", "bogus": float("nan")},
    )
    assert summary["frames"] == 25  # 20 measured + 4 untagged + 1 repeat, in 2 s
    assert summary["fps"] == pytest.approx(12.5)
    assert summary["frames_measured"] == 20 and summary["frames_untagged"] == 4
    assert summary["frames_received_total"] == 27 and summary["frames_out_of_order"] == 1
    m2p = np.arange(21, 41, dtype=float)
    assert summary["m2p_ms"]["p50"] == pytest.approx(np.percentile(m2p, 50))
    assert summary["m2p_ms"]["p95"] == pytest.approx(np.percentile(m2p, 95))
    assert summary["m2p_split_ms"]["pose_to_encoder"]["p95"] == pytest.approx(12.0)
    assert summary["m2p_split_ms"]["encoder_to_shown"]["p50"] == pytest.approx(np.percentile(m2p, 50) - 12.0)
    assert summary["registration_error"]["angle_deg"]["mean"] == pytest.approx(1.05)
    assert summary["registration_error"]["position_m"]["p95"] == pytest.approx(np.percentile(m2p - 20, 95) / 100)
    assert summary["predictor"] == "kalman"
    text = json.dumps(ReplayResult(frames=recs, summary=summary).as_json(), allow_nan=False)
    back = json.loads(text)
    assert back["summary"]["bogus"] is None and len(back["frames"]) == 22
    screen = format_summary(summary)
    assert "kalman" in screen and "p50 30.5" in screen and len(screen.splitlines()) < 20


def test_ws_url() -> None:
    assert ws_url("http://127.0.0.1:8080") == "ws://127.0.0.1:8080/ws"
    assert ws_url("https://example.org/vv/") == "wss://example.org/vv/ws"
    assert ws_url("ws://127.0.0.1:9/ws") == "ws://127.0.0.1:9/ws"
    with pytest.raises(ValueError, match="need http"):
        ws_url("ftp://x")
    with pytest.raises(ValueError, match="need http"):
        ws_url("127.0.0.1:8080")


@pytest.mark.parametrize("number", [0, 1, 812, (1 << 24) - 1])
def test_tags_decode_from_a_pyav_frame(number: int) -> None:
    rgb = np.full((480, 640, 3), 90, dtype=np.uint8)
    frametag.stamp(rgb, number)
    frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")  # as a decoder yields it
    assert Link._decode_tag(frame) == number
    white = av.VideoFrame.from_ndarray(np.full((480, 640, 3), 255, np.uint8), format="rgb24")
    assert Link._decode_tag(white) is None  # no valid tag (all ones fails the CRC)


def _packets(n_frames: int, rng: np.random.Generator) -> list[RtpPacket]:
    """RTP packets of ``n_frames`` video frames of 1-5 packets each, as aiortc's depayloader leaves them."""
    out, seq = [], 65500  # crosses the 16-bit wrap
    for f in range(n_frames):
        n = int(rng.integers(1, 6))
        for i in range(n):
            pkt = RtpPacket(payload_type=96, marker=int(i == n - 1), sequence_number=seq % 65536, timestamp=f * 3000)
            pkt._data = bytes([f % 256, i])  # type: ignore[attr-defined]
            out.append(pkt)
            seq += 1
    return out


def _run(buffer: JitterBuffer, packets: list[RtpPacket]) -> list[tuple[int, int, bytes]]:
    """(packet index at which it came out, RTP timestamp, data) of every frame the buffer puts out."""
    frames = []
    for k, pkt in enumerate(packets):
        _, released = buffer.add(pkt)
        frames += [(k, frame.timestamp, frame.data) for frame in released]
    return frames


@pytest.mark.parametrize("reorder", [False, True])
def test_aiortcs_video_jitter_buffer_releases_a_frame_on_its_marker_bit(reorder: bool) -> None:
    """The replay takes a frame's shown time when aiortc hands it over. That matches a browser or headset only if
    aiortc's video buffer releases a frame as soon as its packets up to the RTP marker bit are in, as aiortc does
    since 1.17 (pyproject.toml's floor); older versions held every frame until the next one started (one frame
    interval more, docs/replay.md)."""
    rng = np.random.default_rng(3)
    packets = _packets(300, rng)
    if reorder:  # swap neighbours now and then, as a network may (after the first: it sets the buffer's origin)
        for k in range(1, len(packets) - 1, 7):
            packets[k], packets[k + 1] = packets[k + 1], packets[k]
    frames = _run(JitterBuffer(capacity=512, is_video=True), packets)
    by_frame: dict[int, list[tuple[int, RtpPacket]]] = {}
    for k, pkt in enumerate(packets):
        by_frame.setdefault(pkt.timestamp, []).append((k, pkt))
    expected = [
        (ts, b"".join(p._data for _, p in sorted(parts, key=lambda kp: (kp[1].sequence_number - 65500) % 65536)))
        for ts, parts in sorted(by_frame.items())
    ]
    assert [f[1:] for f in frames] == expected  # every frame, whole, in order, the last one too
    for (k, ts, _), (_, parts) in zip(frames, sorted(by_frame.items()), strict=True):
        complete_at = max(i for i, _ in parts)  # the packet that completed the frame
        # in order: out with its marker packet; reordered: at the latest when the frame before it completes too
        assert k == complete_at if not reorder else complete_at <= k <= complete_at + 1, ts


def test_an_aiortc_without_the_dtls_name_is_one_replay_error(monkeypatch):
    from aiortc.rtcdtlstransport import RTCCertificate

    from headset.link import ReplayError, prepare_process
    from server.rtc import names

    def renamed(self, profiles):  # the parameter renamed: the seam's wrap no longer fits
        raise AssertionError("never called")

    names.forget_checks()
    monkeypatch.setattr(RTCCertificate, "_create_ssl_context", renamed)
    try:
        with pytest.raises(ReplayError, match=r"dtls-cap: .*RTCCertificate\._create_ssl_context.*Pin aiortc") as raised:
            prepare_process("http://127.0.0.1:8080")
        assert "\n" not in str(raised.value)
    finally:
        names.forget_checks()
