"""The demo content generator behind ``vvcast assets build``: deterministic, a few seconds.

Writes into ``out`` (default: the package's ``assets/demo/``):
- ``wave.json`` + ``wave.meshes.bin`` + ``wave.texture.mp4``: the volumetric video, a waving humanoid,
  60 frames at 30 fps (2 s, loops seamlessly), about 23k triangles per frame, 512 x 512 atlas;
- ``wave.audio.ogg``: its soundtrack, a marker tone on every 15th frame over a quiet hum (server/asset/markers.py);
- ``figure.drc`` + ``figure.png``: the rest pose as a static textured Draco mesh;
- ``figure.glb``: the same as GLB with KHR_draco_mesh_compression.
Coordinates: the Unity frame, figure facing -z, soles on y = 0, body centred on x = z = 0 (asset-local). The
renderer places it in the world (docs/assets.md: DEMO_ANCHOR_M).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from assets.atlas import atlas_for_frame, base_atlas
from assets.humanoid import posed_mesh, rest_parts
from server.asset import atomic
from server.asset.audio import add_to_manifest, write_opus
from server.asset.draco import encode_mesh
from server.asset.glb import write_glb
from server.asset.markers import soundtrack
from server.asset.types import MeshFrame
from server.asset.volumetric import VolumetricVideo, write_volumetric

FPS = 30
FRAME_COUNT = 60
VIDEO_NAME = "wave.json"
AUDIO_NAME = "wave.audio.ogg"
STATIC_NAMES = ("figure.drc", "figure.png", "figure.glb")


def _frame(mesh_phase: float, parts: dict) -> MeshFrame:
    m = posed_mesh(mesh_phase, parts)
    return MeshFrame(m.positions_m.astype(np.float32), m.uv.astype(np.float32), m.faces)


def build(out: Path) -> list[Path]:
    """Build every demo asset into ``out``; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    parts = rest_parts()
    base = base_atlas()
    meshes = [_frame(i / FRAME_COUNT, parts) for i in range(FRAME_COUNT)]
    textures = [atlas_for_frame(i, FRAME_COUNT, base) for i in range(FRAME_COUNT)]
    video: VolumetricVideo = write_volumetric(out / VIDEO_NAME, meshes, textures, fps=FPS)
    add_to_manifest(out / VIDEO_NAME, write_opus(out / AUDIO_NAME, soundtrack(FRAME_COUNT, FPS)))
    rest = meshes[0]
    still = atlas_for_frame(0, FRAME_COUNT, base)
    # every file is replaced atomically: a running server keeps reading the old one while this rebuilds
    atomic.write_bytes(out / "figure.drc", encode_mesh(rest))
    atomic.replace_with(out / "figure.png", lambda tmp: Image.fromarray(still).save(tmp, format="PNG"))
    write_glb(out / "figure.glb", rest, still)
    return [out / VIDEO_NAME, video.mesh_file, video.texture_file, out / AUDIO_NAME, *(out / n for n in STATIC_NAMES)]
