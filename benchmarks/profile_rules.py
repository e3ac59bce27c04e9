"""Which stage of the server a sampled stack belongs to (benchmarks/profile_stages.py's classification).

A py-spy ``--format raw`` line is one collapsed stack, root first, frames joined by ``;``, then a space and the
number of samples: ``process 12:"python -m server.cli serve";thread (13): MainThread;<module> (vvcast:6);...;
Session.protect (pylibsrtp/__init__.py:180) 7``. Python frames read ``function (file:line)``, native ones (py-spy
``--native``) ``symbol (library)`` or ``0x7f... (library)``.

:func:`classify` walks a stack from its leaf towards its root and gives the stage of the first frame that names
one: the innermost frame that says what the work is wins (an SRTP ``protect`` called from the RTP sender is SRTP,
the sender's own code is packetisation). Only when no frame names a stage do the generic frames of the event loop,
the thread pools and ``threading`` make it the event loop's overhead (a render thread's job caught in the pool's own
frame is the render's, by the thread's name); a stack with neither is "other". Stacks whose leaf waits (a queue, a
lock, epoll, a pool's worker loop in its queue's C ``get``) are "waiting": py-spy leaves idle threads out unless
``--idle``, but a thread that is waking (or, with ``--native``, blocked in C) is sampled as running, so the tally
drops these.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

POSE = "pose handling"
PREDICTION = "prediction"
SCHEDULING = "frame planning and tick"
CONTENT = "content decode"
RENDER = "render"
READBACK = "read-back and conversion"
ENCODE = "encode"
PACKETISATION = "packetisation (RTP/RTCP)"
SRTP = "SRTP"
DTLS = "DTLS"
SCTP = "SCTP (data channel)"
ICE = "ICE and UDP sockets"
AUDIO = "audio"
STATS = "stats and metrics"
WEB = "web and signalling"
HANDOFF = "thread hand-offs"
EVENT_LOOP = "event loop overhead"
OTHER = "other"
WAITING = "waiting"

#: every stage in the order the tables print them
STAGES: tuple[str, ...] = (
    POSE,
    PREDICTION,
    SCHEDULING,
    CONTENT,
    RENDER,
    READBACK,
    ENCODE,
    PACKETISATION,
    SRTP,
    DTLS,
    SCTP,
    ICE,
    AUDIO,
    STATS,
    WEB,
    HANDOFF,
    EVENT_LOOP,
    OTHER,
)

# (stage, pattern) tried in this order against each frame, leaf first; the first match names the stage. Specific
# function names come before the module that holds them (the audio level is computed in aiortc/rtp.py, the stats
# walk ends in aioice), conversion before the encoder that calls it.
_RULES: tuple[tuple[str, str], ...] = (
    # a job given to a pool thread and its result given back to the loop (the queue's put, the loop's self-pipe)
    (HANDOFF, r"ThreadPoolExecutor\.submit|call_soon_threadsafe|_write_to_self|_chain_future|Future\.set_result"),
    (STATS, r"getStats|_get_stats|get_statistics|prometheus_client/|server/session/(statistics|metrics)\.py"),
    (STATS, r"server/stream/(session_quality|quality|bitrate)\.py|_stats_loop|server/web/metrics"),
    (AUDIO, r"compute_audio_level|aiortc/codecs/(opus|g711)|server/stream/audio_track|server/session/audio\.py"),
    (AUDIO, r"\(libopus"),
    (READBACK, r"glReadPixels|server/render/(framebuffer|yuv420|yuv_pass)\.py|from_ndarray|to_ndarray|reformat"),
    (READBACK, r"\(libswscale|sws_scale"),
    (
        ENCODE,
        r"aiortc/codecs/|server/rtc/encoders\.py|server/stream/(encoder_tuning|hwaccel)\.py|[ (/]av/|CodecContext",
    ),
    (ENCODE, r"\((libvpx|libx264|libav(codec|util))|vpx_codec|x264_|_next_encoded_frame"),
    (SRTP, r"pylibsrtp|\(libsrtp|srtp_"),
    (SCTP, r"aiortc/rtcsctptransport\.py|aiortc/rtcdatachannel\.py"),
    (DTLS, r"aiortc/rtcdtlstransport\.py|OpenSSL/|cryptography/|\((libssl|libcrypto)|server/(stream|rtc)/dtls"),
    (PACKETISATION, r"aiortc/(rtp|rtcp|rtcrtpsender|rtcrtpreceiver|jitterbuffer|rate)\.py|aiortc/codecs/.*packetize"),
    (PACKETISATION, r"server/stream/(keyframe_throttle|retransmit_limit)\.py|server/rtc/sender\.py"),
    (ICE, r"aioice/|_SelectorDatagramTransport"),
    (PREDICTION, r"predictor/|server/session/(lookahead|predictor_choice)\.py|filterpy/|statsmodels/"),
    (POSE, r"server/session/(pose_channel|handlers|pose_history|pose_phase|rate_limit|clock)\.py"),
    (POSE, r"FramePlanner\.on_pose|server/protocol/|Session\.handle|datachannel_opened"),
    (CONTENT, r"server/asset/|server/render/(playback|frame_cache)\.py|DracoPy|\(libdraco|PIL/"),
    (RENDER, r"pyrender/|OpenGL/|server/render/|\bgl[A-Z]\w*|\begl[A-Z]\w*|\((libGL|libEGL|libgallium|.*mesa)"),
    (SCHEDULING, r"server/stream/(video_track|foveated_stream)\.py|server/session/(planner|viewport|views)\.py"),
    (SCHEDULING, r"Session\.(render_frame|frame_sent)|server/session/(outbox|release)\.py"),
    (WEB, r"aiohttp/|server/web/|multidict/|yarl/"),
)
_FALLBACK: tuple[tuple[str, str], ...] = (
    (EVENT_LOOP, r"asyncio/|selectors\.py|_asynciomodule|concurrent/futures/|threading\.py|queue\.py|pyee/"),
)
# a pool's worker loop as the leaf is its thread blocked in (or waking from) the queue's C ``get``
_WAIT_LEAF = re.compile(
    r"PyThread_acquire_lock|pthread_cond_(timed)?wait|epoll_wait|select_epoll_poll|EpollSelector\.select"
    r"|_queue_SimpleQueue_get|Condition\.wait|Event\.wait|sem_(timed)?wait|__futex|nanosleep|clock_nanosleep"
    r"|^_worker \(concurrent/futures/thread\.py"
)
# the threads the server names, for a job whose leaf is the pool's own call of it (a C callable, or the
# sample caught between the pool's frame and the job's)
_THREAD_RULES: tuple[tuple[str, str], ...] = (
    # a job given to a pool thread and its result given back to the loop (the queue's put, the loop's self-pipe)
    (HANDOFF, r"ThreadPoolExecutor\.submit|call_soon_threadsafe|_write_to_self|_chain_future|Future\.set_result"),
    (RENDER, r"^vvcast-render"),
    (CONTENT, r"^vvcast-volumetric-decode"),
)
_POOL_LEAF = re.compile(r"^_WorkItem\.run \(concurrent/futures/thread\.py")
_COMPILED = tuple((stage, re.compile(p)) for stage, p in _RULES)
_COMPILED_FALLBACK = tuple((stage, re.compile(p)) for stage, p in _FALLBACK)
_COMPILED_THREADS = tuple((stage, re.compile(p)) for stage, p in _THREAD_RULES)


@dataclass(frozen=True)
class Stack:
    """One collapsed stack of a raw py-spy profile: its frames (root first, without the process and thread
    frames), the thread it was sampled on and how many samples it got."""

    frames: tuple[str, ...]
    count: int
    thread_id: int | None = None
    thread_name: str = ""
    process: str = ""


_UNRESOLVED = re.compile(r"^0x[0-9a-fA-F]+ \(")
_LOCATION = re.compile(r"\(([^():]+\.py):(\d+)\)$")
# a Python leaf at a line that calls one of these is in that C call: the picture's copy or conversion
_CONVERSION_CALL = re.compile(r"from_ndarray|to_ndarray|ascontiguousarray|frombuffer|\.reformat\(|\.tobytes\(")

#: (file as py-spy shortens it, line number) -> that line's text ("" when unknown)
SourceLine = Callable[[str, int], str]


def _leaf_waits(frames: Sequence[str]) -> bool:
    """The innermost frame with a name (native frames py-spy could not name, libc's futex calls, are skipped)
    blocks."""
    named = [f for f in frames if not _UNRESOLVED.match(f)]
    return bool(named) and bool(_WAIT_LEAF.search(named[-1]))


def classify(frames: Sequence[str], thread_name: str = "", source: SourceLine | None = None) -> str:
    """The stage of one stack (frames root first) sampled on ``thread_name``: "waiting" when the leaf blocks;
    read-back and conversion when the leaf is a Python line (read with ``source``) that calls a conversion in C
    (py-spy shows no frame for a C function called from Python); else the first frame from the leaf that a rule
    names; else, when the leaf is a pool running its job, the stage of the server's thread by its name; else the
    event loop's overhead when a generic frame of the loop or a pool is there; else "other"."""
    if _leaf_waits(frames):
        return WAITING
    if source is not None and frames and (where := _LOCATION.search(frames[-1])):
        if _CONVERSION_CALL.search(source(where.group(1), int(where.group(2)))):
            return READBACK
    for frame in reversed(frames):
        for stage, pattern in _COMPILED:
            if pattern.search(frame):
                return stage
    if frames and _POOL_LEAF.search(frames[-1]):
        for stage, pattern in _COMPILED_THREADS:
            if pattern.search(thread_name):
                return stage
    for frame in reversed(frames):
        for stage, pattern in _COMPILED_FALLBACK:
            if pattern.search(frame):
                return stage
    return OTHER


_THREAD = re.compile(r"^thread \((0x[0-9a-fA-F]+|\d+)\)(?::\s*(.*))?$")


def parse_collapsed(text: str) -> list[Stack]:
    """Every stack of a py-spy ``--format raw`` file, its process the innermost process frame; lines without a
    trailing sample count are an error naming the line."""
    stacks: list[Stack] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        head, _, count = line.rpartition(" ")
        if not head or not count.isdigit():
            raise ValueError(f"line {number}: no sample count at its end: {line[:80]!r}")
        frames = head.split(";")
        process, thread_id, thread_name = "", None, ""
        while frames and frames[0].startswith("process "):  # --subprocesses nests a child under its parent
            process = frames.pop(0)
        if frames and (m := _THREAD.match(frames[0])):
            frames.pop(0)
            thread_id = int(m.group(1), 0)
            thread_name = m.group(2) or ""
        stacks.append(Stack(tuple(frames), int(count), thread_id, thread_name, process))
    return stacks


def tally(stacks: Iterable[Stack], source: SourceLine | None = None) -> Counter[str]:
    """Samples by stage ("waiting" kept apart, for the caller to drop)."""
    counts: Counter[str] = Counter()
    for s in stacks:
        counts[classify(s.frames, s.thread_name, source)] += s.count
    return counts
