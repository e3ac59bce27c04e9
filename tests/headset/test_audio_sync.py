"""The fake headset's ears (headset/audio_sync.py): the demo soundtrack's frames handed over as a receiver would,
their playout timeline, the markers found and matched with the shown frames of their content frames (the live
replays are test_audio_replay.py)."""

from __future__ import annotations

import av
import numpy as np

from headset.audio_sync import OUTPUT_SLACK_MS, AudioSync
from server.asset.markers import EVERY_FRAMES, soundtrack

FPS = 30.0
FRAMES = 60  # the demo's: four markers a loop


def _frames(pcm: np.ndarray, start_pts: int = 0) -> list[av.AudioFrame]:
    out = []
    for i in range(0, len(pcm), 960):
        frame = av.AudioFrame.from_ndarray(pcm[i : i + 960].reshape(1, -1), format="s16", layout="mono")
        frame.sample_rate, frame.pts = 48000, start_pts + i
        out.append(frame)
    return out


def _shown(loops: int, shown_at_ms, session: int = 0) -> list[tuple[int, float, int]]:
    """Every content frame of ``loops`` loops, content frame c of loop n shown at ``shown_at_ms(n, c)``."""
    return [(session, shown_at_ms(n, c), c) for n in range(loops) for c in range(FRAMES)]


def test_markers_in_sync_give_offsets_near_zero_and_no_drift() -> None:
    pcm = np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 3)  # three loops, 6 s
    sync = AudioSync()
    t0_ms = 1000.0  # the first frame is handed over then, and plays OUTPUT_SLACK_MS later
    for frame in _frames(pcm):
        sync.on_frame(0, frame, t0_ms + frame.pts / 48.0 - 5.0 * (frame.pts > 0))  # the others 5 ms early
    play0 = t0_ms + OUTPUT_SLACK_MS
    late_ms = 12.0  # the video shows each frame 12 ms after its sound plays: the sound is 12 ms early
    summary = sync.summary(_shown(3, lambda n, c: play0 + (n * FRAMES + c) * 1000 / FPS + late_ms))
    assert summary["received"] == len(pcm) // 960 and summary["gaps"] == 0
    assert summary["markers"] == 3 * FRAMES // EVERY_FRAMES == summary["matched"]
    assert abs(summary["offset_ms_p50"] + late_ms) < 3 and abs(summary["abs_offset_ms_p95"] - late_ms) < 3
    assert abs(summary["drift_ms"]) < 1


def test_a_late_hand_over_re_anchors_and_drift_is_seen() -> None:
    pcm = np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 4)
    sync = AudioSync()
    stall_pts = 2 * 96000  # after two loops the receiver hands frames over 60 ms late (a stall): a gap
    for frame in _frames(pcm):
        late = 60.0 if frame.pts >= stall_pts else 0.0
        sync.on_frame(0, frame, 1000.0 + frame.pts / 48.0 + late)
    assert sync.gaps == 1
    play0 = 1000.0 + OUTPUT_SLACK_MS
    summary = sync.summary(_shown(4, lambda n, c: play0 + (n * FRAMES + c) * 1000 / FPS))
    assert summary["matched"] == 16
    # the second half plays 60 ms later than the first (re-anchored with the slack again): the drift
    assert abs(summary["drift_ms"] - 60.0) < 3


def test_markers_far_from_any_showing_are_not_matched_nor_before_the_warm_up() -> None:
    pcm = soundtrack(FRAMES, FPS).samples[:, 0]
    sync = AudioSync()
    for frame in _frames(pcm):
        sync.on_frame(0, frame, 1000.0 + frame.pts / 48.0)
    assert sync.summary(_shown(1, lambda n, c: 1000.0 + c * 1000 / FPS + 400.0))["matched"] == 0
    assert sync.summary(_shown(1, lambda n, c: 1000.0 + c * 1000 / FPS), since_ms=1600.0)["matched"] == 2
    assert sync.summary([(1, 1000.0, 0)])["matched"] == 0  # another session's frames


def test_a_marker_frame_the_stream_skipped_is_placed_between_its_neighbours() -> None:
    pcm = np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 2)
    sync = AudioSync()
    for frame in _frames(pcm):
        sync.on_frame(0, frame, 1000.0 + frame.pts / 48.0)
    play0 = 1000.0 + OUTPUT_SLACK_MS
    every_other = [s for s in _shown(2, lambda n, c: play0 + (n * FRAMES + c) * 1000 / FPS) if s[2] % 2 == 0]
    summary = sync.summary(every_other)  # frames 15 and 45 never shown: a 15 fps stream of 30 fps content
    assert summary["matched"] == 8 and abs(summary["offset_ms_p50"]) < 3 and summary["abs_offset_ms_p95"] < 3
    far = [s for s in every_other if not 10 < s[2] < 20]  # frame 15's neighbours too far apart: not placed
    assert sync.summary(far)["matched"] == 6


