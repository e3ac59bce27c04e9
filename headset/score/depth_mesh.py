"""Depth reprojection's grid mesh, the same maths as client_web/js/depth_mesh.js, and its rasterisation
as the browser draws it (xr_renderer.js ``drawMesh``).

One vertex per depth cell's centre plus the box's border ((rows + 2) x (cols + 2)), each at its cell's depth (empty
cells filled, viewport.filled_depth; a border vertex takes its nearest cell's). A vertex at eye pixel (px, py) of
the rendered eye is unprojected through the rendered projection to the point at that view-space distance (-z, m),
moved from the rendered eye to the world (head pose plus the eye's offset in the head frame) and into the display
eye, and projected with the display projection. Each grid square is two triangles, drawn in row-major order with no
depth test (a later triangle covers an earlier one, as GL draws them); each carries the vertex's quad coordinate
(u, v in 0..1 across the box, v up), interpolated perspective-correct.

Axes: WebXR's (right-handed, +y up, -z forward); positions in metres; quaternions (x, y, z, w), scalar last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from headset.score.viewport import filled_depth

Vec3 = tuple[float, float, float]
QuatXYZW = tuple[float, float, float, float]


@dataclass(frozen=True)
class EyePose:
    """A head pose and the eye's offset from the head (head axes, m), WebXR axes; orientation scalar last."""

    position_m: Vec3
    orientation_xyzw: QuatXYZW
    eye_offset_m: Vec3 = (0.0, 0.0, 0.0)


def _axis_stops(n: int) -> np.ndarray:
    """0, the n cell centres, 1: where the mesh's vertices lie across the box along an axis of n cells."""
    return np.concatenate([[0.0], (np.arange(n) + 0.5) / n, [1.0]])


