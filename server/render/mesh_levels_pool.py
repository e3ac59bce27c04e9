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
from collections.abc import Iterator
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from server.asset.atomic import replace_with
from server.asset.types import MeshFrame
from server.render import mesh_lod
from server.render.frame_cache import frame_nbytes, freeze
from server.render.mesh_lod import MeshLevels, build_levels

if TYPE_CHECKING:
    from server.asset import TexturedMesh, VolumetricVideo

LOG = logging.getLogger("vvcast.render")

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


#: the folder beside an asset that holds its levels when built ahead (``python -m server.render.mesh_levels_pool``)
BESIDE_DIR = ".mesh-levels"


def beside_dir(asset: VolumetricVideo | TexturedMesh) -> Path:
    """Where levels built ahead of serving sit: a folder beside the asset's files (read-only at serving time)."""
    from server.asset import TexturedMesh

    return (asset.path.parent if isinstance(asset, TexturedMesh) else asset.path) / BESIDE_DIR


def frame_count(asset: VolumetricVideo | TexturedMesh) -> int:
    """The meshes an asset's levels are kept for: a static mesh's one, a volumetric video's frames."""
    from server.asset import TexturedMesh

    return 1 if isinstance(asset, TexturedMesh) else asset.frame_count


def _levels_of(asset: VolumetricVideo | TexturedMesh, start: int, stop: int) -> Iterator[MeshLevels]:
    """Frames ``start .. stop - 1``'s levels one by one as built (a static mesh: its one mesh)."""
    from server.asset import TexturedMesh

    if isinstance(asset, TexturedMesh):
        yield build_levels(asset.mesh)
        return
    reader = asset.reader()
    try:
        for i in range(start, stop):
            yield build_levels(reader.mesh(i))
    finally:
        reader.close()


def _build_range(asset: VolumetricVideo | TexturedMesh, start: int, stop: int) -> list[MeshLevels]:
    """Frames ``start .. stop - 1``'s levels (a pool worker's share of ``build_beside``)."""
    return list(_levels_of(asset, start, stop))


