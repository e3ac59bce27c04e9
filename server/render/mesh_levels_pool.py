"""An asset's mesh levels of detail (server/render/mesh_lod.py), built once per server process in the background and
shared by every renderer of the asset.

Building a frame's levels runs C++ code (the decimation, libigl's distances) that holds the interpreter lock for
tens of milliseconds at a time; in the server process that would stall the event loop (poses, RTP). So it runs in
one child process (from a fork server, not forked from the server: that has GL contexts and threads) at the lowest
CPU priority (nice 19): it uses the cores the streams leave idle and yields to them when there are none. Renderers
draw the full mesh until a frame's levels are here, then pick them up (``get``); nothing waits for them.

Built once per asset, not per server start: when all of an asset's levels are built they are written to
``$XDG_CACHE_HOME/vvcast/mesh-levels/`` (default ``~/.cache``; in the Docker image the /data volume), under a key
made of the asset's mesh bytes and the level parameters, and a later server with the same asset loads them from
there (a background thread; the demo's: about 57 MB) instead of building them. A cache that cannot be written or
read is said once in the log; the levels are then built in memory as without one.

All or nothing, like the decoded-frame cache: the levels are kept while the whole asset's fit in ``budget_bytes``;
when they turn out not to (the first frame's size times the frame count, or the running total), the pool drops
them, builds no more and says so once in the log. Thread-safe.
"""

from __future__ import annotations

import hashlib
import logging
import multiprocessing
import os
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from server.asset.atomic import replace_with
from server.asset.types import MeshFrame
from server.render import mesh_lod
from server.render.frame_cache import frame_nbytes
from server.render.mesh_lod import MeshLevels, build_levels

if TYPE_CHECKING:
    from server.asset import TexturedMesh, VolumetricVideo

LOG = logging.getLogger("vvcast.render")

#: frames built per task: one Draco reader per task in the child
FRAMES_PER_TASK = 10
#: the default budget (MB): the demo's 60 frames' levels take about 57 MB
DEFAULT_BUDGET_MB = 256
#: bump when the levels built from the same mesh change (the algorithm, its libraries' behaviour)
CACHE_VERSION = 1


def default_cache_dir() -> Path:
    """Where built levels are kept between server starts: ``$XDG_CACHE_HOME/vvcast/mesh-levels``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "vvcast" / "mesh-levels"


def cache_key(asset: VolumetricVideo | TexturedMesh) -> str:
    """A digest of the asset's meshes (their stored bytes, or a static mesh's arrays) and the level parameters."""
    from server.asset import TexturedMesh

    digest = hashlib.sha256()
    params = (CACHE_VERSION, mesh_lod.LEVEL_RATIO, mesh_lod.MAX_LEVELS, mesh_lod.MIN_FACES, mesh_lod.MIN_REDUCTION)
    digest.update(repr(params).encode())
    if isinstance(asset, TexturedMesh):
        for array in (asset.mesh.positions_m, asset.mesh.faces, asset.mesh.uv, asset.mesh.colours):
            if array is not None:
                digest.update(np.ascontiguousarray(array).tobytes())
    else:
        digest.update(repr(asset.mesh_sizes).encode())
        with open(asset.mesh_file, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()[:32]


def save(path: Path, levels: list[MeshLevels]) -> None:
    """Write a whole asset's levels (frame by frame) to ``path`` (.npz, atomically)."""
    arrays: dict[str, np.ndarray] = {"frames": np.array(len(levels))}
    for i, level in enumerate(levels):
        arrays[f"{i}_positions"] = level.mesh.positions_m
        arrays[f"{i}_faces"] = level.mesh.faces
        arrays[f"{i}_ranges"] = np.array(level.faces, np.int64)
        arrays[f"{i}_error"] = np.array(level.error_m, np.float64)
        if level.mesh.uv is not None:
            arrays[f"{i}_uv"] = level.mesh.uv
        if level.mesh.colours is not None:
            arrays[f"{i}_colours"] = level.mesh.colours
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    replace_with(path, write)


def load(path: Path, frame_count: int) -> list[MeshLevels]:
    """The levels ``save`` wrote to ``path``; ValueError when it holds another frame count or is malformed."""
    with np.load(path, allow_pickle=False) as data:
        if int(data["frames"]) != frame_count:
            raise ValueError(f"{path}: levels of {int(data['frames'])} frames, the asset has {frame_count}")
        out = []
        for i in range(frame_count):
            mesh = MeshFrame(
                positions_m=data[f"{i}_positions"],
                uv=data[f"{i}_uv"] if f"{i}_uv" in data else None,
                faces=data[f"{i}_faces"],
                colours=data[f"{i}_colours"] if f"{i}_colours" in data else None,
            )
            ranges = tuple((int(a), int(b)) for a, b in data[f"{i}_ranges"])
            errors = tuple(float(e) for e in data[f"{i}_error"])
            if len(ranges) != len(errors) or sum(n for _, n in ranges) != len(mesh.faces):
                raise ValueError(f"{path}: frame {i}'s level ranges do not cover its faces")
            out.append(MeshLevels(mesh, ranges, errors))
    return out


def _context() -> multiprocessing.context.BaseContext:
    """The child from a fork server where there is one (a clean process: forking the server itself could hang the
    child on a lock one of its threads held), else spawned."""
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return multiprocessing.get_context(method)


