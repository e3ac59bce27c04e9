"""Several textures of one frame (an OBJ's materials, a MeshLab PLY's ``texnumber``) packed side by side into one
texture, with each vertex's texture coordinates moved into its material's cell: the volumetric formats hold one
texture per frame.

Cells are equal rectangles on a near-square grid (row-major from the top-left), each texture resized to the
cell; a material with no image but a colour (an OBJ's ``Kd``) gets a cell of that colour. Coordinates are
clamped half a texel inside their cell so that filtering does not reach a neighbour. A texture that repeats
(coordinates outside 0..1) cannot share an atlas and is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.asset.errors import AssetError
from server.asset.importers import textures

#: the packed texture's largest side: the atlas video is at most this or (by default) 1024 anyway
MAX_PACKED_PX = 4096
#: coordinates this far outside 0..1 are taken as on the edge (exporters' rounding)
UV_SLACK = 1e-3


@dataclass(frozen=True)
class Cell:
    """One material's part of the packed texture: an image (a file, or decoded (H, W, 3) uint8 RGB), or a solid
    RGB colour (0..255)."""

    name: str
    image: Path | np.ndarray | None = None
    colour: tuple[int, int, int] = (204, 204, 204)  # the OBJ default diffuse 0.8 where no Kd is given


@dataclass(frozen=True)
class PackedMesh:
    positions: np.ndarray  # (N, 3)
    faces: np.ndarray  # (M, 3)
    uv: np.ndarray  # (N, 2), in the packed texture
    colours: np.ndarray | None  # (N, 3) or None
    texture: np.ndarray  # (H, W, 3) uint8 RGB, row 0 at the top


def _size(image: Path | np.ndarray, what: str) -> tuple[int, int]:
    """(width, height) of a cell's image."""
    if isinstance(image, np.ndarray):
        return image.shape[1], image.shape[0]
    return textures.image_size(image, what)


def grid(count: int) -> tuple[int, int]:
    """(columns, rows) of the near-square grid for ``count`` cells."""
    cols = math.ceil(math.sqrt(count))
    return cols, math.ceil(count / cols)


def pack(
    positions: np.ndarray,
    colours: np.ndarray | None,
    corner_vertex: np.ndarray,
    corner_uv: np.ndarray,
    corner_cell: np.ndarray,
    cells: list[Cell],
    path: Path,
    what: str,
) -> PackedMesh:
    """One vertex per distinct (vertex, coordinates, cell) of the triangles' corners (``corner_*``: 3 per
    triangle, in order), its coordinates moved into its cell of the packed texture."""
    cols, rows = grid(len(cells))
    sizes = [_size(c.image, what) for c in cells if c.image is not None]
    cell_w = max([w for w, _ in sizes], default=8)
    cell_h = max([h for _, h in sizes], default=8)
    scale = min(1.0, MAX_PACKED_PX / (cols * cell_w), MAX_PACKED_PX / (rows * cell_h))
    cell_w, cell_h = max(2, int(cell_w * scale)), max(2, int(cell_h * scale))
    for index, cell in enumerate(cells):
        if cell.image is None:
            continue
        uv = corner_uv[corner_cell == index]
        outside = (uv < -UV_SLACK) | (uv > 1 + UV_SLACK)
        if outside.any():
            u, v = uv[np.flatnonzero(outside.any(axis=1))[0]]
            raise AssetError(
                path,
                f"{what}: material {cell.name!r} repeats its texture (coordinates reach ({u:.3g}, {v:.3g}), outside "
                f"0..1), so its {len(cells)} textures cannot share one; bake them into one texture first "
                "(Blender: Bake to one image; MeshLab: Transfer: Vertex Attributes to Texture)",
            )
    q = np.round(corner_uv * (1 << 20)).astype(np.int64)
    key = np.stack([corner_vertex.astype(np.int64), q[:, 0], q[:, 1], corner_cell.astype(np.int64)], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    vertex, uv, cell = corner_vertex[first], corner_uv[first].astype(np.float64), corner_cell[first]
    half = np.array([0.5 / cell_w, 0.5 / cell_h])
    uv = np.clip(uv, half, 1 - half)
    col, row = cell % cols, cell // cols
    packed_uv = np.stack([(col + uv[:, 0]) / cols, (rows - 1 - row + uv[:, 1]) / rows], axis=1)
    atlas = np.zeros((rows * cell_h, cols * cell_w, 3), np.uint8)
    for index, c in enumerate(cells):
        r, k = divmod(index, cols)
        block = atlas[r * cell_h : (r + 1) * cell_h, k * cell_w : (k + 1) * cell_w]
        if c.image is None:
            block[:] = c.colour
        else:
            name = c.image if isinstance(c.image, Path) else path
            block[:] = textures.read_atlas(c.image, (cell_w, cell_h), what, name)
    return PackedMesh(
        positions[vertex],
        inverse.reshape(-1, 3),
        packed_uv,
        None if colours is None else colours[vertex],
        atlas,
    )
