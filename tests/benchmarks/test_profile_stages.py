"""The profile benchmark's classification (benchmarks/profile_rules.py) on hand-written py-spy raw lines, shaped as
py-spy 0.4 writes them with ``--threads --subprocesses`` (and one with ``--native`` frames)."""

# the raw lines are py-spy's, one stack a line, as long as py-spy writes them
# ruff: noqa: E501
from __future__ import annotations

import pytest

from benchmarks.profile_rules import (
    DTLS,
    ENCODE,
    EVENT_LOOP,
    HANDOFF,
    OTHER,
    PACKETISATION,
    POSE,
    PREDICTION,
    READBACK,
    RENDER,
    SCTP,
    SRTP,
    STATS,
    WAITING,
    classify,
    parse_collapsed,
    tally,
)

PROC = 'process 101:"/work/main/.venv/bin/python .venv/bin/vvcast serve --no-adapt"'
LOOP = (
    "<module> (vvcast:6);main (server/cli.py:76);run (asyncio/runners.py:190);"
    "BaseEventLoop.run_forever (asyncio/base_events.py:607);BaseEventLoop._run_once (asyncio/base_events.py:1922);"
    "Handle._run (asyncio/events.py:80)"
)
POOL = (
    "Thread._bootstrap (threading.py:1002);Thread._bootstrap_inner (threading.py:1045);Thread.run (threading.py:982);"
    "_worker (concurrent/futures/thread.py:83);_WorkItem.run (concurrent/futures/thread.py:58)"
)

RAW = f"""\
{PROC};thread (101): MainThread;{LOOP};RTCRtpSender._run_rtp (aiortc/rtcrtpsender.py:580);RTCDtlsTransport._send_rtp (aiortc/rtcdtlstransport.py:781);Session.protect (pylibsrtp/__init__.py:180) 7
{PROC};thread (101): MainThread;{LOOP};RTCRtpSender._run_rtp (aiortc/rtcrtpsender.py:579);RtpPacket.serialize (aiortc/rtp.py:778) 5
{PROC};thread (101): MainThread;{LOOP};RTCRtpSender._run_rtp (aiortc/rtcrtpsender.py:524);RTCRtpSender._next_encoded_frame (aiortc/rtcrtpsender.py:430);BaseEventLoop.run_in_executor (asyncio/base_events.py:829);ThreadPoolExecutor.submit (concurrent/futures/thread.py:175) 4
{PROC};thread (101): MainThread;{LOOP};Session.datachannel_opened.<locals>._message (server/session/session.py:224);Session.handle (server/session/session.py:168);on_pose (server/session/handlers.py:30);FramePlanner.on_pose (server/session/planner.py:174);KalmanPredictor.update (predictor/kalman.py:233) 3
{PROC};thread (101): MainThread;{LOOP};Session.datachannel_opened.<locals>._message (server/session/session.py:224);Session.handle (server/session/session.py:166);parse_client_message (server/protocol/client_messages.py:385);loads (json/__init__.py:346) 2
{PROC};thread (101): MainThread;{LOOP};RTCDtlsTransport.__run (aiortc/rtcdtlstransport.py:639);RTCDtlsTransport._recv_next (aiortc/rtcdtlstransport.py:735);RTCSctpTransport._handle_data (aiortc/rtcsctptransport.py:996);RTCSctpTransport._send_sack (aiortc/rtcsctptransport.py:1663) 2
{PROC};thread (101): MainThread;{LOOP};RTCDtlsTransport.__run (aiortc/rtcdtlstransport.py:639);RTCDtlsTransport._recv_next (aiortc/rtcdtlstransport.py:723);Connection.bio_write (OpenSSL/SSL.py:2426) 2
{PROC};thread (101): MainThread;{LOOP};Session._stats_loop (server/session/session.py:312);SessionStatistics.update_bitrate (server/session/statistics.py:59);RTCRtpSender.getStats (aiortc/rtcrtpsender.py:268);Connection.get_statistics (aioice/ice.py:601) 1
{PROC};thread (101): MainThread;<module> (vvcast:6);main (server/cli.py:76);run (asyncio/runners.py:190);BaseEventLoop.run_forever (asyncio/base_events.py:607);BaseEventLoop._run_once (asyncio/base_events.py:1884);EpollSelector.select (selectors.py:468) 9
{PROC};thread (102): asyncio_0;{POOL};TunedVp8Encoder.encode (server/rtc/encoders.py:109);Vp8Encoder.encode (aiortc/codecs/vpx.py:230);encode (context.c:11825) 11
{PROC};thread (102): asyncio_0;{POOL};TunedVp8Encoder.encode (server/rtc/encoders.py:109);Vp8Encoder.encode (aiortc/codecs/vpx.py:214);VideoFrame.reformat (frame.c:4410) 6
{PROC};thread (102): asyncio_0;Thread._bootstrap (threading.py:1002);Thread._bootstrap_inner (threading.py:1045);Thread.run (threading.py:982);_worker (concurrent/futures/thread.py:81) 8
{PROC};thread (103): vvcast-render-db4e7fb7_0;{POOL};RenderWorker._render (server/render/worker.py:182);Renderer.render (server/render/renderer.py:252);Framebuffer.read_rgb (server/render/framebuffer.py:43);glReadPixels (OpenGL/GL/images.py:387) 14
{PROC};thread (103): vvcast-render-db4e7fb7_0;{POOL};RenderWorker._render (server/render/worker.py:182);Renderer.render (server/render/renderer.py:250);Renderer._draw (server/render/renderer.py:361);GpuMesh.draw (server/render/gpu_mesh.py:80) 6
{PROC};thread (103): vvcast-render-db4e7fb7_0;{POOL} 3
{PROC};thread (103): vvcast-render-db4e7fb7_0;{POOL};Future.set_result (concurrent/futures/_base.py:549);Future._invoke_callbacks (concurrent/futures/_base.py:340);BaseEventLoop.call_soon_threadsafe (asyncio/base_events.py:812) 4
{PROC};thread (104): asyncio_1;0x7f35983278ec (libc.so.6);thread_run (libpython3.11.so.1.0);{POOL};Vp8Encoder.encode (aiortc/codecs/vpx.py:230);vpx_codec_encode (libvpx.so.7) 3
{PROC};thread (104): asyncio_1;0x7f35983278ec (libc.so.6);thread_run (libpython3.11.so.1.0);_worker (concurrent/futures/thread.py:81);_queue_SimpleQueue_get (_queuemodule.c.h:177);PyThread_acquire_lock_timed (libpython3.11.so.1.0);pthread_cond_timedwait (libc.so.6);0x7f35982a3f16 (libc.so.6) 20
{PROC};thread (101): MainThread;mystery (somewhere.py:1) 1
"""


