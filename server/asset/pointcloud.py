"""The vvcast point-cloud video: a directory with ``manifest.json`` (``"kind": "points"``) and ``points.bin``,
each frame a few Draco point clouds with per-point colour, one per level of detail (docs/assets.md).

A frame's points are split into levels, coarsest first: level 0 holds about one point per cell of side
``spacing_m[0]``, each further level adds the points that make the cloud about 2.5 times as dense along the
surface (the cell's volume shrinks 4 times: two bits of the Morton code), and the last level holds the rest. The
renderer decodes and draws only the levels that the pixels can show (server/render/renderer.py), so a 500k-point
capture costs what its size on screen needs. The levels come from one sort of the points in Morton (z-order)
order: the first point of each Morton cell of a level is that level's point, so the levels nest and each is in a
spatially coherent order, which is what makes Draco's order-keeping (sequential) coding small and fast to decode.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.asset.audio import AudioTrack, read_audio
from server.asset.draco import decode_points, encode_points
from server.asset.errors import AssetError
from server.asset.manifest import cached, field, file_sha256, remember
from server.asset.types import PointFrame, bounds

POINTS_FILE = "points.bin"
#: the coarsest level keeps at least this many points (fewer would not look like the figure at any distance)
MIN_LEVEL_POINTS = 2000
MAX_LEVELS = 10
#: Morton bits per level (3 would halve the cell in every axis: 4x the points on a surface, too coarse a step)
BITS_PER_LEVEL = 2


@dataclass(frozen=True)
class PointCloudVideo:
    """A validated point-cloud video on disk (open it for playback with :meth:`reader`)."""

    path: Path  # the directory
    fps: float
    frame_count: int
    points_file: Path
    spacing_m: tuple[float, ...]  # per level: the point spacing of the cloud made of levels 0..k, metres
    offsets: tuple[tuple[int, ...], ...]  # [frame][level] byte offset in points_file
    sizes: tuple[tuple[int, ...], ...]  # [frame][level] byte length (0: the level is empty in that frame)
    counts: tuple[tuple[int, ...], ...]  # [frame][level] number of points
    bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]]  # (min, max) over all frames
    audio: AudioTrack | None = None  # the soundtrack (server/asset/audio.py), None: silent

    @property
    def levels(self) -> int:
        return len(self.spacing_m)

    @property
    def duration_s(self) -> float:
        return self.frame_count / self.fps

    def index_at(self, t_s: float) -> int:
        """The frame shown at playback time ``t_s`` seconds (loops at the video's own frame rate)."""
        return int(np.floor(t_s * self.fps + 1e-9)) % self.frame_count

    def points_up_to(self, index: int, levels: int) -> int:
        """How many points frame ``index`` has in its first ``levels`` levels."""
        return int(sum(self.counts[index % self.frame_count][:levels]))

    def reader(self) -> PointCloudReader:
        return PointCloudReader(self)


@dataclass(frozen=True)
class PointCloudFrame:
    index: int
    points: PointFrame  # levels 0..levels-1, coarsest first
    levels: int
    spacing_m: float  # the spacing of these levels together

    @property
    def count(self) -> int:
        return len(self.points.positions_m)


class PointCloudReader:
    """Reads and decodes frames (up to a level) from disk, one at a time. Not thread-safe."""

    def __init__(self, video: PointCloudVideo) -> None:
        self.video = video
        self._fd: int | None = os.open(video.points_file, os.O_RDONLY)

    def level(self, index: int, level: int) -> PointFrame | None:
        """Level ``level`` of frame ``index`` alone (None when that level is empty in the frame)."""
        if self._fd is None:
            raise RuntimeError("PointCloudReader used after close()")
        v = self.video
        n, o = v.sizes[index][level], v.offsets[index][level]
        if n == 0:
            return None
        data = os.pread(self._fd, n, o)
        what = f"frame {index} level {level}"
        if len(data) != n:
            raise AssetError(v.points_file, f"{what}: file truncated ({len(data)} of {n} bytes)")
        frame = decode_points(data, v.points_file, what)
        if len(frame.positions_m) != v.counts[index][level]:
            raise AssetError(
                v.points_file,
                f"{what}: {len(frame.positions_m)} points, the manifest says {v.counts[index][level]}",
            )
        return frame

    def frame(self, index: int, levels: int | None = None) -> PointCloudFrame:
        """Frame ``index`` (modulo the frame count) with its first ``levels`` levels (None: all)."""
        v = self.video
        index %= v.frame_count
        levels = v.levels if levels is None else max(1, min(int(levels), v.levels))
        parts = [p for p in (self.level(index, k) for k in range(levels)) if p is not None]
        if not parts:
            raise AssetError(v.points_file, f"frame {index}: no points in levels 0..{levels - 1}")
        if len(parts) == 1:
            points = parts[0]
        else:
            points = PointFrame(
                np.concatenate([p.positions_m for p in parts]), np.concatenate([p.colours for p in parts])
            )
        return PointCloudFrame(index, points, levels, v.spacing_m[levels - 1])

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


# --- levels of detail -------------------------------------------------------------------------------------------


def _spread_table() -> np.ndarray:
    """SPREAD[v] for v < 2048: v's bits with two zero bits between them (bit i of v at bit 3 i)."""
    v = np.arange(2048, dtype=np.uint64)
    out = np.zeros(2048, dtype=np.uint64)
    for bit in range(11):
        out |= ((v >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit)
    return out


_SPREAD = _spread_table()
_SPREAD32 = _SPREAD[:1024].astype(np.uint32)


def morton_codes(cells: np.ndarray) -> np.ndarray:
    """(N,) Morton codes of (N, 3) integer cell coordinates in [0, 2**21): uint32 when all are below 1024 (a
    faster sort), else uint64."""
    if int(cells.max(initial=0)) < 1024:
        t = _SPREAD32
        return t[cells[:, 0]] | (t[cells[:, 1]] << np.uint32(1)) | (t[cells[:, 2]] << np.uint32(2))
    spread = _SPREAD[cells & 1023] | (_SPREAD[cells >> 10] << np.uint64(30))
    return spread[:, 0] | (spread[:, 1] << np.uint64(1)) | (spread[:, 2] << np.uint64(2))


@dataclass(frozen=True)
class Levels:
    order: np.ndarray  # (N,) permutation: the points level by level (coarsest first), Morton order within each
    counts: tuple[int, ...]  # points per level
    spacing_m: tuple[float, ...]  # per level, of levels 0..k together


def plan_levels(positions_m: np.ndarray, spacing_m: float, levels: int | None = None) -> Levels:
    """Split a cloud with point spacing ``spacing_m`` into levels of detail (see the module docstring).

    ``levels``: how many (None: as many as keep the coarsest level above MIN_LEVEL_POINTS, at most MAX_LEVELS).
    """
    p = np.asarray(positions_m, dtype=np.float32)
    lo, hi = bounds(p)
    extent = float((hi - lo).max())
    cell = max(float(spacing_m), extent / (2**20), 1e-9)
    cells = ((p - lo) * np.float32(1.0 / cell)).astype(np.int32)  # truncation is floor: all >= 0
    codes = morton_codes(cells)
    order = np.argsort(codes)  # the order among points of one finest cube does not matter
    codes = codes[order]
    # depth[i]: the coarsest level (counted from the finest) at which the point is its cell's first point. A point
    # starts a cell of level j when its code differs from the previous point's above the low 2 j bits, i.e. when
    # the xor of the two codes is at least 2 ** (2 j): one binary search over the thresholds for every point.
    max_depth = (levels - 1) if levels is not None else MAX_LEVELS - 1
    thresholds = (1 << (BITS_PER_LEVEL * np.arange(1, max_depth + 1))).astype(codes.dtype)
    depth = np.empty(len(p), dtype=np.int8)
    depth[0] = max_depth
    depth[1:] = np.searchsorted(thresholds, codes[1:] ^ codes[:-1], side="right")
    if levels is None:
        # keep the coarsest level above MIN_LEVEL_POINTS: level j holds the points of depth >= j
        at_least = np.cumsum(np.bincount(depth, minlength=max_depth + 1)[::-1])[::-1]
        found = int(max((j for j in range(max_depth + 1) if at_least[j] >= MIN_LEVEL_POINTS), default=0))
        np.minimum(depth, found, out=depth)
        n_levels = found + 1
    else:
        n_levels = levels
    level = (n_levels - 1 - depth).astype(np.int8)  # 0: coarsest
    counts = np.bincount(level, minlength=n_levels)
    by_level = np.concatenate([np.flatnonzero(level == k) for k in range(n_levels)])  # stable, Morton within
    # a cell of a level is a box whose sides' geometric mean is the finest side x 2 ** (bits / 3)
    spacing = tuple(float(spacing_m) * 2.0 ** (BITS_PER_LEVEL * (n_levels - 1 - k) / 3) for k in range(n_levels))
    return Levels(order[by_level], tuple(int(c) for c in counts), spacing)


def estimate_spacing(positions_m: np.ndarray, samples: int = 4000, seed: int = 0) -> float:
    """The typical point spacing of a cloud (metres): the median distance from a point to its 4th nearest
    neighbour, which is the side of the surface area per point both for a grid (voxelised captures) and for
    random sampling (it is 1.09 / sqrt(density) for a Poisson process)."""
    from scipy.spatial import cKDTree

    p = np.asarray(positions_m, dtype=np.float64)
    if len(p) < 6:
        return float(np.ptp(p, axis=0).max() or 1e-3)
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
    rng = np.random.default_rng(seed)
    query = p[rng.choice(len(p), size=min(samples, len(p)), replace=False)]
    dist, _ = tree.query(query, k=5)
    d4 = dist[:, 4]
    d4 = d4[d4 > 0]
    return float(np.median(d4)) if len(d4) else 1e-3


def encode_levels(
    frame: PointFrame, spacing_m: float, levels: int, position_bits: int
) -> tuple[list[bytes], tuple[int, ...]]:
    """A frame's Draco chunks, one per level (b"" for an empty level), and the points in each."""
    plan = plan_levels(frame.positions_m, spacing_m, levels)
    p = np.take(frame.positions_m, plan.order, axis=0)
    c = np.take(frame.colours, plan.order, axis=0)
    lo, hi = bounds(p)
    lo = lo.astype(np.float64)
    span = float((hi - lo).max()) or 1e-3
    chunks = []
    start = 0
    for n in plan.counts:
        if n == 0:
            chunks.append(b"")
        else:
            chunks.append(encode_points(p[start : start + n], c[start : start + n], position_bits, lo, span))
        start += n
    return chunks, plan.counts


# --- loading -----------------------------------------------------------------------------------------------------


def _int_table(value: object, count: int, levels: int, name: str, mpath: Path) -> tuple[tuple[int, ...], ...]:
    ok = (
        isinstance(value, list)
        and len(value) == count
        and all(
            isinstance(row, list)
            and len(row) == levels
            and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in row)
            for row in value
        )
    )
    if not ok:
        raise AssetError(mpath, f"points.{name} must list {count} frames of {levels} non-negative integers each")
    return tuple(tuple(row) for row in value)  # type: ignore[union-attr]


def load_pointcloud(mpath: Path, manifest: dict, validate: bool = True) -> PointCloudVideo:
    """The point-cloud video of manifest ``mpath`` (already parsed), validated: manifest fields, the file's size
    and sha256, and frames decoded (the first and the last; every frame when there is no sha256)."""
    directory = mpath.parent
    fps = float(field(manifest, "fps", (int, float), mpath))  # type: ignore[arg-type]
    count = int(field(manifest, "frame_count", int, mpath))  # type: ignore[arg-type]
    if fps <= 0 or count <= 0:
        raise AssetError(mpath, f"fps ({fps}) and frame_count ({count}) must be positive")
    section = field(manifest, "points", dict, mpath)
    assert isinstance(section, dict)
    points_file = directory / str(field(section, "file", str, mpath))
    spacing = field(section, "spacing_m", list, mpath)
    assert isinstance(spacing, list)
    if not spacing or not all(isinstance(s, int | float) and not isinstance(s, bool) and s > 0 for s in spacing):
        raise AssetError(mpath, "points.spacing_m must list a positive spacing per level")
    levels = len(spacing)
    sizes = _int_table(section.get("sizes"), count, levels, "sizes", mpath)
    counts = _int_table(section.get("counts"), count, levels, "counts", mpath)
    for i in range(count):
        if sum(counts[i]) == 0:
            raise AssetError(mpath, f"frame {i} has no points")
        for k in range(levels):
            if (sizes[i][k] == 0) != (counts[i][k] == 0):
                raise AssetError(mpath, f"frame {i} level {k}: {counts[i][k]} points in {sizes[i][k]} bytes")
    bounds = manifest.get("bounds_m")
    try:
        b = np.asarray(bounds, dtype=np.float64)
        assert b.shape == (2, 3) and np.isfinite(b).all()
    except (TypeError, ValueError, AssertionError):
        raise AssetError(mpath, f"bounds_m must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {bounds!r}") from None
    if not points_file.is_file():
        raise AssetError(points_file, "point file named in the manifest not found")
    flat = [s for row in sizes for s in row]
    actual = points_file.stat().st_size
    if actual != sum(flat):
        raise AssetError(
            points_file, f"{actual} bytes but the manifest lists {sum(flat)} (truncated or from another video?)"
        )
    starts = np.concatenate([[0], np.cumsum(flat)[:-1]]).astype(np.int64).reshape(count, levels)
    video = PointCloudVideo(
        path=directory,
        fps=fps,
        frame_count=count,
        points_file=points_file,
        spacing_m=tuple(float(s) for s in spacing),
        offsets=tuple(tuple(int(x) for x in row) for row in starts),
        sizes=sizes,
        counts=counts,
        bounds_m=(tuple(b[0].tolist()), tuple(b[1].tolist())),  # type: ignore[arg-type]
        audio=read_audio(manifest, mpath, count / fps, 1.0 / fps),
    )
    files = [mpath, points_file]
    if validate and cached(files) == video:
        return video
    digest = section.get("sha256")
    if digest is not None and file_sha256(points_file) != digest:
        raise AssetError(points_file, "contents do not match the manifest's sha256 (corrupt or replaced)")
    if validate:
        reader = video.reader()
        try:
            check = range(count) if digest is None else sorted({0, count - 1})
            for i in check:
                for k in range(levels):
                    reader.level(i, k)
        finally:
            reader.close()
        remember(files, video)
    return video