def _low_priority() -> None:
    """The child's initializer: the lowest CPU priority (nice 19, whatever the server's own)."""
    os.setpriority(os.PRIO_PROCESS, 0, 19)


def _build_frames(asset: VolumetricVideo | TexturedMesh, start: int, stop: int) -> list[MeshLevels]:
    """In the child: the levels of frames ``start .. stop - 1`` (a static mesh: its one mesh, frame 0)."""
    from server.asset import TexturedMesh

    if isinstance(asset, TexturedMesh):
        return [build_levels(asset.mesh)]
    reader = asset.reader()
    try:
        return [build_levels(reader.mesh(i)) for i in range(start, stop)]
    finally:
        reader.close()


class MeshLevelsPool:
    """The levels of ``asset``'s meshes (a TexturedMesh: one; a mesh VolumetricVideo: one per frame) by frame
    index, once built. ``start`` begins building (idempotent); ``close`` stops."""

    def __init__(
        self,
        asset: VolumetricVideo | TexturedMesh,
        budget_bytes: int = int(DEFAULT_BUDGET_MB * 1e6),
        cache_dir: Path | None = None,
    ) -> None:
        from server.asset import TexturedMesh

        self.asset = asset
        self.frame_count = 1 if isinstance(asset, TexturedMesh) else asset.frame_count
        self.budget_bytes = budget_bytes
        self.cache_dir = default_cache_dir() if cache_dir is None else cache_dir
        #: where the levels came from: "" (not yet), "built" or "cache"
        self.source = ""
        self._levels: dict[int, MeshLevels] = {}
        self._bytes = 0
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None
        self._started = False
        self._off = False
        self._closed = False
        self._cache_path: Path | None = None

    def get(self, index: int) -> MeshLevels | None:
        """Frame ``index``'s levels, or None while they are not built (or never will be)."""
        return self._levels.get(index)

    @property
    def built(self) -> int:
        """Frames whose levels are here."""
        return len(self._levels)

    @property
    def nbytes(self) -> int:
        return self._bytes

    def start(self) -> None:
        """Load the levels from the cache, or start building them (a background thread; idempotent)."""
        with self._lock:
            if self._started or self._closed:
                return
            self._started = True
        threading.Thread(target=self._load_or_build, name="vvcast-mesh-levels", daemon=True).start()

    def _load_or_build(self) -> None:
        try:
            self._cache_path = self.cache_dir / f"{cache_key(self.asset)}.npz"
        except OSError as e:
            LOG.warning("mesh levels: cannot read the asset's meshes for the cache key (%s): not cached", e)
        path = self._cache_path
        if path is not None and path.exists():
            try:
                levels = load(path, self.frame_count)
            except (OSError, ValueError, KeyError) as e:
                LOG.warning("mesh levels: the cache %s is unreadable (%s): building them again", path, e)
            else:
                with self._lock:
                    if not self._closed:
                        for index, level in enumerate(levels):
                            self._keep(index, level)
                        self.source = "cache" if not self._off else ""
                LOG.info("mesh levels of detail loaded from %s: %d frame(s)", path, len(levels))
                return
        with self._lock:
            if self._closed or self._off:
                return
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=_context(), initializer=_low_priority)
            for start in range(0, self.frame_count, FRAMES_PER_TASK):
                stop = min(start + FRAMES_PER_TASK, self.frame_count)
                future = self._pool.submit(_build_frames, self.asset, start, stop)
                future.add_done_callback(lambda f, s=start: self._done(s, f))

    def _done(self, start: int, future: Future[list[MeshLevels]]) -> None:
        if future.cancelled():
            return
        error = future.exception()
        with self._lock:
            if self._off or self._closed:
                return
            if error is not None:
                self._stop(f"building the mesh levels of frames {start}.. failed ({error!r}): drawn at full detail")
                return
            for offset, levels in enumerate(future.result()):
                if not self._keep(start + offset, levels):
                    return
            if len(self._levels) < self.frame_count:
                return
            self.source = "built"
            LOG.info("mesh levels of detail built: %d frame(s), %.0f MB", self.frame_count, self._bytes / 1e6)
            complete = [self._levels[i] for i in range(self.frame_count)]
            path = self._cache_path
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False)  # the child has nothing left to build
        if path is not None:
            try:
                save(path, complete)
            except OSError as e:
                LOG.warning("mesh levels: cannot keep them in %s (%s): built again at the next start", path, e)

    def _keep(self, index: int, levels: MeshLevels) -> bool:
        """With the lock held: keep frame ``index``'s levels within the budget; False (and off) when over it."""
        size = frame_nbytes(levels.mesh)
        if self._bytes + size > self.budget_bytes or size * self.frame_count > self.budget_bytes:
            self._stop(
                f"the mesh levels need about {size * self.frame_count / 1e6:.0f} MB, over the "
                f"{self.budget_bytes / 1e6:.0f} MB budget: drawn at full detail"
            )
            return False
        for array in (levels.mesh.positions_m, levels.mesh.faces, levels.mesh.uv, levels.mesh.colours):
            if array is not None:
                array.flags.writeable = False
        self._levels[index] = levels
        self._bytes += size
        return True

    def _stop(self, why: str) -> None:
        """With the lock held: drop every level and build no more."""
        LOG.warning(why)
        self._off = True
        self._levels = {}
        self._bytes = 0
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """Stop building (the child ends after the frame it is on). Idempotent."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
