"""Wavefront OBJ frames: ``v`` (optionally with r g b in [0, 1], as MeshLab writes vertex colours), ``vt``,
``f`` (triangles or polygons, fan-triangulated; ``v``, ``v/vt``, ``v//vn``, ``v/vt/vn``; negative indices
relative), the texture from the ``mtllib``'s ``map_Kd`` or an image with the frame's name beside it.

Parsing is numpy's C text reader on the lines of each kind (several times faster than a line-by-line parser on
100k-triangle frames); anything unusual falls back to a general per-line path with the same results.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from server.asset.errors import AssetError
from server.asset.importers import textures
from server.asset.importers.packing import Cell, pack
from server.asset.importers.source import SourceFrame, classify


def _floats(lines: list[bytes], path: Path, what: str, kind: str) -> np.ndarray:
    """(len(lines), k) float array of the numbers after each line's keyword (k from the first line)."""
    if not lines:
        return np.zeros((0, 3), np.float32)
    k = len(lines[0].split()) - 1
    try:
        arr = np.loadtxt(lines, dtype=np.float64, usecols=range(1, k + 1), ndmin=2, comments=None)
    except ValueError:
        # rows of different lengths (e.g. 'vt u v' and 'vt u v w'): take the common leading columns
        rows = [line.split()[1:] for line in lines]
        k = min(len(r) for r in rows)
        try:
            arr = np.array([r[:k] for r in rows], dtype=np.float64)
        except ValueError as exc:
            raise AssetError(path, f"{what}: a '{kind}' line is not numbers ({exc})") from None
    return arr


def _corners_fast(lines: list[bytes]) -> tuple[np.ndarray, int] | None:
    """(M, 3, k) corner indices when every face is a triangle with the same token pattern, else None."""
    first = lines[0].split()
    if len(first) != 4:
        return None
    token = first[1]
    if b"//" in token:
        k, text = 2, b" ".join(lines).replace(b"//", b" ")
    else:
        k, text = token.count(b"/") + 1, b" ".join(lines)
        if k > 1:
            text = text.replace(b"/", b" ")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # older numpy warns (newer raises) when it stops at a bad token
            ints = np.fromstring(text.replace(b"f", b" "), dtype=np.int64, sep=" ")  # noqa: NPY201 (text mode)
    except ValueError:
        return None
    if ints.size != len(lines) * 3 * k:
        return None
    return ints.reshape(len(lines), 3, k), k


def _corners_general(lines: list[bytes], path: Path, what: str) -> tuple[np.ndarray, int, np.ndarray]:
    """Per-line path: polygons fan-triangulated, missing vt/vn as 0 (a 1-based index of 0 means none); also
    each triangle's line."""
    tris: list[list[list[int]]] = []
    tri_line: list[int] = []
    k = 1
    for n, line in enumerate(lines):
        corners = []
        for tok in line.split()[1:]:
            parts = tok.split(b"/")
            try:
                corners.append([int(x) if x else 0 for x in parts])
            except ValueError:
                raise AssetError(path, f"{what}: bad face index {tok!r} in line {line[:60]!r}") from None
            k = max(k, len(parts))
        if len(corners) < 3:
            raise AssetError(path, f"{what}: a face with fewer than 3 vertices: {line[:60]!r}")
        for i in range(1, len(corners) - 1):
            tris.append([corners[0], corners[i], corners[i + 1]])
            tri_line.append(n)
    out = np.zeros((len(tris), 3, k), dtype=np.int64)
    for t, tri in enumerate(tris):
        for c, corner in enumerate(tri):
            out[t, c, : len(corner)] = corner
    return out, k, np.asarray(tri_line, dtype=np.int64)


def _resolve(idx: np.ndarray, count: int, path: Path, what: str, kind: str) -> np.ndarray:
    """1-based (negative: relative to the end) OBJ indices -> 0-based, range-checked."""
    out = np.where(idx < 0, idx + count, idx - 1)
    if len(out) and (out.min() < 0 or out.max() >= count):
        bad = idx[(out < 0) | (out >= count)][0]
        raise AssetError(path, f"{what}: a face refers to {kind} {int(bad)}, but there are {count} (1..{count})")
    return out


