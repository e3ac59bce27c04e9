"""What ``vvcast assets import`` prints at the end: the summary of one import (units in the names)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.asset.importers.source import POINTS


@dataclass(frozen=True)
class ImportSummary:
    out: Path
    kind: str
    frames: int
    fps: float
    elements: tuple[int, int, int]  # vertices or points per frame: min, median, max
    triangles: tuple[int, int, int]  # per frame (0 for point clouds)
    bytes_per_frame: float  # mean, geometry + texture
    texture_bytes: int
    atlas_size: tuple[int, int] | None
    levels: int
    spacing_m: float | None
    bounds_m: tuple[tuple[float, ...], tuple[float, ...]]
    seconds: float
    cpu_s: float = 0.0  # CPU time of the workers' conversions and the main process together
    notes: tuple[str, ...] = ()  # what the user should know about the input (printed after the figures)

    @property
    def cpu_ms_per_frame(self) -> float:
        return 1000.0 * self.cpu_s / self.frames

    @property
    def bitrate_mbps(self) -> float:
        return self.bytes_per_frame * 8 * self.fps / 1e6

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def lines(self) -> list[str]:
        what = "points" if self.kind == POINTS else "vertices"
        lo, hi = np.asarray(self.bounds_m[0]), np.asarray(self.bounds_m[1])
        out = [
            f"imported {self.frames} frames ({self.kind}) into {self.out} in {self.seconds:.1f} s "
            f"({self.frames_per_s:.1f} frames/s; {self.cpu_ms_per_frame:.0f} ms CPU per frame)",
            f"  {what} per frame: {self.elements[1]:,} (min {self.elements[0]:,}, max {self.elements[2]:,})",
        ]
        if self.kind != POINTS:
            t = self.triangles
            out.append(f"  triangles per frame: {t[1]:,} (min {t[0]:,}, max {t[2]:,})")
        else:
            out.append(f"  point spacing {self.spacing_m * 1000:.2f} mm, {self.levels} levels of detail")
        if self.atlas_size is not None:
            out.append(f"  texture atlas {self.atlas_size[0]}x{self.atlas_size[1]} H.264")
        out.append(
            f"  bytes per frame: {self.bytes_per_frame / 1e3:,.1f} kB; bitrate at {self.fps:g} fps: "
            f"{self.bitrate_mbps:,.1f} Mbit/s"
        )
        size = hi - lo
        out.append(
            f"  bounds (m, Unity frame): {np.round(lo, 3).tolist()} .. {np.round(hi, 3).tolist()} "
            f"(size {np.round(size, 3).tolist()})"
        )
        if not 0.1 <= float(size.max()) <= 5.0:
            out.append(f"  note: {float(size.max()):.3g} m across; if the source is not in metres, pass --scale")
        out.extend(f"  note: {note}" for note in self.notes)
        return out