def test_the_sound_is_in_the_text_summary_and_the_report(tmp_path) -> None:
    from test_report_units import _run

    from headset.report.page import write_report
    from headset.report.runs import run_from_json
    from headset.summary import format_summary

    data = _run()
    pcm = np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 3)
    sync = AudioSync()
    for frame in _frames(pcm):
        sync.on_frame(0, frame, 1000.0 + frame.pts / 48.0)
    play0 = 1000.0 + OUTPUT_SLACK_MS
    data["summary"]["audio"] = sync.summary(_shown(3, lambda n, c: play0 + (n * FRAMES + c) * 1000 / FPS - 30.0))
    for key in ("frames_without_metadata", "frames_out_of_order", "frames_untagged", "frames_measured"):
        data["summary"].setdefault(key, 0)  # the report's test run has none of these
    screen = format_summary(data["summary"])
    assert "sound: 300 frames (0 gaps), markers 12 of 12 matched: offset p50 3" in screen, screen
    page = write_report([run_from_json(data)], tmp_path / "r.html").read_text()
    assert "sound - picture offset p50" in page and "sound - picture |offset| p95" in page


def test_a_grown_buffer_shrinks_when_nine_frames_in_ten_come_early() -> None:
    """Frames handed over 15 ms before the slack needs, one in ten only 2 ms before: the timeline moves sooner
    by what nine in ten had to spare (a player that waited for every frame of a second to be early never would)."""
    pcm = np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 2)
    sync = AudioSync()
    frames = _frames(pcm)
    sync.on_frame(0, frames[0], 1000.0)  # the anchor: plays at 1000 + slack
    for i, frame in enumerate(frames[1:], start=1):
        early_ms = 2.0 if i % 10 == 0 else 15.0
        sync.on_frame(0, frame, 1000.0 + frame.pts / 48.0 - early_ms)
    assert sync.catch_ups >= 1 and sync.gaps == 0
    play_ms, _ = sync._anchor[0]
    assert 1000.0 + OUTPUT_SLACK_MS - 15.0 - 1.0 <= play_ms <= 1000.0 + OUTPUT_SLACK_MS - 15.0 + 2.0 + 1.0


def test_opus_delay_is_what_aiortcs_own_codec_adds() -> None:
    """OPUS_DELAY_MS (part of what the headset tells the server) against the markers of the demo's soundtrack put
    through aiortc's Opus encoder and decoder, timed by the decoded frames' own timestamps."""
    import fractions

    from aiortc.codecs import get_decoder, get_encoder
    from aiortc.jitterbuffer import JitterFrame
    from aiortc.rtcrtpparameters import RTCRtpCodecParameters

    from headset.audio_sync import OPUS_DELAY_MS
    from server.asset.markers import MarkerDetector

    codec = RTCRtpCodecParameters(mimeType="audio/opus", clockRate=48000, channels=2, payloadType=96)
    encoder, decoder = get_encoder(codec), get_decoder(codec)
    heard_in, heard_out = MarkerDetector(48000), MarkerDetector(48000)
    sent, got = [], []
    for frame in _frames(np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 2)):
        sent += heard_in.feed(frame.to_ndarray().reshape(-1), frame.pts / 48000)
        frame.time_base = fractions.Fraction(1, 48000)
        payloads, timestamp = encoder.encode(frame)
        for payload in payloads:
            for out in decoder.decode(JitterFrame(data=payload, timestamp=timestamp)):
                got += heard_out.feed(out.to_ndarray().reshape(-1, len(out.layout.channels))[:, 0], out.pts / 48000)
    assert len(sent) == len(got) == 2 * FRAMES // EVERY_FRAMES
    delays_ms = [(o.t_s - i.t_s) * 1000.0 for i, o in zip(sent, got, strict=True)]
    assert abs(float(np.median(delays_ms)) - OPUS_DELAY_MS) < 1.0


def test_an_outage_is_a_resume_and_a_loss_is_not() -> None:
    pcm = np.concatenate([soundtrack(FRAMES, FPS).samples[:, 0]] * 4)
    sync = AudioSync()
    for i, frame in enumerate(_frames(pcm)):
        if i == 20 or 100 <= i < 150:  # one frame lost, then a second's outage
            continue
        sync.on_frame(0, frame, 1000.0 + frame.pts / 48.0)
    assert sync.lost_frames == 51
    assert sync.resumes == [(1000.0 + 150 * 20.0, 50)]