def _materials(path: Path, mtllibs: list[bytes], what: str) -> dict[bytes, Cell]:
    """Every material of the libraries: its ``map_Kd`` image, or else its ``Kd`` colour."""
    out: dict[bytes, Cell] = {}
    for lib in mtllibs:
        mtl = path.parent / lib.decode("utf-8", "replace")
        if not mtl.is_file():
            raise AssetError(mtl, f"{what}: material library named by {path.name} not found")
        current = b""
        for raw in mtl.read_bytes().splitlines():
            line = raw.strip()
            low = line.lower()
            if line.startswith(b"newmtl"):
                current = line[6:].strip()
                out[current] = Cell(current.decode("utf-8", "replace"))
            elif low.startswith(b"map_kd"):
                rest = line[6:].strip().split()
                # options such as -s 1 1 1 come first; the file name is what is left at the end
                name = rest[-1] if rest else b""
                image = (mtl.parent / name.decode("utf-8", "replace").replace("\\", "/")).resolve()
                out[current] = replace(out.get(current, Cell(current.decode("utf-8", "replace"))), image=image)
            elif low.startswith(b"kd ") and current in out:
                try:
                    rgb = [float(x) for x in line.split()[1:4]]
                except ValueError:
                    continue
                if len(rgb) == 3:
                    colour = tuple(int(round(min(max(c, 0.0), 1.0) * 255)) for c in rgb)
                    out[current] = replace(out[current], colour=colour)
    return out


def _material_textures(materials: dict[bytes, Cell], used: list[bytes]) -> list[Path]:
    """The distinct ``map_Kd`` images of the materials the faces use (all materials when none is named)."""
    maps = {name: m.image for name, m in materials.items() if m.image is not None}
    wanted = [maps[m] for m in dict.fromkeys(used) if m in maps] if used else list(maps.values())
    return list(dict.fromkeys(wanted))


def _face_materials(objs: np.ndarray, c0: np.ndarray, f_mask: np.ndarray) -> list[bytes | None]:
    """The material (``usemtl``) each ``f`` line is under, in the order of the ``f`` lines."""
    at, names = [], []
    for i in np.flatnonzero(c0 == ord("u")):
        parts = objs[i].split(None, 1)
        if objs[i][:7] == b"usemtl " and len(parts) > 1:
            at.append(i)
            names.append(parts[1].strip())
    which = np.searchsorted(np.asarray(at, dtype=np.int64), np.flatnonzero(f_mask), side="right") - 1
    return [names[w] if w >= 0 else None for w in which.tolist()]


def _packed(
    path: Path,
    what: str,
    positions: np.ndarray,
    colours: np.ndarray | None,
    vi: np.ndarray,
    corners: np.ndarray,
    vt: np.ndarray,
    tri_material: list[bytes | None],
    materials: dict[bytes, Cell],
) -> SourceFrame:
    """A frame whose materials use several images: packed into one texture (packing.py)."""
    cells: list[Cell] = []
    cell_of: dict[object, int] = {}
    tri_cell = np.empty(len(tri_material), dtype=np.int64)
    for t, name in enumerate(tri_material):
        m = materials.get(name) if name is not None else None
        m = m or Cell(name.decode("utf-8", "replace") if name else "(none)")
        key = m.image if m.image is not None else m.colour
        if key not in cell_of:
            if m.image is not None and not m.image.is_file():
                raise AssetError(m.image, f"{what}: texture image of material {m.name!r} ({path.name}) not found")
            cell_of[key] = len(cells)
            cells.append(m)
        tri_cell[t] = cell_of[key]
    raw = corners[..., 1].ravel()
    ti = np.full(len(raw), -1, dtype=np.int64)
    ti[raw != 0] = _resolve(raw[raw != 0], len(vt), path, what, "texture coordinate")
    corner_uv = np.where((ti >= 0)[:, None], vt[np.maximum(ti, 0)], 0.5)
    packed = pack(positions, colours, vi, corner_uv, np.repeat(tri_cell, 3), cells, path, what)
    return classify(path, what, packed.positions, packed.faces, packed.uv, packed.colours, packed.texture)


