"""The fake headset: ``vvcast replay`` plays a recorded trace against a server through the protocol
(server.protocol) only, and measures M2P and registration error per shown frame (docs/replay.md).

- trace_clock: the client clock and the trace's time on it; which samples are sent;
- records: per shown frame, the server's metadata joined with the trace's truth;
- registration: the error of one frame and the summary of many;
- summary: the run's summary and its text form;
- client: the WebSocket + WebRTC client that runs one replay;
- cli: ``vvcast replay``."""

from headset.client import ReplayConfig, ReplayError, ReplayResult, ReplaySession, ws_url
from headset.records import FrameRecord, ShownFrame, build_records
from headset.summary import format_summary, summarize
from headset.trace_clock import TraceClock, client_clock_ms, pose_schedule

__all__ = [
    "FrameRecord",
    "ReplayConfig",
    "ReplayError",
    "ReplayResult",
    "ReplaySession",
    "ShownFrame",
    "TraceClock",
    "build_records",
    "client_clock_ms",
    "format_summary",
    "pose_schedule",
    "summarize",
    "ws_url",
]
