"""The server's mesh levels of detail (server/render/mesh_levels_pool.py), no GL: built in a real child process at
the lowest priority, kept on disk and loaded from there by the next server, dropped when over the budget, rebuilt
when the kept file is damaged, and never waited for."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import assets
from server.asset import load
from server.render.mesh_levels_pool import MeshLevelsPool, _low_priority, cache_key, save
from server.render.mesh_lod import build_levels

WITHIN_S = 120.0


@pytest.fixture(scope="module")
def figure() -> Any:
    """The demo's static figure: one mesh, quick to decimate."""
    return load(assets.static_asset_path())


def _wait(pool: MeshLevelsPool, until: Any) -> None:
    deadline = time.monotonic() + WITHIN_S
    while not until() and time.monotonic() < deadline:
        time.sleep(0.05)


def test_built_in_the_background_then_kept_and_loaded(figure: Any, tmp_path: Path) -> None:
    pool = MeshLevelsPool(figure, cache_dir=tmp_path)
    assert pool.get(0) is None  # nothing before start
    pool.start()
    pool.start()  # idempotent
    try:
        _wait(pool, lambda: pool.get(0) is not None)
        built = pool.get(0)
        assert built is not None and pool.source == "built" and built.count >= 2
        expected = build_levels(figure.mesh)  # the child built what this process builds
        assert built.faces == expected.faces
        np.testing.assert_allclose(built.error_m, expected.error_m)
        assert not built.mesh.positions_m.flags.writeable  # shared by render threads
        _wait(pool, lambda: (tmp_path / f"{cache_key(figure)}.npz").exists())
    finally:
        pool.close()
    kept = tmp_path / f"{cache_key(figure)}.npz"
    assert kept.exists()
    again = MeshLevelsPool(figure, cache_dir=tmp_path)
    again.start()
    try:
        _wait(again, lambda: again.get(0) is not None)
        assert again.source == "cache" and again._child is None  # loaded: no child started
        loaded = again.get(0)
        assert loaded is not None and loaded.faces == built.faces
        np.testing.assert_array_equal(loaded.mesh.faces, built.mesh.faces)
        np.testing.assert_array_equal(loaded.mesh.uv, built.mesh.uv)
    finally:
        again.close()


def _rebuilt_despite(figure: Any, cache_dir: Path, caplog: pytest.LogCaptureFixture) -> list[str]:
    """Run a pool over ``cache_dir`` until it has the figure's levels; it built them: the warnings it logged."""
    pool = MeshLevelsPool(figure, cache_dir=cache_dir)
    with caplog.at_level(logging.WARNING, logger="vvcast.render"):
        pool.start()
        try:
            _wait(pool, lambda: pool.get(0) is not None)
        finally:
            pool.close()
    assert pool.source == "built"
    return [r.getMessage() for r in caplog.records]


def test_a_damaged_cache_is_rebuilt(figure: Any, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    kept = tmp_path / f"{cache_key(figure)}.npz"
    kept.write_bytes(b"not an npz")
    warnings = _rebuilt_despite(figure, tmp_path, caplog)
    assert any("unreadable" in w and str(kept) in w for w in warnings)


def test_levels_of_another_asset_are_refused(figure: Any, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A kept file whose frame count is not the asset's (a key collision, a hand-copied file) is not used."""
    levels = build_levels(figure.mesh)
    save(tmp_path / f"{cache_key(figure)}.npz", [levels, levels])
    assert any("levels of 2 frames" in w for w in _rebuilt_despite(figure, tmp_path, caplog))


def test_over_the_budget_nothing_is_kept(figure: Any, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    pool = MeshLevelsPool(figure, budget_bytes=1000, cache_dir=tmp_path)
    with caplog.at_level(logging.WARNING, logger="vvcast.render"):
        pool.start()
        try:
            _wait(pool, lambda: pool._off)
        finally:
            pool.close()
    assert pool._off and pool.get(0) is None and pool.nbytes == 0
    assert any("over the 0 MB budget" in r.getMessage() for r in caplog.records)
    assert not (tmp_path / f"{cache_key(figure)}.npz").exists()


def test_an_unwritable_cache_still_gives_levels(figure: Any, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache directory would go")
    pool = MeshLevelsPool(figure, cache_dir=blocked / "levels")
    with caplog.at_level(logging.WARNING, logger="vvcast.render"):
        pool.start()
        try:
            _wait(pool, lambda: pool.get(0) is not None)
            _wait(pool, lambda: any("cannot keep them" in r.getMessage() for r in caplog.records))
        finally:
            pool.close()
    assert pool.get(0) is not None and pool.source == "built"
    assert any("cannot keep them" in r.getMessage() for r in caplog.records)


def test_the_child_runs_at_the_lowest_priority() -> None:
    """The initializer the child runs: nice 19, so the streams keep the cores (checked in a forked process here)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        _low_priority()
        os._exit(0 if os.getpriority(os.PRIO_PROCESS, 0) == 19 else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_close_before_start_builds_nothing(figure: Any, tmp_path: Path) -> None:
    pool = MeshLevelsPool(figure, cache_dir=tmp_path)
    pool.close()
    pool.start()
    time.sleep(0.2)
    assert pool._child is None and pool.get(0) is None and not any(tmp_path.iterdir())


def test_close_ends_a_child_that_is_building(tmp_path: Path) -> None:
    """A server that stops while its levels are being built does not wait for them: the child is ended."""
    import shutil

    demo = assets.default_asset_path()
    copy = tmp_path / "demo"
    copy.mkdir()
    for part in demo.parent.glob(f"{demo.stem}.*"):  # the demo video, without the levels built ahead beside it
        shutil.copy(part, copy / part.name)
    video = load(copy / demo.name)  # 60 frames: seconds of building
    cache = tmp_path / "cache"
    pool = MeshLevelsPool(video, cache_dir=cache)
    pool.start()
    _wait(pool, lambda: pool.building)
    child = pool._child
    assert child is not None and pool.built < video.frame_count
    pool.close()
    child.join(10.0)
    assert not child.is_alive()
    _wait(pool, lambda: pool._child is None)
    assert not cache.exists() or not any(cache.iterdir()), "nothing kept from a build that did not finish"


def test_levels_built_ahead_beside_the_asset_are_used(tmp_path: Path) -> None:
    """``python -m server.render.mesh_levels_pool ASSET`` (what the install and the image run for the demo) writes
    the levels beside the asset; a server's pool then loads them from there and starts no child."""
    import shutil

    from server.render.mesh_levels_pool import beside_dir, main

    for name in ("figure.drc", "figure.png"):
        shutil.copy(assets.static_asset_path().parent / name, tmp_path / name)
    figure = load(tmp_path / "figure.drc")
    assert main([str(tmp_path / "figure.drc"), "--workers", "1"]) == 0
    ahead = beside_dir(figure) / f"{cache_key(figure)}.npz"
    assert ahead.exists() and ahead.parent == tmp_path / ".mesh-levels"
    cache = tmp_path / "user-cache"
    pool = MeshLevelsPool(figure, cache_dir=cache)
    pool.start()
    try:
        _wait(pool, lambda: pool.get(0) is not None)
        assert pool.source == "cache" and pool._child is None
    finally:
        pool.close()
    assert not cache.exists(), "nothing written to the user's cache"
