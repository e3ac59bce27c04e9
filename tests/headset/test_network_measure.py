"""What headset/network_faults.py's ``measure`` says of a replay's JSON after a blackout: when the frames and the
sound came back (the live conditions are tests/network and benchmarks/network.py)."""

from __future__ import annotations

from headset.network_faults import Condition, measure


def _data(frames_ms: list[float], marker_offsets: list[list[float]], resumes: list | None = None) -> dict:
    resumes = resumes or []
    frames = [{"shown_ms": t, "warmup": False, "m2p_ms": 50.0} for t in frames_ms]
    summary = {
        "window_ms": [0.0, 60_000.0],
        "window_s": 60.0,
        "fps": 30.0,
        "frames": len(frames),
        "frames_received_total": len(frames),
        "frames_rendered_total": len(frames),
        "m2p_ms": {"p50": 50.0, "p95": 60.0},
        "registration_error": {"angle_deg": {"mean": 1.0}},
        "audio": {
            "abs_offset_ms_p95": 30.0,
            "matched": len(marker_offsets),
            "marker_offsets": marker_offsets,
            "resumes": resumes,
        },
    }
    return {"summary": summary, "frames": frames}


def test_after_a_blackout_the_sounds_first_frame_and_first_marker_in_sync_say_when_it_is_back() -> None:
    blackout = (20_000.0, 23_000.0)
    markers = [[19_500.0, 5.0], [23_200.0, 180.0], [23_700.0, -60.0], [24_200.0, 12.0], [24_700.0, 3.0]]
    resumes = [[5_000.0, 12], [23_090.0, 152]]  # an earlier outage, then the blackout's
    out = measure(Condition("blackout", "", []), _data([19_990.0, 23_150.0, 23_180.0], markers, resumes), blackout)
    assert out["resume_ms"] == 150.0
    assert out["audio_resume_ms"] == 90.0
    assert out["audio_in_sync_ms"] == 1200.0  # the markers at +200 and +700 ms were heard, but out of step
    assert out["audio_abs_p95"] == 30.0 and out["audio_matched"] == 5


def test_sound_never_back_in_sync_is_none() -> None:
    out = measure(Condition("blackout", "", []), _data([23_150.0], [[23_500.0, 90.0]]), (20_000.0, 23_000.0))
    assert out["audio_resume_ms"] is None and out["audio_in_sync_ms"] is None
