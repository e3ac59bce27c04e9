"""The server's cache of a volumetric video's decoded frames (server/render/frame_cache.py) and the read-ahead that
uses it (server/render/playback.py), on the demo video: no GL."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import assets
from server.asset import PointCloudFrame, load
from server.asset.types import PointFrame
from server.render.frame_cache import CacheFill, DecodedFrameCache, frame_nbytes
from server.render.playback import Prefetcher


@pytest.fixture(scope="module")
def video() -> Any:
    return load(assets.default_asset_path())


def _counting(prefetch: Prefetcher) -> list[int]:
    """Record the frames ``prefetch``'s reader decodes (the real reader, called through)."""
    decoded: list[int] = []
    real: Callable[..., Any] = prefetch._reader.frame

    def frame(index: int, *args: Any) -> Any:
        decoded.append(index)
        return real(index, *args)

    prefetch._reader.frame = frame  # type: ignore[method-assign]
    return decoded


def _play(prefetch: Prefetcher, count: int) -> list[Any]:
    return [prefetch.get(i) for i in range(count)]


def test_a_second_player_decodes_nothing(video: Any) -> None:
    """One loop fills the cache (79 MB for the demo); a second player of the video gets every frame from it,
    identical to what was decoded, read-only (the render threads share them)."""
    cache = DecodedFrameCache(video.frame_count, 256_000_000)
    first = Prefetcher(video, wait=True, cache=cache)
    decoded_first = _counting(first)
    frames = _play(first, video.frame_count)
    first.close()
    assert cache.complete and cache.enabled
    assert cache.bytes == sum(frame_nbytes(f) for f in frames)
    assert 50e6 < cache.bytes < 120e6
    assert sorted(set(decoded_first)) == list(range(video.frame_count))

    second = Prefetcher(video, wait=True, cache=cache)
    decoded_second = _counting(second)
    again = _play(second, 2 * video.frame_count)
    second.close()
    assert decoded_second == []
    for a, b in zip(frames, again, strict=False):
        assert a.index == b.index
        assert np.array_equal(a.mesh.positions_m, b.mesh.positions_m) and np.array_equal(a.texture, b.texture)
    assert not again[0].mesh.positions_m.flags.writeable and not again[0].texture.flags.writeable


def test_a_video_over_the_budget_is_decoded_as_played(video: Any) -> None:
    """All or nothing: a budget under the whole video keeps nothing (a cache holding part of a loop would make the
    sequential texture decoder jump every loop), and every frame is still decoded and shown."""
    cache = DecodedFrameCache(video.frame_count, 20_000_000)
    player = Prefetcher(video, wait=True, cache=cache)
    decoded = _counting(player)
    frames = _play(player, video.frame_count + 5)
    player.close()
    assert not cache.enabled and cache.bytes == 0 and not cache.complete
    assert [f.index for f in frames] == [*range(video.frame_count), *range(5)]
    assert decoded[: video.frame_count + 5] == [*range(video.frame_count), *range(5)]
    assert frames[3].mesh.positions_m.flags.writeable  # not kept, not frozen


def test_the_live_player_takes_kept_frames_at_once(video: Any) -> None:
    """wait=False (the server): a frame already kept is shown at once, never an older one meanwhile."""
    cache = DecodedFrameCache(video.frame_count, 256_000_000)
    filler = Prefetcher(video, wait=True, cache=cache)
    _play(filler, video.frame_count)
    filler.close()
    live = Prefetcher(video, wait=False, cache=cache)
    assert [live.get(i).index for i in (0, 1, 2, 7, 30, 59, 0)] == [0, 1, 2, 7, 30, 59, 0]
    live.close()


def _points(index: int, levels: int, n: int) -> PointCloudFrame:
    pts = PointFrame(np.zeros((n, 3), np.float32), np.zeros((n, 3), np.uint8))
    return PointCloudFrame(index, pts, levels, 0.01)


