"""A volumetric video's soundtrack (docs/assets.md, "Sound"): read from any file PyAV decodes (WAV, FLAC, MP3,
AAC, Opus, the audio stream of a video), fitted to the frames' length, stored as Ogg Opus beside them and named
in the manifest's ``audio`` field; decoded back to PCM for the stream and for ``vvcast assets check``.

The stored sound is 48 kHz (Opus's own rate), mono or stereo (more channels are mixed down to stereo). Its length
must be the frames' (frame_count / fps) within one frame: a longer or shorter sound is refused, naming both
lengths, unless the import is told how to fit it (:class:`AudioFit`: an offset, then trimming or padding).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from server.asset import atomic
from server.asset.errors import AssetError

CODEC = "opus"
SAMPLE_RATE_HZ = 48000
OPUS_FRAME = 960  # samples per encoded Opus frame (20 ms at 48 kHz)
BITRATE_BPS = {1: 64000, 2: 96000}


@dataclass(frozen=True)
class AudioTrack:
    """The manifest's ``audio``: ``file`` (absolute here, relative to the manifest in the JSON), the stored
    ``codec``, ``sample_rate`` (Hz), ``channels`` (1 or 2) and ``duration_s``."""

    file: Path
    codec: str
    sample_rate: int
    channels: int
    duration_s: float
    manifest: Path | None = None  # the manifest that names it (None: not yet in one)

    def to_json(self) -> dict:
        return {
            "file": self.file.name,
            "codec": self.codec,
            "sample_rate": self.sample_rate,
            "channels": self.channels,
            "duration_s": round(self.duration_s, 6),
        }


@dataclass(frozen=True)
class AudioFit:
    """How an imported sound is fitted to the frames: ``offset_ms`` > 0 drops that much of its start, < 0 puts
    that much silence before it; then ``trim`` cuts what is longer than the frames and pads what is shorter with
    silence (without it, a length more than one frame off the frames' is refused)."""

    offset_ms: float = 0.0
    trim: bool = False


def layout_for(channels: int) -> str:
    """PyAV's channel layout for 1 (mono) or 2 (stereo) channels."""
    return "mono" if channels == 1 else "stereo"


def s16_frame(samples: np.ndarray, layout: str, sample_rate: int, pts: int) -> av.AudioFrame:
    """Interleaved int16 samples (n, channels) as a PyAV frame for an encoder, starting at sample ``pts``."""
    frame = av.AudioFrame.from_ndarray(np.ascontiguousarray(samples).reshape(1, -1), format="s16", layout=layout)
    frame.sample_rate, frame.pts = sample_rate, pts
    return frame


@dataclass(frozen=True)
class Pcm:
    """Decoded sound: ``samples`` (n, channels) int16 interleaved at ``sample_rate`` Hz."""

    samples: np.ndarray
    sample_rate: int = SAMPLE_RATE_HZ

    @property
    def channels(self) -> int:
        return int(self.samples.shape[1])

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.sample_rate


def decode(path: Path, what: str = "audio") -> Pcm:
    """The first audio stream of ``path`` as 48 kHz int16 PCM (mono stays mono, more channels become stereo);
    AssetError naming the file when it cannot be read or has no audio stream."""
    try:
        container = av.open(str(path))
    except (av.FFmpegError, OSError) as exc:
        raise AssetError(path, f"{what}: not a readable audio or video file ({exc})") from None
    try:
        if not container.streams.audio:
            raise AssetError(path, f"{what}: the file has no audio stream")
        stream = container.streams.audio[0]
        channels = 1 if stream.codec_context.channels == 1 else 2
        resampler = av.AudioResampler(format="s16", layout=layout_for(channels), rate=SAMPLE_RATE_HZ)
        chunks: list[np.ndarray] = []
        try:
            for frame in container.decode(stream):
                for out in resampler.resample(frame):
                    chunks.append(out.to_ndarray().reshape(-1, channels))
            for out in resampler.resample(None):
                chunks.append(out.to_ndarray().reshape(-1, channels))
        except av.FFmpegError as exc:
            raise AssetError(path, f"{what}: decoding failed: {exc}") from None
    finally:
        container.close()
    if not chunks:
        raise AssetError(path, f"{what}: the audio stream holds no samples")
    return Pcm(np.ascontiguousarray(np.concatenate(chunks), dtype=np.int16))


def fit(pcm: Pcm, frames_s: float, frame_s: float, fitting: AudioFit, path: Path) -> Pcm:
    """``pcm`` fitted to ``frames_s`` seconds of frames (``frame_s``: one frame) as ``fitting`` says; AssetError
    naming both lengths when it stays more than one frame off."""
    rate, samples = pcm.sample_rate, pcm.samples
    shift = int(round(fitting.offset_ms * rate / 1000.0))
    if shift > 0:
        samples = samples[shift:]
    elif shift < 0:
        samples = np.concatenate([np.zeros((-shift, pcm.channels), np.int16), samples])
    want = int(round(frames_s * rate))
    if fitting.trim:
        samples = samples[:want]
        if len(samples) < want:
            samples = np.concatenate([samples, np.zeros((want - len(samples), pcm.channels), np.int16)])
    have_s = len(samples) / rate
    if len(samples) == 0:
        raise AssetError(path, f"audio: nothing left after --audio-offset-ms {fitting.offset_ms:g}")
    if abs(have_s - frames_s) > frame_s + 1e-9:
        raise AssetError(
            path,
            f"audio is {have_s:.3f} s long, the frames {frames_s:.3f} s (more than one frame apart): "
            "pass --audio-trim to cut or pad it to the frames' length, and --audio-offset-ms to move it",
        )
    return Pcm(np.ascontiguousarray(samples), rate)


def write_opus(path: Path, pcm: Pcm) -> AudioTrack:
    """Write ``pcm`` as Ogg Opus at ``path`` (atomically; byte-identical for the same samples)."""

    def encode(tmp: Path) -> None:
        layout = layout_for(pcm.channels)
        out = av.open(str(tmp), "w", format="ogg", options={"fflags": "+bitexact"})
        try:
            stream = out.add_stream("libopus", rate=pcm.sample_rate, layout=layout)
            stream.bit_rate = BITRATE_BPS[pcm.channels]
            for start in range(0, len(pcm.samples), OPUS_FRAME):
                frame = s16_frame(pcm.samples[start : start + OPUS_FRAME], layout, pcm.sample_rate, start)
                out.mux(stream.encode(frame))
            out.mux(stream.encode(None))
        finally:
            out.close()

    atomic.replace_with(path, encode)
    return AudioTrack(path, CODEC, pcm.sample_rate, pcm.channels, pcm.duration_s)


def add_to_manifest(mpath: Path, track: AudioTrack) -> None:
    """Name ``track`` in the manifest at ``mpath`` (its ``audio`` field), keeping the rest as it is."""
    text = mpath.read_text(encoding="utf-8")
    manifest = json.loads(text)
    manifest["audio"] = track.to_json()
    compact = "\n" not in text.strip()  # a point cloud's manifest is one line: its per-frame lists are long
    out = json.dumps(manifest, separators=(",", ":")) if compact else json.dumps(manifest, indent=1)
    atomic.write_bytes(mpath, (out + "\n").encode("utf-8"))


def read_audio(manifest: dict, mpath: Path, frames_s: float, frame_s: float) -> AudioTrack | None:
    """The manifest's ``audio`` field checked (types, the file there, its length within one frame of the frames'
    ``frames_s``); None when there is none. Decoding it is :func:`check_audio`'s."""
    entry = manifest.get("audio")
    if entry is None:
        return None
    if not isinstance(entry, dict):
        raise AssetError(mpath, f"manifest field 'audio' is {entry!r}, not an object")
    kinds = {"file": str, "codec": str, "sample_rate": int, "channels": int, "duration_s": (int, float)}
    for key, kind in kinds.items():
        value = entry.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise AssetError(mpath, f"manifest field 'audio.{key}' is {value!r}, not a {kind}")
    if entry["codec"] != CODEC or entry["channels"] not in (1, 2) or entry["sample_rate"] != SAMPLE_RATE_HZ:
        raise AssetError(
            mpath,
            f"audio is {entry['codec']} {entry['sample_rate']} Hz, {entry['channels']} channel(s): "
            f"only {CODEC} {SAMPLE_RATE_HZ} Hz, 1 or 2 channels",
        )
    file = mpath.parent / entry["file"]
    track = AudioTrack(file, CODEC, SAMPLE_RATE_HZ, entry["channels"], entry["duration_s"], mpath)
    if not track.file.is_file():
        raise AssetError(track.file, "audio file named in the manifest not found")
    if abs(track.duration_s - frames_s) > frame_s + 1e-9:
        raise AssetError(mpath, f"audio.duration_s {track.duration_s:.3f} s, the frames {frames_s:.3f} s")
    return track


def check_audio(track: AudioTrack) -> Pcm:
    """Decode the whole stored soundtrack and check it against its manifest entry (channels, length within one
    Opus frame); the PCM."""
    pcm = decode(track.file, "audio")
    if pcm.channels != track.channels:
        raise AssetError(track.file, f"has {pcm.channels} channel(s), the manifest says {track.channels}")
    if abs(pcm.duration_s - track.duration_s) > OPUS_FRAME / SAMPLE_RATE_HZ:
        raise AssetError(track.file, f"decodes to {pcm.duration_s:.3f} s, the manifest says {track.duration_s:.3f} s")
    return pcm
