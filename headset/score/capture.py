"""What ``vvcast replay --score`` keeps during the run for the seen-picture score (docs/replay.md): for one display
period in every ``every``, the picture on the display then (the last frame shown before it: a frame the headset
dropped leaves the previous one held, scored at the later display time), saved losslessly off the event loop, and
at the end a frames file that says everything the score needs about each sample.

The display refreshes at the rate the headset asked for (periods counted from the replay's first pose). Pictures go
to ``RUN.score/NNNNNN.png`` (RGB as the decoder gave it, converted on the writer's thread); the frames file
``RUN.score/frames.jsonl`` (one header line, then one line per sample; headset.score.runfile reads it) is written at
the end, atomically. Poses in the file are Unity-frame, quaternions scalar last (x, y, z, w).
"""

from __future__ import annotations

import json
import logging
import math
import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from headset.display import DisplayClock
from headset.records import TruePoses
from headset.trace_clock import TraceClock
from server.protocol import FrameMessage

log = logging.getLogger(__name__)

#: the frames file's format version
FORMAT_VERSION = 1
FRAMES_FILE = "frames.jsonl"
#: the default sampling: one display period in this many seconds' worth (40 samples a minute, every metric)
DEFAULT_SAMPLE_S = 1.5


def default_every(display_hz: float) -> int:
    """The default ``--score-every``: one display period in DEFAULT_SAMPLE_S seconds' worth of them."""
    return max(1, round(display_hz * DEFAULT_SAMPLE_S))


def score_folder(json_path: Path) -> Path:
    """Where a run's scoring data goes: ``RUN.score/`` beside ``RUN.json``."""
    return json_path.with_name(json_path.stem + ".score")


@dataclass(frozen=True)
class CaptureSettings:
    """What to capture and what the score must know of the session (written into the frames file's header)."""

    folder: Path
    every: int  # one display period in this many is scored
    display_hz: float
    eyes: list[dict[str, Any]]  # per eye: width_px, height_px, projection (16, row-major), vfov_deg, eye_offset_m
    asset: dict[str, Any]  # headset.score.reference.AssetIdentity.to_json()
    reprojection: str = "rotation"  # the client's method: "none" | "rotation"
    background_rgba: tuple[float, float, float, float] | None = None  # VR background (0..1); None: AR passthrough
    #: the display's blend mode (headset.score.reconstruct.BLEND_MODES); None: opaque with a background, else
    #: alpha-blend (passthrough AR)
    blend_mode: str | None = None
    convention: str = "unity"
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # hello.origin_m: the tracking origin in the content


@dataclass
class _Showing:
    """The frame on the display now."""

    session: int
    frame: int | None
    shown_ms: float
    picture: Any  # the decoded av.VideoFrame
    saved: str | None = None  # its picture's file name once one of its periods was sampled