def read_obj(path: Path, what: str = "frame") -> SourceFrame:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AssetError(path, f"{what}: unreadable ({exc})") from None
    if b"\0" in data[:4096]:
        raise AssetError(path, f"{what}: not an OBJ text file")
    lines = data.split(b"\n")
    # classify every line by its first two bytes at once (numpy), then pick each kind's lines out in one go
    buf = np.frombuffer(data + b"\n\n", dtype=np.uint8)
    starts = np.concatenate([[0], np.flatnonzero(buf[: len(data)] == 10) + 1])
    c0, c1, c2 = buf[starts], buf[starts + 1], buf[np.minimum(starts + 2, len(buf) - 1)]
    blank1 = (c1 == 32) | (c1 == 9)
    objs = np.array(lines, dtype=object)
    v_lines = objs[(c0 == ord("v")) & blank1].tolist()
    vt_lines = objs[(c0 == ord("v")) & (c1 == ord("t")) & ((c2 == 32) | (c2 == 9))].tolist()
    f_lines = objs[(c0 == ord("f")) & blank1].tolist()
    rest = objs[(c0 == ord("m")) | (c0 == ord("u"))].tolist()
    mtllibs = [ln.split(None, 1)[1].strip() for ln in rest if ln[:7] == b"mtllib " and len(ln.split(None, 1)) > 1]
    used = [ln.split(None, 1)[1].strip() for ln in rest if ln[:7] == b"usemtl " and len(ln.split(None, 1)) > 1]
    if not v_lines:
        raise AssetError(path, f"{what}: empty (an OBJ with no 'v' lines)")
    v = _floats(v_lines, path, what, "v")
    if v.shape[1] < 3:
        raise AssetError(path, f"{what}: 'v' lines with fewer than 3 numbers")
    positions = v[:, :3]
    colours = None
    if v.shape[1] >= 6:
        rgb = v[:, 3:6]
        colours = np.clip(np.round(rgb * 255.0 if rgb.max() <= 1.0 else rgb), 0, 255).astype(np.uint8)
    if not f_lines:
        return classify(path, what, positions, None, None, colours, None)
    fast = _corners_fast(f_lines)
    if fast is not None:
        corners, k = fast
        tri_line = np.arange(len(f_lines))
    else:
        corners, k, tri_line = _corners_general(f_lines, path, what)
    vi = _resolve(corners[..., 0].ravel(), len(positions), path, what, "vertex")
    tex = None
    uv = None
    if k >= 2 and vt_lines:
        materials = _materials(path, mtllibs, what)
        maps = _material_textures(materials, used)
        if len(maps) > 1 and not used:
            raise AssetError(
                path,
                f"{what}: its material libraries hold {len(maps)} texture images, but no face names a material "
                "(usemtl); export it with its materials assigned, or with one texture",
            )
        if len(maps) > 1:  # several images: which faces use which, packed into one texture if it is more than one
            face_material = _face_materials(objs, c0, (c0 == ord("f")) & blank1)
            tri_material = [face_material[i] for i in tri_line.tolist()]
            maps = _material_textures(materials, [m for m in dict.fromkeys(tri_material) if m is not None])
            if len(maps) > 1:
                vt = _floats(vt_lines, path, what, "vt")[:, :2]
                return _packed(path, what, positions, colours, vi, corners, vt, tri_material, materials)
    if k >= 2 and vt_lines and (corners[..., 1] != 0).all():
        vt = _floats(vt_lines, path, what, "vt")[:, :2]
        ti = _resolve(corners[..., 1].ravel(), len(vt), path, what, "texture coordinate")
        tex = maps[0] if maps else textures.beside(path)
        if tex is None and colours is None:
            raise AssetError(
                path,
                f"{what}: has texture coordinates but no texture image "
                "(no map_Kd in a material library, no image named like it)",
            )
        if tex is not None and not tex.is_file():
            raise AssetError(tex, f"{what}: texture image of {path.name} not found")
        if tex is not None:
            # one vertex per distinct (position, texture coordinate) pair, as the formats store them
            if np.array_equal(vi, ti) and len(vt) == len(positions):
                uv, faces = vt, vi.reshape(-1, 3)
            else:
                key = vi * len(vt) + ti
                uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
                faces = inverse.reshape(-1, 3)
                corner_v, corner_t = vi[first], ti[first]
                positions, uv = positions[corner_v], vt[corner_t]
                colours = None if colours is None else colours[corner_v]
            return classify(path, what, positions, faces, uv, colours, tex)
    return classify(path, what, positions, vi.reshape(-1, 3), None, colours, None)