def mesh_vertices(
    box_px: tuple[int, int, int, int],
    eye_size_px: tuple[int, int],
    depth_m: np.ndarray,
    projection_rendered: np.ndarray,
    rendered: EyePose,
    projection_display: np.ndarray,
    display: EyePose,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mesh for one eye: (clip (N, 4) float64 in the display eye's clip space, quad (N, 2) u, v (v up),
    triangles (T, 3) vertex indices in draw order). ``box_px``: (x, y, w, h), top-left origin; ``depth_m``:
    (rows, cols), 0 = no surface; projections in math notation (clip = P @ [x, y, z, 1])."""
    x, y, w, h = box_px
    eye_w, eye_h = eye_size_px
    rows, cols = depth_m.shape
    filled = filled_depth(depth_m)
    su, st = _axis_stops(cols), _axis_stops(rows)  # st: down from the box's top
    ci = np.clip(np.arange(cols + 2) - 1, 0, cols - 1)
    ri = np.clip(np.arange(rows + 2) - 1, 0, rows - 1)
    d = filled[ri[:, None], ci[None, :]].ravel()
    uu, tt = np.meshgrid(su, st)
    uu, tt = uu.ravel(), tt.ravel()
    ndc_x = 2.0 * (x + uu * w) / eye_w - 1.0
    ndc_y = 1.0 - 2.0 * (y + tt * h) / eye_h
    near = np.linalg.inv(projection_rendered) @ np.stack([ndc_x, ndc_y, -np.ones_like(uu), np.ones_like(uu)])
    p = near[:3] / near[3]
    p = p * (d / -p[2])  # at view-space distance d along -z
    r_r = Rotation.from_quat(rendered.orientation_xyzw).as_matrix()
    r_d = Rotation.from_quat(display.orientation_xyzw).as_matrix()
    world = np.asarray(rendered.position_m)[:, None] + r_r @ (p + np.asarray(rendered.eye_offset_m)[:, None])
    local = r_d.T @ (world - np.asarray(display.position_m)[:, None]) - np.asarray(display.eye_offset_m)[:, None]
    clip = (projection_display @ np.vstack([local, np.ones_like(uu)])).T
    quad = np.stack([uu, 1.0 - tt], axis=1)
    n = cols + 2
    i, j = np.meshgrid(np.arange(rows + 1), np.arange(cols + 1), indexing="ij")
    a = (i * n + j).ravel()
    b, c = a + 1, a + n
    tris = np.stack([np.stack([a, b, c], 1), np.stack([b, c + 1, c], 1)], axis=1).reshape(-1, 3)
    return clip, quad, tris


def rasterise(
    clip: np.ndarray, quad: np.ndarray, tris: np.ndarray, width_px: int, height_px: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangles drawn into a width x height viewport: per pixel (rows from the top) the quad coordinate u, v
    (float32, perspective-correct) and whether a triangle covers it; the last triangle covering a pixel centre
    wins. Triangles with a vertex at or behind the eye (w <= 0) are left out."""
    c32 = clip.astype(np.float32).astype(np.float64)  # the vertex buffer holds float32
    w = c32[:, 3]
    keep = np.all(w[tris] > 0, axis=1)
    tris = tris[keep]
    t_index = np.flatnonzero(keep)
    sx = (c32[:, 0] / np.where(w > 0, w, 1.0) * 0.5 + 0.5) * width_px  # window coordinates, y up
    sy = (c32[:, 1] / np.where(w > 0, w, 1.0) * 0.5 + 0.5) * height_px
    vx, vy = sx[tris], sy[tris]  # (T, 3)
    area = (vx[:, 1] - vx[:, 0]) * (vy[:, 2] - vy[:, 0]) - (vx[:, 2] - vx[:, 0]) * (vy[:, 1] - vy[:, 0])
    x0 = np.clip(np.ceil(vx.min(1) - 0.5), 0, width_px).astype(np.intp)
    x1 = np.clip(np.floor(vx.max(1) - 0.5), -1, width_px - 1).astype(np.intp)
    y0 = np.clip(np.ceil(vy.min(1) - 0.5), 0, height_px).astype(np.intp)
    y1 = np.clip(np.floor(vy.max(1) - 0.5), -1, height_px - 1).astype(np.intp)
    nx, ny = np.maximum(x1 - x0 + 1, 0), np.maximum(y1 - y0 + 1, 0)
    nx[area == 0] = 0
    counts = nx * ny
    k = np.repeat(np.arange(len(tris)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    px = x0[k] + local % np.maximum(nx[k], 1)
    py = y0[k] + local // np.maximum(nx[k], 1)
    cx, cy = px + 0.5, py + 0.5
    tx, ty = vx[k], vy[k]

    def edge(i: int, j: int) -> np.ndarray:
        return (tx[:, j] - tx[:, i]) * (cy - ty[:, i]) - (ty[:, j] - ty[:, i]) * (cx - tx[:, i])

    b0, b1, b2 = edge(1, 2) / area[k], edge(2, 0) / area[k], edge(0, 1) / area[k]
    inside = (b0 >= 0) & (b1 >= 0) & (b2 >= 0)
    k, px, py, b0, b1, b2 = k[inside], px[inside], py[inside], b0[inside], b1[inside], b2[inside]
    pixel = py * width_px + px
    order = np.lexsort((t_index[k], pixel))  # by pixel, then draw order: the last of each pixel wins
    pixel, k, b = pixel[order], k[order], np.stack([b0, b1, b2], 1)[order]
    last = np.r_[pixel[1:] != pixel[:-1], True] if len(pixel) else np.zeros(0, bool)  # nothing of it in the eye
    pixel, k, b = pixel[last], k[last], b[last]
    inv_w = 1.0 / w[tris[k]]  # (P, 3)
    bw = b * inv_w
    q = quad.astype(np.float32).astype(np.float64)[tris[k]]  # (P, 3, 2)
    uv = (bw[..., None] * q).sum(1) / bw.sum(1, keepdims=True)
    u = np.zeros(width_px * height_px, np.float32)
    v = np.zeros(width_px * height_px, np.float32)
    covered = np.zeros(width_px * height_px, bool)
    u[pixel], v[pixel], covered[pixel] = uv[:, 0], uv[:, 1], True
    flip = (slice(None, None, -1), slice(None))  # window rows (y up) -> rows from the top
    shape = (height_px, width_px)
    return u.reshape(shape)[flip], v.reshape(shape)[flip], covered.reshape(shape)[flip]
