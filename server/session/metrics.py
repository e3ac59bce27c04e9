"""The server's Prometheus metrics, in a registry owned by one app (no global state): ``/metrics`` serves
:meth:`ServerMetrics.exposition`. Times in seconds, angles in degrees, distances in metres (Prometheus units).
"""

from __future__ import annotations

from dataclasses import asdict, is_dataclass
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, Info, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_LATEST

TIME_BUCKETS_S = (0.002, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.05, 0.075, 0.1, 0.2, 0.5, 1.0)
M2P_BUCKETS_S = (0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1, 0.12, 0.15, 0.2, 0.3, 0.5, 1.0)
ANGLE_BUCKETS_DEG = (0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 45.0, 90.0, 180.0)
SCALE_BUCKETS = (0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
FPS_BUCKETS = (20.0, 30.0, 36.0, 45.0, 60.0, 72.0, 90.0, 120.0)
BITRATE_BUCKETS_KBPS = (300.0, 500.0, 1000.0, 2000.0, 3000.0, 5000.0, 10000.0, 20000.0, 50000.0)
DISTANCE_BUCKETS_M = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.5)


class ServerMetrics:
    CONTENT_TYPE = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self.sessions = Gauge("vvcast_sessions_open", "Sessions open now", registry=r)
        self.sessions_total = Counter("vvcast_sessions_opened", "Sessions opened since start", registry=r)
        self.render_workers = Gauge("vvcast_render_workers", "Render worker threads (GL contexts) alive", registry=r)
        self.frames_rendered = Counter("vvcast_frames_rendered", "Frames rendered", registry=r)
        self.frames_sent = Counter("vvcast_frames_sent", "Frames handed to the encoder and sent", registry=r)
        self.video_sent_bytes = Counter(  # rate() * 8 is the bitrate (docker/grafana/vvcast-dashboard.json)
            "vvcast_video_sent_bytes", "Video bytes sent over RTP (all sessions; from the senders' stats)", registry=r
        )
        self.frames_dropped = Counter(
            "vvcast_frames_dropped",
            "Frames not sent: 'stale' = rendered but superseded by a newer one before the encoder took it; "
            "'late' = frame ticks skipped because rendering was still busy",
            ["reason"],
            registry=r,
        )
        for reason in ("stale", "late"):  # both exported from the start (a dashboard shows 0, not no data)
            self.frames_dropped.labels(reason)
        self.render_seconds = Histogram(
            "vvcast_render_seconds",
            "Render + read back + colour conversion per frame",
            buckets=TIME_BUCKETS_S,
            registry=r,
        )
        self.encode_seconds = Histogram(
            "vvcast_encode_seconds",
            "Encode + packetise + send per frame (time the sender spends between two frames it takes)",
            buckets=TIME_BUCKETS_S,
            registry=r,
        )
        self.m2p_seconds = Histogram(
            "vvcast_m2p_seconds",
            "Motion-to-photon latency: client shown time - client time of the pose rendered",
            buckets=M2P_BUCKETS_S,
            registry=r,
        )
        self.registration_error_degrees = Histogram(
            "vvcast_registration_error_degrees",
            "Angle between the rendered-for pose and the client's pose at the "
            "shown time (interpolated from the poses received)",
            buckets=ANGLE_BUCKETS_DEG,
            registry=r,
        )
        self.registration_error_meters = Histogram(
            "vvcast_registration_error_meters",
            "Distance between the rendered-for position and the client's position at the shown time",
            buckets=DISTANCE_BUCKETS_M,
            registry=r,
        )
        self.lookahead_seconds = Histogram(
            "vvcast_lookahead_seconds",
            "Look-ahead used per frame",
            buckets=M2P_BUCKETS_S,
            registry=r,
        )
        self.messages = Counter("vvcast_messages", "Client messages accepted, by type", ["type"], registry=r)
        self.bad_input = Counter("vvcast_bad_input", "Client messages refused, by error code", ["code"], registry=r)
        self.poses_received = Counter(
            "vvcast_poses_received",
            "Poses taken, by the way they came: 'websocket' or 'datachannel' (the unordered poses' channel)",
            ["via"],
            registry=r,
        )
        for via in ("websocket", "datachannel"):
            self.poses_received.labels(via)
        self.poses_late = Counter(
            "vvcast_poses_late",
            "Poses dropped because a newer one had come first (unordered data channel; not an error)",
            registry=r,
        )
        # the quality controllers' choices (server/stream/quality.py), one observation per session a second
        self.quality_changes = Counter(
            "vvcast_quality_changes",
            "Quality controller changes: 'down'/'up' = resolution scale or frame rate, 'bitrate' = bitrate only",
            ["kind"],
            registry=r,
        )
        self.stream_scale = Histogram(
            "vvcast_stream_scale", "Sessions' resolution scale, each second", buckets=SCALE_BUCKETS, registry=r
        )
        self.stream_fps = Histogram(
            "vvcast_stream_fps", "Sessions' target frame rate, each second", buckets=FPS_BUCKETS, registry=r
        )
        self.stream_bitrate_kbps = Histogram(
            "vvcast_stream_bitrate_kbps",
            "Sessions' target bitrate (kbit/s), each second",
            buckets=BITRATE_BUCKETS_KBPS,
            registry=r,
        )
        self.decoded_frames_bytes = Gauge(
            "vvcast_decoded_frames_bytes",
            "Bytes of the asset's decoded frames kept for all sessions (server/render/frame_cache.py; 0: none kept)",
            registry=r,
        )
        self.audio_frames_sent = Counter(
            "vvcast_audio_frames_sent",
            "20 ms audio frames sent (all sessions): 'sound' = the content's, 'silence' = before the first frame",
            ["content"],
            registry=r,
        )
        for content in ("sound", "silence"):
            self.audio_frames_sent.labels(content)
        self.audio_resyncs = Counter(
            "vvcast_audio_resyncs",
            "Times a session's sound jumped to where the frames' clock put it (beyond 15 ms for 100 ms, or 100 ms)",
            registry=r,
        )
        self.hardware = Info("vvcast_hardware", "GPU, render backend and H.264 encoder picked at start-up", registry=r)

    def set_hardware(self, info: Any) -> None:
        """Export a HardwareInfo (dataclass or mapping) as the Info metric; values become strings."""
        if hasattr(info, "as_labels"):
            data = info.as_labels()
        elif is_dataclass(info) and not isinstance(info, type):
            data = asdict(info)
        else:
            data = dict(info)
        self.hardware.info({k: "" if v is None else str(v) for k, v in data.items()})

    def watch_frame_cache(self, cache: Any) -> None:
        """Export a DecodedFrameCache's size (read at each scrape)."""
        self.decoded_frames_bytes.set_function(lambda: float(cache.bytes))

    def exposition(self) -> bytes:
        return generate_latest(self.registry)