def build_beside(asset: VolumetricVideo | TexturedMesh, workers: int = 1) -> Path:
    """Build all of ``asset``'s levels now, on ``workers`` processes, into :func:`beside_dir`; the file written.
    An install or image build runs it for the demo, so that no server builds them in the background."""
    from concurrent.futures import ProcessPoolExecutor

    count = frame_count(asset)
    step = max(1, -(-count // max(1, workers * 4)))
    ranges = [(start, min(start + step, count)) for start in range(0, count, step)]
    with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=_context()) as pool:
        parts = list(pool.map(_build_range, [asset] * len(ranges), *zip(*ranges, strict=True)))
    levels = [level for part in parts for level in part]
    path = beside_dir(asset) / f"{cache_key(asset)}.npz"
    save(path, levels)
    return path


def _child(asset: VolumetricVideo | TexturedMesh, out: Connection) -> None:
    """The child: each frame's levels (a static mesh: its one mesh, frame 0) sent as built, in order; an error
    sent instead, for the parent to log."""
    _low_priority()
    try:
        for levels in _levels_of(asset, 0, frame_count(asset)):
            out.send(levels)
    except Exception as e:  # any failure: the parent logs it
        out.send(e)
    finally:
        out.close()


class MeshLevelsPool:
    """The levels of ``asset``'s meshes (a TexturedMesh: one; a mesh VolumetricVideo: one per frame) by frame
    index, once built or loaded. ``start`` begins (idempotent); ``close`` stops (the child is ended)."""

    def __init__(
        self,
        asset: VolumetricVideo | TexturedMesh,
        budget_bytes: int = int(DEFAULT_BUDGET_MB * 1e6),
        cache_dir: Path | None = None,
    ) -> None:
        self.asset = asset
        self.frame_count = frame_count(asset)
        self.budget_bytes = budget_bytes
        self.cache_dir = default_cache_dir() if cache_dir is None else cache_dir
        #: where the levels came from: "" (not yet, or never), "built" or "cache"
        self.source = ""
        self._levels: dict[int, MeshLevels] = {}
        self._bytes = 0
        self._lock = threading.Lock()
        self._child: multiprocessing.process.BaseProcess | None = None
        self._started = False
        self._off = False
        self._closed = False
        self._cache_path: Path | None = None

    def get(self, index: int) -> MeshLevels | None:
        """Frame ``index``'s levels, or None while they are not here (or never will be)."""
        return self._levels.get(index)

    @property
    def built(self) -> int:
        """Frames whose levels are here."""
        return len(self._levels)

    @property
    def nbytes(self) -> int:
        return self._bytes

    @property
    def settled(self) -> bool:
        """Whether the pool is done: every frame's levels here, or none coming (off, or closed)."""
        return len(self._levels) == self.frame_count or self._off or self._closed

    @property
    def building(self) -> bool:
        """Whether the child is building levels now."""
        child = self._child
        return child is not None and child.is_alive()

    def start(self) -> None:
        """Load the levels from the cache, or build them (a background thread and a child; idempotent)."""
        with self._lock:
            if self._started or self._closed:
                return
            self._started = True
        threading.Thread(target=self._load_or_build, name="vvcast-mesh-levels", daemon=True).start()

    def _load_or_build(self) -> None:
        try:
            self._cache_path = self.cache_dir / f"{cache_key(self.asset)}.npz"
        except OSError as e:
            LOG.warning("mesh levels: cannot read the asset's meshes for the cache key (%s): not kept", e)
        path = self._cache_path
        if path is not None and not path.exists():
            ahead = beside_dir(self.asset) / path.name
            path = ahead if ahead.exists() else path
        if path is not None and path.exists():
            try:
                levels = load(path, self.frame_count)
            except (OSError, ValueError, KeyError) as e:
                LOG.warning("mesh levels: the kept file %s is unreadable (%s): building them again", path, e)
            else:
                with self._lock:
                    if self._closed:
                        return
                    for index, level in enumerate(levels):
                        if not self._keep(index, level):
                            return
                    self.source = "cache"
                LOG.info("mesh levels of detail loaded from %s: %d frame(s)", path, len(levels))
                return
        self._build()

    def _build(self) -> None:
        """Start the child and keep each frame's levels as it sends them; write them to the cache when all are here."""
        ctx = _context()
        receive, send = ctx.Pipe(duplex=False)
        with self._lock:
            if self._closed or self._off:
                return
            self._child = ctx.Process(target=_child, args=(self.asset, send), name="vvcast-mesh-levels", daemon=True)
            self._child.start()
        send.close()
        complete: list[MeshLevels] | None = None
        try:
            for index in range(self.frame_count):
                try:
                    levels = receive.recv()
                except (EOFError, OSError):
                    with self._lock:
                        if not self._closed:
                            self._stop("mesh levels: the child ended before building them all: drawn at full detail")
                    return
                with self._lock:
                    if self._closed or self._off:
                        return
                    if isinstance(levels, BaseException):
                        self._stop(f"mesh levels: building them failed ({levels!r}): drawn at full detail")
                        return
                    if not self._keep(index, levels):
                        return
            with self._lock:
                self.source = "built"
                complete = [self._levels[i] for i in range(self.frame_count)]
            LOG.info("mesh levels of detail built: %d frame(s), %.0f MB", self.frame_count, self._bytes / 1e6)
        finally:
            receive.close()
            self._end_child()
        path = self._cache_path
        if path is not None and complete is not None:
            try:
                save(path, complete)
            except OSError as e:
                LOG.warning("mesh levels: cannot keep them in %s (%s): built again at the next start", path, e)

    def _end_child(self) -> None:
        with self._lock:
            child, self._child = self._child, None
        if child is not None:
            if child.is_alive():
                child.terminate()
            child.join(5.0)

    def _keep(self, index: int, levels: MeshLevels) -> bool:
        """With the lock held: keep frame ``index``'s levels within the budget; False (and off) when over it."""
        size = frame_nbytes(levels.mesh)
        if self._bytes + size > self.budget_bytes or size * self.frame_count > self.budget_bytes:
            self._stop(
                f"mesh levels: they need about {size * self.frame_count / 1e6:.0f} MB, over the "
                f"{self.budget_bytes / 1e6:.0f} MB budget: drawn at full detail"
            )
            return False
        freeze(levels)
        self._levels[index] = levels
        self._bytes += size
        return True

    def _stop(self, why: str) -> None:
        """With the lock held: drop every level and build no more (the child is ended by its reader)."""
        LOG.warning(why)
        self._off = True
        self._levels = {}
        self._bytes = 0

    def close(self) -> None:
        """Stop: the child, if building, is ended where it is (SIGTERM). Idempotent."""
        with self._lock:
            self._closed = True
            child = self._child
        if child is not None and child.is_alive():
            child.terminate()


def main(argv: list[str] | None = None) -> int:
    """``python -m server.render.mesh_levels_pool [ASSET] [--workers N]``: build ASSET's levels (default: the
    server's default asset, the demo) beside it."""
    import argparse
    import time

    from server.asset import TexturedMesh, VolumetricVideo, load
    from server.asset.default import default_asset_path

    parser = argparse.ArgumentParser(description="build an asset's mesh levels of detail beside it, ahead of serving")
    parser.add_argument("asset", nargs="?", help="the asset (default: the demo)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: the cores)")
    args = parser.parse_args(argv)
    asset = load(args.asset or default_asset_path())
    if not isinstance(asset, TexturedMesh | VolumetricVideo):
        print(f"{args.asset or 'the default asset'}: not a mesh asset, no levels to build")
        return 0
    t0 = time.perf_counter()
    path = build_beside(asset, args.workers)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