def test_levels_of_detail() -> None:
    """A point cloud's frame covers requests for as many levels or fewer; one with more levels replaces it."""
    cache = DecodedFrameCache(2, 10_000)
    cache.offer(0, _points(0, 2, 100))
    assert cache.get(0, 2) is not None and cache.get(0, 1) is not None and cache.get(0, 3) is None
    cache.offer(0, _points(0, 1, 50))  # fewer levels: the kept one stays
    assert cache.get(0).levels == 2
    cache.offer(0, _points(0, 3, 300))
    assert cache.get(0, 3).levels == 3 and cache.bytes == 300 * 15
    cache.offer(1, _points(1, 3, 400))  # 4500 + 6000 bytes > 10000: the whole video does not fit
    assert not cache.enabled and cache.get(0) is None and cache.bytes == 0


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="at least one frame"):
        DecodedFrameCache(0, 1)
    with pytest.raises(ValueError, match=">= 0 bytes"):
        DecodedFrameCache(3, -1)
    assert not DecodedFrameCache(3, 0).enabled


def test_prepare_runs_on_the_decoder_thread_and_its_frames_are_kept(video: Any) -> None:
    """The renderer's ``prepare`` (the content outline) runs on the decoder's thread, once per frame decoded, and
    the frames it returns are what the player hands out and what the cache keeps for the next player."""
    import threading

    from server.render.content_box import with_outline

    threads: list[str] = []

    def prepare(frame: Any) -> Any:
        threads.append(threading.current_thread().name)
        return with_outline(frame)

    cache = DecodedFrameCache(video.frame_count, 256_000_000)
    first = Prefetcher(video, wait=True, cache=cache, prepare=prepare)
    frames = _play(first, 3)
    first.close()
    assert all(f.outline_m is not None for f in frames)
    assert threads and all(name.startswith("vvcast-volumetric-decode") for name in threads)
    assert 3 <= len(threads) <= 4  # once per frame decoded: the three, and the one read ahead unless cancelled
    assert cache.get(1).outline_m is frames[1].outline_m


def test_the_fill_at_start_keeps_every_frame_with_its_outline(video: Any) -> None:
    """A server's start (CacheFill) decodes the whole video into the cache on its own thread, each frame with the
    outline a renderer's playback would give it, so that the first session's player decodes nothing."""
    from server.render.content_box import with_outline

    cache = DecodedFrameCache(video.frame_count, 256_000_000)
    fill = CacheFill(video, cache, with_outline).start()
    assert fill.join(60.0) and fill.error is None and fill.seconds is not None
    assert cache.complete
    expected = with_outline(video.reader().frame(17))
    kept = cache.get(17)
    assert np.array_equal(kept.mesh.positions_m, expected.mesh.positions_m)
    assert np.array_equal(kept.texture, expected.texture) and np.array_equal(kept.outline_m, expected.outline_m)
    player = Prefetcher(video, wait=False, cache=cache, prepare=with_outline)
    decoded = _counting(player)
    assert [player.get(i).index for i in (0, 1, 30, 59)] == [0, 1, 30, 59]
    player.close()
    assert decoded == []


def test_the_fill_stops_when_the_video_does_not_fit_or_when_closed(video: Any) -> None:
    """Over the budget the cache turns itself off at the first frame and the fill stops there, keeping nothing;
    a fill closed early stops after the frame it is decoding (the server's shutdown)."""
    small = DecodedFrameCache(video.frame_count, 20_000_000)
    fill = CacheFill(video, small).start()
    assert fill.join(60.0) and not small.enabled and small.bytes == 0
    cache = DecodedFrameCache(video.frame_count, 256_000_000)
    seen: list[int] = []

    def slow(frame: Any) -> Any:
        seen.append(frame.index)
        if len(seen) == 2:
            early.close(timeout_s=0.0)  # from its own thread: asks it to stop, does not wait for itself
        return frame

    early = CacheFill(video, cache, slow)
    early.start()
    assert early.join(60.0)
    assert seen == [0, 1] and not cache.complete and len(cache._frames) == 2


def test_the_server_fills_its_cache_as_it_starts(video: Any) -> None:
    """``create_app(fill_cache=True)`` (``vvcast serve``) starts the fill with the app; without it nothing is
    decoded before a session asks (the tests' apps)."""
    from server.config.server_config import ServerConfig
    from server.web.app import create_app
    from server.web.state import STATE

    app = create_app(ServerConfig(), asset=video, configure=False, fill_cache=True)
    factory = app[STATE].context.renderer_factory
    assert factory.cache_fill is not None and factory.cache_fill.join(60.0)
    assert factory.frame_cache.complete
    plain = create_app(ServerConfig(), asset=video, configure=False)
    assert plain[STATE].context.renderer_factory.cache_fill is None
