"""vvcast's own demo content and its generator (``vvcast assets build|check``). Placement: docs/assets.md.

The generated files are not committed: ``scripts/install.sh`` builds them, and :func:`default_asset_path`
builds them on first use when they are missing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.protocol.constants import DEFAULT_HEAD_POSITION_M
from server.render.camera import CONTENT_ANCHOR_M

DEMO_DIR = Path(__file__).resolve().parent / "demo"

#: Where the renderer puts the demo figure's local origin (its soles, between its feet), Unity frame, m
#: (server.render.camera.CONTENT_ANCHOR_M: the figure's centre at the standing eye height, 2 m ahead).
DEMO_ANCHOR_M = CONTENT_ANCHOR_M
#: A standing viewer's head (Unity frame, m) from which the demo figure is centred: the server's initial pose.
DEFAULT_HEAD_M = np.array(DEFAULT_HEAD_POSITION_M)


def default_asset_path(build_if_missing: bool = True) -> Path:
    """The demo volumetric video's manifest (``assets/demo/wave.json``), built here first if missing.

    Raises FileNotFoundError when it is missing and ``build_if_missing`` is False.
    """
    from assets.demo import VIDEO_NAME

    path = DEMO_DIR / VIDEO_NAME
    if not path.is_file():
        if not build_if_missing:
            raise FileNotFoundError(f"{path}: the demo asset is not built (run 'vvcast assets build')")
        from assets.demo import build

        build(DEMO_DIR)
    return path


def static_asset_path(kind: str = "drc") -> Path:
    """The demo's static figure: ``figure.drc`` (with figure.png) or ``figure.glb`` (kind 'drc' or 'glb')."""
    default_asset_path()
    return DEMO_DIR / f"figure.{kind}"