def test_parse_reads_threads_counts_and_frames() -> None:
    stacks = parse_collapsed(RAW)
    assert len(stacks) == 19
    first = stacks[0]
    assert (first.thread_id, first.thread_name, first.count) == (101, "MainThread", 7)
    assert first.process.startswith("process 101:")
    assert first.frames[0] == "<module> (vvcast:6)" and first.frames[-1].startswith("Session.protect")
    render = stacks[12]
    assert render.thread_name == "vvcast-render-db4e7fb7_0" and render.count == 14


@pytest.mark.parametrize(
    ("line", "stage"),
    [
        (0, SRTP),  # the innermost frame that names a stage wins over the RTP sender and DTLS around it
        (1, PACKETISATION),
        (2, HANDOFF),  # handing the frame to the encoder's pool
        (3, PREDICTION),  # the predictor's update inside pose handling is prediction
        (4, POSE),  # JSON parsing of a client message is pose handling (json names no stage)
        (5, SCTP),  # SCTP inside DTLS's receive loop is SCTP
        (6, DTLS),
        (7, STATS),  # the stats walk ends in aioice, but it is the stats loop's
        (8, WAITING),  # the loop blocked in epoll
        (9, ENCODE),
        (10, READBACK),  # the encoder's own RGB -> YUV conversion is conversion
        (11, WAITING),  # a pool's worker loop as leaf: its queue's C get
        (12, READBACK),
        (13, RENDER),
        (14, RENDER),  # a render thread caught in the pool's call of its job: the thread's name decides
        (15, HANDOFF),  # handing the result back to the loop
        (16, ENCODE),  # native frames: libvpx
        (17, WAITING),  # native frames: blocked on the queue's lock, under libc's frames py-spy could not name
        (18, OTHER),
    ],
)
def test_classify(line: int, stage: str) -> None:
    s = parse_collapsed(RAW)[line]
    assert classify(s.frames, s.thread_name) == stage


def test_a_python_leaf_in_a_c_conversion_call_is_read_back() -> None:
    """py-spy shows no frame for a C function called from Python: the leaf's own line says what it calls."""
    frames = [*POOL.split(";"), "RenderWorker._render (server/render/worker.py:185)"]
    lines = {("server/render/worker.py", 185): '    frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")'}

    def source(path: str, line: int) -> str:
        return lines.get((path, line), "")

    assert classify(frames, "vvcast-render-1_0", source) == READBACK
    assert classify(frames, "vvcast-render-1_0") == RENDER  # without the source: the file's stage
    lines[("server/render/worker.py", 185)] = "    rgb = renderer.render(job.pose, job.view)"
    assert classify(frames, "vvcast-render-1_0", source) == RENDER


def test_pool_leaf_on_an_unnamed_thread_is_the_loops_overhead() -> None:
    assert classify(POOL.split(";"), "asyncio_0") == EVENT_LOOP


def test_tally_sums_samples_by_stage() -> None:
    counts = tally(parse_collapsed(RAW))
    assert counts[WAITING] == 9 + 8 + 20
    assert counts[ENCODE] == 11 + 3
    assert counts[HANDOFF] == 4 + 4
    assert counts[READBACK] == 6 + 14
    assert counts[RENDER] == 6 + 3
    assert sum(counts.values()) == sum(s.count for s in parse_collapsed(RAW))


def test_a_worker_process_nested_under_its_parent_keeps_its_thread() -> None:
    worker = 'process 105:"/work/main/.venv/bin/python -m server.cli serve --port 0 --processes 1"'
    (s,) = parse_collapsed(f"{PROC};{worker};thread (106): vvcast-render-1_0;{POOL};glFinish (OpenGL/platform.py:1) 4")
    assert (s.process, s.thread_id, s.count) == (worker, 106, 4)
    assert s.frames[0].startswith("Thread._bootstrap") and classify(s.frames, s.thread_name) == RENDER


def test_a_line_without_a_count_is_one_clear_error() -> None:
    with pytest.raises(ValueError, match=r"line 2: no sample count"):
        parse_collapsed("MainThread;a (b.py:1) 3\nMainThread;a (b.py:1)\n")
