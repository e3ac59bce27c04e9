"""A capture's sound (server/asset/audio.py): ``vvcast assets import --audio`` from each kind of file a capture
brings (made here with PyAV), the length rule and its refusals, bad files, ``vvcast assets check``, and the
demo's soundtrack of markers (server/asset/markers.py)."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pytest

import assets
from assets.demo import AUDIO_NAME, FPS, FRAME_COUNT, VIDEO_NAME
from assets.export import demo_frames, export
from server.asset import AssetError, load
from server.asset.audio import AudioFit, Pcm, check_audio, decode, write_opus
from server.asset.importer import ImportOptions, import_sequence
from server.asset.markers import EVERY_FRAMES, PITCHES_HZ, MarkerDetector
from server.cli import main

N_FRAMES, FPS_IMPORT = 4, 10.0  # 0.4 s of frames; one frame is 0.1 s
TONE_HZ = 440.0


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("frames") / "ply-colour"
    export("ply-colour", root, demo_frames(N_FRAMES))
    return root


def write_sound(path: Path, codec: str, seconds: float, channels: int = 2, rate: int = 44100, video: bool = False):
    """A 440 Hz tone of ``seconds`` in ``path`` through PyAV (``video``: in an MP4 with a video stream too)."""
    layout = "mono" if channels == 1 else "stereo"
    with av.open(str(path), "w") as out:
        if video:
            vs = out.add_stream("libx264", rate=10)
            vs.width, vs.height, vs.pix_fmt = 64, 64, "yuv420p"
        stream = out.add_stream(codec, rate=rate, layout=layout)
        fmt = stream.codec_context.codec.audio_formats[0].name
        n = int(round(seconds * rate))
        t = np.arange(n) / rate
        tone = (0.4 * np.sin(2 * np.pi * TONE_HZ * t)).astype(np.float32)
        step = stream.codec_context.frame_size or 1024
        for start in range(0, n, step):
            chunk = np.repeat(tone[start : start + step, None], channels, axis=1)
            frame = _frame(chunk, fmt, layout)
            frame.sample_rate, frame.pts = rate, start
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
        if video:
            for i in range(int(seconds * 10)):
                picture = av.VideoFrame.from_ndarray(np.full((64, 64, 3), 9 * i, np.uint8), format="rgb24")
                picture.pts = i
                out.mux(vs.encode(picture))
            out.mux(vs.encode(None))


def _frame(chunk: np.ndarray, fmt: str, layout: str) -> av.AudioFrame:
    planar = fmt.endswith("p")
    kind = {"s16": np.int16, "s32": np.int32, "flt": np.float32, "fltp": np.float32}[fmt.rstrip("p")]
    data = chunk if kind == np.float32 else np.round(chunk * np.iinfo(kind).max).astype(kind)
    data = np.ascontiguousarray(data.T if planar else data.reshape(1, -1)).astype(kind)
    return av.AudioFrame.from_ndarray(data, format=fmt, layout=layout)


def _peak_hz(samples: np.ndarray, rate: int) -> float:
    spectrum = np.abs(np.fft.rfft(samples[:, 0].astype(np.float64)))
    return float(np.fft.rfftfreq(len(samples), 1 / rate)[np.argmax(spectrum)])


SOURCES = {
    "wav": ("sound.wav", "pcm_s16le", False),
    "flac": ("sound.flac", "flac", False),
    "mp3": ("sound.mp3", "libmp3lame", False),
    "aac": ("sound.m4a", "aac", False),
    "opus": ("sound.opus", "libopus", False),
    "mp4": ("capture.mp4", "aac", True),
}


@pytest.mark.parametrize("kind", list(SOURCES))
def test_each_kind_of_sound_is_imported(kind: str, frames_dir: Path, tmp_path: Path, capsys) -> None:
    name, codec, video = SOURCES[kind]
    rate = 48000 if codec == "libopus" else 44100
    write_sound(tmp_path / name, codec, N_FRAMES / FPS_IMPORT, rate=rate, video=video)
    out = tmp_path / "out"
    args = ["assets", "import", str(frames_dir), "--out", str(out), "--fps", str(FPS_IMPORT), "--audio"]
    assert main([*args, str(tmp_path / name), "--workers", "1"]) == 0
    assert "audio: " in capsys.readouterr().out
    entry = json.loads((out / "manifest.json").read_text())["audio"]
    assert entry["codec"] == "opus" and entry["sample_rate"] == 48000 and entry["channels"] == 2
    assert abs(entry["duration_s"] - N_FRAMES / FPS_IMPORT) <= 1 / FPS_IMPORT
    track = load(out).audio
    pcm = check_audio(track)
    assert pcm.samples.shape[1] == 2 and abs(_peak_hz(pcm.samples, 48000) - TONE_HZ) < 5
    assert main(["assets", "check", str(out)]) == 0
    assert "s of 2-channel Opus sound" in capsys.readouterr().out


def test_mono_stays_mono(frames_dir: Path, tmp_path: Path) -> None:
    write_sound(tmp_path / "mono.wav", "pcm_s16le", 0.4, channels=1)
    import_sequence(frames_dir, tmp_path / "out", ImportOptions(fps=FPS_IMPORT, audio=tmp_path / "mono.wav"))
    assert load(tmp_path / "out").audio.channels == 1


def test_length_within_one_frame_is_kept_beyond_it_refused(frames_dir: Path, tmp_path: Path) -> None:
    for seconds in (0.35, 0.45):  # half a frame short, half a frame long: kept as they are
        write_sound(tmp_path / "near.wav", "pcm_s16le", seconds)
        out = tmp_path / f"near-{seconds}"
        import_sequence(frames_dir, out, ImportOptions(fps=FPS_IMPORT, audio=tmp_path / "near.wav"))
        assert abs(load(out).audio.duration_s - seconds) < 1e-3
    write_sound(tmp_path / "long.wav", "pcm_s16le", 0.7)
    with pytest.raises(AssetError) as info:
        import_sequence(frames_dir, tmp_path / "refused", ImportOptions(fps=FPS_IMPORT, audio=tmp_path / "long.wav"))
    message = str(info.value)
    assert "long.wav" in message and "0.700 s" in message and "0.400 s" in message and "--audio-trim" in message
    assert not (tmp_path / "refused").exists()


@pytest.mark.parametrize(
    ("seconds", "fitting", "expect_s"),
    [(0.7, AudioFit(trim=True), 0.4), (0.7, AudioFit(offset_ms=300), 0.4), (0.2, AudioFit(offset_ms=-200), 0.4)],
)
def test_offset_and_trim_fit_the_sound(frames_dir: Path, tmp_path: Path, seconds, fitting, expect_s) -> None:
    write_sound(tmp_path / "s.wav", "pcm_s16le", seconds)
    opts = ImportOptions(fps=FPS_IMPORT, audio=tmp_path / "s.wav", audio_fit=fitting)
    import_sequence(frames_dir, tmp_path / "out", opts)
    pcm = check_audio(load(tmp_path / "out").audio)
    assert abs(pcm.duration_s - expect_s) < 1e-3
    if fitting.offset_ms < 0:  # the silence put before the sound
        assert np.abs(pcm.samples[: int(0.15 * 48000)]).max() < 300
        assert np.abs(pcm.samples[int(0.25 * 48000) :]).max() > 5000


def test_cli_offset_and_trim(frames_dir: Path, tmp_path: Path, capsys) -> None:
    write_sound(tmp_path / "long.wav", "pcm_s16le", 0.9)
    args = ["assets", "import", str(frames_dir), "--fps", "10", "--audio", str(tmp_path / "long.wav")]
    assert main([*args, "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vvcast assets import: error:") and "0.900 s" in err and len(err.splitlines()) == 1
    assert main([*args, "--out", str(tmp_path / "b"), "--audio-offset-ms", "500"]) == 0
    assert main([*args, "--out", str(tmp_path / "c"), "--audio-trim", "-q"]) == 0
    assert abs(load(tmp_path / "c").audio.duration_s - 0.4) < 1e-3


def test_bad_sound_files_are_one_line_naming_the_file(frames_dir: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "notes.wav").write_text("not a sound\n")
    with av.open(str(tmp_path / "silent.mp4"), "w") as out:  # a video with no audio stream
        vs = out.add_stream("libx264", rate=10)
        vs.width, vs.height, vs.pix_fmt = 64, 64, "yuv420p"
        for i in range(4):
            picture = av.VideoFrame.from_ndarray(np.zeros((64, 64, 3), np.uint8), format="rgb24")
            picture.pts = i
            out.mux(vs.encode(picture))
        out.mux(vs.encode(None))
    cases = {"notes.wav": "not a readable", "silent.mp4": "no audio stream", "missing.flac": "not a readable"}
    for name, fragment in cases.items():
        out = tmp_path / f"out-{name}"
        args = ["assets", "import", str(frames_dir), "--out", str(out), "--audio", str(tmp_path / name)]
        assert main(args) == 2
        captured = capsys.readouterr()
        err = captured.err
        assert name in err and fragment in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert captured.out == "" and not out.exists()


def test_check_finds_a_broken_or_mismatched_soundtrack(frames_dir: Path, tmp_path: Path, capsys) -> None:
    write_sound(tmp_path / "s.wav", "pcm_s16le", 0.4)
    out = tmp_path / "out"
    import_sequence(frames_dir, out, ImportOptions(fps=FPS_IMPORT, audio=tmp_path / "s.wav"))
    good = (out / "audio.ogg").read_bytes()
    write_opus(out / "audio.ogg", Pcm(np.zeros((9600, 2), np.int16)))  # a valid sound, 0.2 s: shorter
    assert main(["assets", "check", str(out)]) == 1
    line = capsys.readouterr().out
    assert line.startswith("FAIL") and "audio.ogg" in line and "0.200 s, the manifest says 0.400 s" in line, line
    for broken in (good[: len(good) // 3], b"OggS" + bytes(200)):
        (out / "audio.ogg").write_bytes(broken)
        assert main(["assets", "check", str(out)]) == 1
        line = capsys.readouterr().out
        assert line.startswith("FAIL") and "audio.ogg" in line and len(line.splitlines()) == 1, line
    (out / "audio.ogg").write_bytes(good)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["audio"]["duration_s"] = 2.0
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(AssetError, match="audio.duration_s 2.000 s, the frames 0.400 s"):
        load(out)
    (out / "audio.ogg").unlink()
    manifest["audio"]["duration_s"] = 0.4
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(AssetError, match="audio file named in the manifest not found"):
        load(out)


def test_the_demo_soundtrack_has_its_markers_where_the_docs_say() -> None:
    video = load(assets.default_asset_path().parent / VIDEO_NAME)
    assert video.audio is not None and video.audio.file.name == AUDIO_NAME and video.audio.channels == 1
    pcm = decode(video.audio.file)
    assert abs(pcm.duration_s - FRAME_COUNT / FPS) < 1e-6
    detector = MarkerDetector()
    heard = []
    for start in range(0, len(pcm.samples), 960):  # in 20 ms pieces, as a receiver gets them
        heard += detector.feed(pcm.samples[start : start + 960, 0], start / 48000)
    expected = [(k * EVERY_FRAMES / FPS, k % len(PITCHES_HZ)) for k in range(FRAME_COUNT // EVERY_FRAMES)]
    assert [m.pitch for m in heard] == [k for _, k in expected]
    for marker, (t_s, _) in zip(heard, expected, strict=True):
        assert 0 <= marker.t_s - t_s < 0.004, (marker, t_s)
