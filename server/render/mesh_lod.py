"""Levels of detail of a triangle mesh, and which one to draw: the coarsest whose deviation from the mesh, seen
from the content's nearest point, is at most ``max_error_px`` pixels of the frame being drawn.

On Mesa's llvmpipe a frame's cost at headset-class stream sizes is mostly the geometry's: setting up and binning
the demo's 23k triangles an eye, whatever the frame's size (docs/rendering.md). A content box streamed at a
fraction of the eye's pixels draws triangles smaller than a pixel; a coarser level looks the same there for a
fraction of the cost. The rule is the usual screen-space error test (3D Tiles' geometric error, Nanite's one
pixel), with the deviation measured, not guessed:

    level k is drawn when  error_m[k] * f_px / d_m <= max_error_px

``f_px``: the draw's focal length in pixels (``|P[1,1]| * h / 2`` for a draw ``h`` pixels high with projection
``P``); ``d_m``: the distance from the eye to the nearest point of the content's bounds (at least 0.25 m);
``error_m[k]``: the level's two-sided deviation from the original mesh (m), measured as below.

Levels are quadric edge-collapse decimations (``fast_simplification``, the Fast Quadric Mesh Simplification of
pyvista) to a half, a quarter, ... of the faces, with the mesh's open borders kept: a textured mesh's UV seams are
borders (its vertices are split there), so no collapse crosses a seam. A kept vertex moves to the quadric's best
place; its texture coordinate (and colour) is interpolated at its closest point on the original faces around the
vertices it replaced (on its own side of any seam), so the texture stays where it was on the surface.

The deviation: each new vertex's distance to the original surface and each original vertex's distance to the
level's, the largest of either (a symmetric vertex-to-surface Hausdorff distance; libigl's exact point-mesh
distance).

All levels sit in one mesh (level 0, the original, first; each level's vertices and faces after the one before,
its faces indexing its own vertices), so a renderer uploads one set of buffers per content frame and draws one
level's range of faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from server.asset.types import MeshFrame

#: each level keeps this share of the one before's faces ...
LEVEL_RATIO = 0.5
#: ... up to this many levels below the original ...
MAX_LEVELS = 3
#: ... while a level has at least this many faces
MIN_FACES = 256
#: a decimation that keeps more than this share of the faces asked to go (borders it may not collapse) ends the
#: chain: the level would cost nearly what the one before does
MIN_REDUCTION = 0.75
#: the default screen-space error bound (px of the frame drawn)
MAX_ERROR_PX = 1.0
#: the nearest the content is taken to be (m), as for a point cloud's levels
MIN_DISTANCE_M = 0.25


@dataclass(frozen=True)
class MeshLevels:
    """A mesh and its coarser levels in one MeshFrame.

    Attributes:
        mesh: every level's vertices and faces, level 0 (the original) first; faces index the whole array.
        faces: per level, (first face, face count) in ``mesh.faces``.
        error_m: per level, the bound on its deviation from level 0 (m); 0.0 for level 0.
    """

    mesh: MeshFrame
    faces: tuple[tuple[int, int], ...]
    error_m: tuple[float, ...]

    @property
    def count(self) -> int:
        return len(self.faces)

    def choose(self, px_per_m: float, max_error_px: float = MAX_ERROR_PX) -> int:
        """The coarsest level whose deviation looks ``max_error_px`` or less at ``px_per_m`` (the draw's focal
        length in pixels over the content's distance in m); 0 when none does."""
        level = 0
        for k, error_m in enumerate(self.error_m):
            if error_m * px_per_m <= max_error_px:
                level = k
        return level


def single_level(mesh: MeshFrame) -> MeshLevels:
    """``mesh`` as a MeshLevels of itself alone (no copy)."""
    return MeshLevels(mesh, ((0, len(mesh.faces)),), (0.0,))


def build_levels(
    mesh: MeshFrame, ratio: float = LEVEL_RATIO, max_levels: int = MAX_LEVELS, min_faces: int = MIN_FACES
) -> MeshLevels:
    """``mesh`` with up to ``max_levels`` coarser levels, each ``ratio`` of the faces of the one before. A mesh too
    small to decimate, or one that does not decimate (all borders), comes back as its single level."""
    import fast_simplification

    positions = np.ascontiguousarray(mesh.positions_m, dtype=np.float64)
    faces0 = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if len(faces0) == 0 or len(positions) == 0:
        return single_level(mesh)
    original = positions[faces0]  # (M, 3, 3)
    pos_parts = [np.asarray(mesh.positions_m, np.float32)]
    uv_parts = None if mesh.uv is None else [np.asarray(mesh.uv, np.float32)]
    col_parts = None if mesh.colours is None else [np.asarray(mesh.colours, np.uint8)]
    face_parts = [np.asarray(mesh.faces, np.uint32)]
    ranges = [(0, len(faces0))]
    errors = [0.0]
    vertex_base, face_base = len(positions), len(faces0)
    previous = len(faces0)
    for _ in range(max_levels):
        target = int(previous * ratio)
        if target < min_faces:
            break
        _, _, collapses = fast_simplification.simplify(
            positions, faces0, target_count=target, return_collapses=True, preserve_border=True
        )
        points, tri, cluster = fast_simplification.replay_simplification(positions, faces0, collapses)
        tri = np.asarray(tri, np.int64)
        if len(tri) == 0 or previous - len(tri) < MIN_REDUCTION * (previous - target):
            break
        points = np.asarray(points, np.float64)
        to_original_m = _distance_m(points, positions, faces0)
        to_level_m = _distance_m(positions, points, tri)
        face, at = _nearest_in_umbrella(points, np.asarray(cluster, np.int64), faces0, original)
        uv = _interpolate(mesh.uv, faces0, original, face, at)
        colours = _interpolate(mesh.colours, faces0, original, face, at)
        pos_parts.append(points.astype(np.float32))
        if uv_parts is not None:
            uv_parts.append(uv.astype(np.float32))
        if col_parts is not None:
            col_parts.append(np.clip(np.rint(colours), 0, 255).astype(np.uint8))
        face_parts.append((tri + vertex_base).astype(np.uint32))
        ranges.append((face_base, len(tri)))
        errors.append(float(max(to_original_m.max(), to_level_m.max())))
        vertex_base += len(points)
        face_base += len(tri)
        previous = len(tri)
    if len(ranges) == 1:
        return single_level(mesh)
    merged = MeshFrame(
        positions_m=np.concatenate(pos_parts),
        uv=None if uv_parts is None else np.concatenate(uv_parts),
        faces=np.concatenate(face_parts),
        colours=None if col_parts is None else np.concatenate(col_parts),
    )
    return MeshLevels(merged, tuple(ranges), tuple(errors))


def _distance_m(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each point's distance (m) to the surface ``(vertices, faces)`` (libigl's AABB tree: exact)."""
    import igl

    squared, _, _ = igl.point_mesh_squared_distance(points, vertices, faces)
    return np.sqrt(squared)


def _nearest_in_umbrella(
    points: np.ndarray, cluster: np.ndarray, faces0: np.ndarray, original: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each new vertex, the original face nearest to it among those around the vertices it replaced, and the
    closest point on it. Not the nearest face of the whole mesh: at a UV seam the mesh has two vertices in one
    place, one per side of the atlas, and the nearest face could be the other side's; the vertices one replaced
    are all on its own side (no collapse crosses a border)."""
    vertex = cluster[faces0].ravel()  # each face's corners' new vertices, a pair per corner
    face = np.repeat(np.arange(len(faces0)), 3)
    keep = vertex >= 0
    vertex, face = vertex[keep], face[keep]
    closest = trimesh.triangles.closest_point(original[face], points[vertex])
    distance = np.linalg.norm(closest - points[vertex], axis=1)
    order = np.lexsort((distance, vertex))  # by vertex, nearest first
    first = order[np.r_[True, vertex[order[1:]] != vertex[order[:-1]]]]
    best_face = np.zeros(len(points), np.int64)
    best_point = np.array(points, dtype=np.float64)
    best_face[vertex[first]] = face[first]
    best_point[vertex[first]] = closest[first]
    return best_face, best_point


def _interpolate(
    values: np.ndarray | None, faces: np.ndarray, triangles: np.ndarray, face: np.ndarray, at: np.ndarray
) -> np.ndarray | None:
    """Per-vertex ``values`` interpolated at the points ``at`` on the triangles ``face`` (barycentric; a
    degenerate triangle takes its corners' mean)."""
    if values is None:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        bary = trimesh.triangles.points_to_barycentric(triangles[face], at)
    bary = np.where(np.isfinite(bary), bary, 1.0 / 3.0).clip(0.0, 1.0)
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-12)
    corners = np.asarray(values, np.float64)[faces[face]]  # (V, 3, C)
    return np.einsum("vk,vkc->vc", bary, corners)