@dataclass
class ScoreCapture:
    """Collects the samples of one replay (event-loop side: ``on_picture`` is cheap; the pictures are converted and
    written by one worker thread)."""

    settings: CaptureSettings
    _writer: ThreadPoolExecutor = field(default_factory=lambda: ThreadPoolExecutor(1, thread_name_prefix="score-write"))
    _writes: list[Future[None]] = field(default_factory=list)
    _samples: list[dict[str, Any]] = field(default_factory=list)
    _showing: _Showing | None = None
    _display: DisplayClock | None = None  # the headset's display, from start()
    _window_ms: tuple[float, float] = (math.inf, -math.inf)

    def __post_init__(self) -> None:
        self.settings.folder.mkdir(parents=True, exist_ok=True)

    @property
    def period_ms(self) -> float:
        return 1000.0 / self.settings.display_hz

    def start(self, display_start_ms: float, window_ms: tuple[float, float]) -> None:
        """The display's first refresh (client clock, ms) and the window whose refreshes are sampled."""
        self._display = DisplayClock(display_start_ms, self.period_ms)
        self._window_ms = window_ms

    def on_picture(self, session: int, frame: int | None, shown_ms: float, picture: Any) -> None:
        """A frame is on the display from ``shown_ms`` (the one before it was shown until then)."""
        self._close_showing(shown_ms)
        self._showing = _Showing(session, frame, shown_ms, picture)

    def _close_showing(self, until_ms: float) -> None:
        """Sample the display periods the current frame covered, up to ``until_ms``."""
        cur = self._showing
        display = self._display
        if cur is None or display is None:
            return
        every = self.settings.every
        first = display.index_at_or_after(cur.shown_ms)
        last = display.index_at_or_after(until_ms) - 1
        k = max(first, 0)
        k += -k % every
        lo, hi = self._window_ms
        while k <= last:
            display_ms = display.refresh_ms(k)
            if lo <= display_ms <= hi:
                if cur.saved is None:
                    cur.saved = f"{len(self._writes):06d}.png"
                    self._writes.append(self._writer.submit(_write_png, self.settings.folder / cur.saved, cur.picture))
                self._samples.append(
                    {
                        "picture": cur.saved,
                        "session": cur.session,
                        "frame": cur.frame,
                        "shown_ms": cur.shown_ms,
                        "display_ms": display_ms,
                        "held_periods": k - first,  # display periods this frame had already been on before
                    }
                )
            k += every

    def finish(
        self,
        end_ms: float,
        metas: dict[tuple[int, int], FrameMessage],
        clock: TraceClock,
        true_poses: TruePoses,
        trace_span_s: tuple[float, float],
    ) -> Path:
        """Sample up to ``end_ms``, wait for the pictures, write the frames file (atomically); its path."""
        self._close_showing(end_ms)
        self._showing = None
        self._writer.shutdown(wait=True)
        for write in self._writes:
            write.result()  # a failed write raises here, not silently
        times = [clock.trace_s(s["display_ms"]) for s in self._samples]
        t_lo, t_hi = trace_span_s
        inside = [i for i, t in enumerate(times) if t_lo <= t <= t_hi]
        if inside:
            pos, quat = true_poses(np.array([times[i] for i in inside]))
            for j, i in enumerate(inside):
                self._samples[i]["trace_t_s"] = times[i]
                self._samples[i]["true_position_m"] = np.asarray(pos[j], dtype=float).tolist()
                self._samples[i]["true_orientation_xyzw"] = np.asarray(quat[j], dtype=float).tolist()
        for s in self._samples:
            meta = metas.get((s["session"], s["frame"])) if s["frame"] is not None else None
            s["meta"] = None if meta is None else meta.to_json()
        cfg = self.settings
        header = {
            "type": "vvcast-score",
            "version": FORMAT_VERSION,
            "convention": cfg.convention,
            "origin_m": list(cfg.origin_m),
            "quaternion": "xyzw",
            "display_hz": cfg.display_hz,
            "score_every": cfg.every,
            "eyes": cfg.eyes,
            "asset": cfg.asset,
            "reprojection": cfg.reprojection,
            "background_rgba": None if cfg.background_rgba is None else list(cfg.background_rgba),
            "blend_mode": cfg.blend_mode,
            "samples": len(self._samples),
            "pictures": len(self._writes),
        }
        path = cfg.folder / FRAMES_FILE
        lines = [json.dumps(header)] + [json.dumps(s, allow_nan=False) for s in self._samples]
        write_atomically(path, "\n".join(lines) + "\n")
        return path


def _write_png(path: Path, picture: Any) -> None:
    from PIL import Image

    rgb = picture.to_ndarray(format="rgb24")
    tmp = path.with_name(path.name + ".tmp")
    Image.fromarray(rgb).save(tmp, format="PNG", compress_level=1)
    os.replace(tmp, path)


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to a temporary sibling, then rename it over ``path`` (never a half-written file)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
