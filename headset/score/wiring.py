"""The seen-picture score's place in a replay (headset.client): what ``vvcast replay --score`` asks for
(:class:`ScoreSetup`), the eyes it writes into the frames file, and the capture that the replay feeds."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from headset.score.capture import CaptureSettings, ScoreCapture, default_every
from headset.score.reference import AssetIdentity
from server import protocol as p


@dataclass(frozen=True)
class ScoreSetup:
    """``--score``: where the samples go (``RUN.score/``), one display period in ``every`` sampled (None: the
    default for the display rate, headset.score.capture.default_every), the content the server shows (for the
    references; None: the server's default asset), the client the headset stands for, and its display's refresh
    rate (None: the frame rate asked for)."""

    folder: Path
    every: int | None = None
    asset_path: Path | None = None
    reprojection: str = "rotation"
    background_rgba: tuple[float, float, float, float] | None = None  # VR background; None: AR passthrough
    display_hz: float | None = None  # the display's refresh rate (Hz); None: the frame rate asked for


def eyes_json(views: tuple[p.ViewSpec, ...], eye_width_px: int, height_px: int) -> list[dict[str, Any]]:
    """Each eye at its full requested size with the projection the server builds from its field of view
    (server/session/views.py), row-major, and its offset (Unity, m)."""
    from server.render.view import perspective

    out = []
    for spec in views:
        if spec.projection is not None:
            projection = [v for row in spec.projection for v in row]
        else:
            assert spec.vfov_deg is not None
            projection = perspective(spec.vfov_deg, eye_width_px / height_px).reshape(-1).tolist()
        out.append(
            {
                "width_px": eye_width_px,
                "height_px": height_px,
                "projection": projection,
                "vfov_deg": spec.vfov_deg,
                "eye_offset_m": list(spec.eye_offset_m),
            }
        )
    return out


def mono_views(vfov_deg: float) -> tuple[p.ViewSpec, ...]:
    """One centred view: a scored mono replay says its field of view in ``hello`` so that the reference uses it."""
    return (p.ViewSpec(None, vfov_deg, (0.0, 0.0, 0.0)),)


def start_capture(setup: ScoreSetup, hello: p.Hello, welcome: p.Welcome) -> ScoreCapture:
    """The capture of one replay, for the session its first ``hello`` / ``welcome`` opened; AssetError when the
    content cannot be read."""
    from headset.display import display_rate_hz
    from server.asset.default import default_asset_path

    asset = setup.asset_path if setup.asset_path is not None else default_asset_path()
    views = hello.views or ()
    stream = welcome.stream or {}
    display_hz = display_rate_hz(setup.display_hz, hello.fps, stream.get("fps_asked"), welcome.fps)
    settings = CaptureSettings(
        folder=setup.folder,
        every=setup.every or default_every(display_hz),
        display_hz=display_hz,
        eyes=eyes_json(views, hello.width // max(len(views), 1), hello.height),
        asset=AssetIdentity.of(asset.resolve()).to_json(),
        reprojection=setup.reprojection,
        background_rgba=setup.background_rgba,
        convention=hello.convention,
        origin_m=hello.origin_m,
    )
    return ScoreCapture(settings)
