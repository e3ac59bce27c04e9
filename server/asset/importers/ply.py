"""PLY frames (ASCII, binary little- and big-endian), as MeshLab, Blender, Open3D, trimesh and the 8i voxelized
bodies write them: a ``vertex`` element with x y z, optional colours (red green blue or r g b or diffuse_*;
uchar, ushort or float) and texture coordinates (s t, u v, texture_u texture_v or texture_s texture_t), and an
optional ``face`` element (vertex_indices or vertex_index; triangles or polygons, fan-triangulated), whose
per-face ``texcoord`` list (MeshLab's wedge coordinates) is accepted too. The texture is the header's
``comment TextureFile NAME`` or an image with the frame's name beside it. No faces: a point cloud.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from server.asset.errors import AssetError
from server.asset.importers import textures
from server.asset.importers.packing import Cell, pack
from server.asset.importers.source import SourceFrame, classify

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_COLOUR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name, self.count = name, count
        self.props: list[tuple[str, str, str | None]] = []  # (name, type, list count type or None)
        self.bare: list[str] = []  # property lines written without the 'property' keyword ("float x")


def _header(data: bytes, path: Path, what: str) -> tuple[str, list[_Element], list[str], int]:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise AssetError(path, f"{what}: not a PLY file (no 'ply' ... 'end_header' header)")
    body = data.index(b"\n", end) + 1 if b"\n" in data[end:] else len(data)
    fmt, elements, comments = "", [], []
    for raw in data[:end].decode("latin-1").splitlines()[1:]:
        parts = raw.split()
        if not parts:
            continue
        if parts[0] == "format" and len(parts) >= 2:
            fmt = parts[1]
        elif parts[0] in ("comment", "obj_info"):
            comments.append(raw.split(None, 1)[1] if len(parts) > 1 else "")
        elif parts[0] == "element" and len(parts) == 3:
            try:
                elements.append(_Element(parts[1], int(parts[2])))
            except ValueError:
                raise AssetError(path, f"{what}: bad PLY header line {raw!r}") from None
        elif parts[0] == "property" and elements:
            if len(parts) == 5 and parts[1] == "list" and parts[2] in _TYPES and parts[3] in _TYPES:
                elements[-1].props.append((parts[4], _TYPES[parts[3]], _TYPES[parts[2]]))
            elif len(parts) == 3 and parts[1] in _TYPES:
                elements[-1].props.append((parts[2], _TYPES[parts[1]], None))
            else:
                raise AssetError(path, f"{what}: bad PLY property line {raw!r}")
        elif parts[0] in _TYPES and len(parts) == 2 and elements:
            # "float x": the keyword left out (BuildingVolumes' converter); read only if the sizes agree with it
            elements[-1].props.append((parts[1], _TYPES[parts[0]], None))
            elements[-1].bare.append(raw.strip())
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise AssetError(path, f"{what}: unknown PLY format {fmt!r}")
    return fmt, elements, comments, body


def _binary_element(el: _Element, data: memoryview, pos: int, order: str, path: Path, what: str) -> tuple[dict, int]:
    """Read one binary element; returns ({property: array}, new position)."""
    if all(kind is None for _, _, kind in el.props):
        dtype = np.dtype([(n, order + t) for n, t, _ in el.props])
        size = dtype.itemsize * el.count
        if pos + size > len(data):
            raise AssetError(path, f"{what}: truncated PLY ({el.name} element needs {size} bytes)")
        rec = np.frombuffer(data, dtype=dtype, count=el.count, offset=pos)
        return {n: rec[n] for n, _, _ in el.props}, pos + size
    # list properties: try the common case of fixed list lengths (all triangles, 6 texcoords), check it, else walk
    first, fields, p = {}, [], pos
    for name, t, count_t in el.props:
        if count_t is None:
            fields.append((name, order + t))
            p += np.dtype(t).itemsize
            continue
        if p + np.dtype(count_t).itemsize > len(data):
            raise AssetError(path, f"{what}: truncated PLY ({el.name} element)")
        n = int(np.frombuffer(data, dtype=order + count_t, count=1, offset=p)[0])
        first[name] = n
        fields.append((name + "#n", order + count_t))
        fields.append((name, order + t, (n,)) if n else (name + "#empty", "u1", (0,)))
        p += np.dtype(count_t).itemsize + n * np.dtype(t).itemsize
    dtype = np.dtype(fields)
    size = dtype.itemsize * el.count
    if pos + size <= len(data):
        rec = np.frombuffer(data, dtype=dtype, count=el.count, offset=pos)
        if all((rec[name + "#n"] == n).all() for name, n in first.items()):
            out = {}
            for name, _, count_t in el.props:
                out[name] = rec[name] if (count_t is None or first[name]) else np.zeros((el.count, 0))
            return out, pos + size
    # variable lengths (polygons): walk the records
    out: dict[str, list] = {name: [] for name, _, _ in el.props}
    p = pos
    for _ in range(el.count):
        for name, t, count_t in el.props:
            if count_t is None:
                dt = np.dtype(order + t)
                if p + dt.itemsize > len(data):
                    raise AssetError(path, f"{what}: truncated PLY ({el.name} element)")
                out[name].append(np.frombuffer(data, dtype=dt, count=1, offset=p)[0])
                p += dt.itemsize
            else:
                ct, dt = np.dtype(order + count_t), np.dtype(order + t)
                if p + ct.itemsize > len(data):
                    raise AssetError(path, f"{what}: truncated PLY ({el.name} element)")
                n = int(np.frombuffer(data, dtype=ct, count=1, offset=p)[0])
                p += ct.itemsize
                if p + n * dt.itemsize > len(data):
                    raise AssetError(path, f"{what}: truncated PLY ({el.name} element)")
                out[name].append(np.frombuffer(data, dtype=dt, count=n, offset=p))
                p += n * dt.itemsize
    return {k: v for k, v in out.items()}, p


def _ascii_elements(elements: list[_Element], text: bytes, path: Path, what: str) -> dict[str, dict]:
    lines = text.split(b"\n")
    out: dict[str, dict] = {}
    at = 0
    for el in elements:
        rows = lines[at : at + el.count]
        at += el.count
        if len(rows) < el.count:
            raise AssetError(path, f"{what}: truncated PLY ({el.name}: {len(rows)} of {el.count} lines)")
        if all(kind is None for _, _, kind in el.props):
            if el.count == 0:
                out[el.name] = {n: np.zeros(0) for n, _, _ in el.props}
                continue
            arr = _integer_rows(rows, len(el.props))
            try:
                if arr is None:
                    arr = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None, usecols=range(len(el.props)))
            except ValueError as exc:
                raise AssetError(path, f"{what}: malformed {el.name} line in the PLY ({exc})") from None
            out[el.name] = {n: arr[:, i] for i, (n, _, _) in enumerate(el.props)}
            continue
        # rows with lists: fixed lengths fast path, else per row
        values: dict[str, list] = {n: [] for n, _, _ in el.props}
        try:
            k = len(rows[0].split()) if rows else 0
            arr = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None) if rows else np.zeros((0, k))
            fixed = arr.shape[1] == k
        except ValueError:
            fixed, arr = False, None
        if fixed and arr is not None and len(arr):
            col = 0
            for name, _, count_t in el.props:
                if count_t is None:
                    values[name] = arr[:, col]
                    col += 1
                else:
                    n = int(arr[0, col])
                    if not (arr[:, col] == n).all():
                        fixed = False
                        break
                    values[name] = arr[:, col + 1 : col + 1 + n]
                    col += 1 + n
        if not fixed:
            values = {n: [] for n, _, _ in el.props}
            for row in rows:
                try:
                    nums = [float(x) for x in row.split()]
                except ValueError:
                    raise AssetError(path, f"{what}: malformed {el.name} line {row[:60]!r}") from None
                col = 0
                for name, _, count_t in el.props:
                    if count_t is None:
                        values[name].append(nums[col] if col < len(nums) else np.nan)
                        col += 1
                    else:
                        n = int(nums[col]) if col < len(nums) else 0
                        values[name].append(np.asarray(nums[col + 1 : col + 1 + n]))
                        col += 1 + n
        out[el.name] = values
    return out


def _bare_mismatch(bare: list[str], comments: list[str], what: str, held: int) -> str:
    """The one line for a header whose keyword-less property lines the data does not agree with."""
    hint = "write it again with the 'property' keyword on every property line (as MeshLab, Open3D, CloudCompare do)"
    if any("Unity Geometry Streaming" in c for c in comments):
        hint = "it is a Geometry Sequence Converter frame: import its folder, whose sequence.json says what it holds"
    return (
        f"{what}: its header lists {len(bare)} properties without the 'property' keyword ({', '.join(bare[:4])}"
        f"{', ...' if len(bare) > 4 else ''}), and its {held:,} bytes of data do not agree with them; {hint}"
    )


def _check_bare_ascii(
    elements: list[_Element], text: bytes, bare: list[str], comments: list[str], path: Path, what: str
) -> None:
    """Every row of an element without lists has one number per property, keyword or not."""
    rows, at = text.split(b"\n"), 0
    for el in elements:
        chunk = rows[at : at + el.count]
        at += el.count
        if el.bare and all(kind is None for _, _, kind in el.props):
            if len(chunk) < el.count or any(len(r.split()) != len(el.props) for r in (chunk[0], chunk[-1]) if chunk):
                raise AssetError(path, _bare_mismatch(bare, comments, what, len(text)))


def _integer_rows(rows: list[bytes], columns: int) -> np.ndarray | None:
    """Rows of whole numbers (voxelised captures such as the 8i bodies write ``x y z r g b`` as integers) parsed at
    once, about 5x faster than the general float reader; None when any value is not an integer."""
    text = b" ".join(rows)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # older numpy warns (newer raises) when it stops at a non-integer
            values = np.fromstring(text, dtype=np.int64, sep=" ")  # noqa: NPY201 (text mode is not deprecated)
    except ValueError:
        return None
    if values.size != len(rows) * columns:
        return None
    return values.reshape(len(rows), columns).astype(np.float64)


def _pick(props: dict, groups: tuple[tuple[str, ...], ...]) -> tuple[str, ...] | None:
    for names in groups:
        if all(n in props for n in names):
            return names
    return None


def _triangles(lists, path: Path, what: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Faces as (M, 3) from a (M, 3) array or a list of polygons (fan-triangulated); the source polygon of
    each triangle and corner (for per-face texcoords), or None when all faces were triangles."""
    if isinstance(lists, np.ndarray) and lists.ndim == 2:
        if lists.shape[1] == 3:
            return lists.astype(np.int64), None
        if lists.shape[1] < 3:
            raise AssetError(path, f"{what}: faces with fewer than 3 vertices")
    tris, corner_of = [], []
    for fi, poly in enumerate(lists):
        poly = np.asarray(poly, dtype=np.int64)
        if len(poly) < 3:
            raise AssetError(path, f"{what}: face {fi} has fewer than 3 vertices")
        for i in range(1, len(poly) - 1):
            tris.append((poly[0], poly[i], poly[i + 1]))
            corner_of.append((fi, 0, i, i + 1))
    return np.array(tris, dtype=np.int64).reshape(-1, 3), np.array(corner_of, dtype=np.int64).reshape(-1, 4)


def _colour_u8(arrays: list[np.ndarray]) -> np.ndarray:
    c = np.stack([np.asarray(a) for a in arrays], axis=1)
    if np.issubdtype(c.dtype, np.floating):
        c = np.clip(np.round(c * 255.0 if np.nanmax(c, initial=0) <= 1.0 else c), 0, 255)
    elif c.dtype.itemsize > 1:
        c = c.astype(np.float64) * (255.0 / (np.iinfo(c.dtype).max if c.max(initial=0) > 255 else 255.0))
        c = np.clip(np.round(c), 0, 255)
    return c.astype(np.uint8)


def _texture_files(comments: list[str], path: Path) -> list[Path]:
    """The images of the header's ``comment TextureFile NAME`` lines (MeshLab's; several with ``texnumber``)."""
    out = []
    for c in comments:
        m = re.match(r"\s*TextureFile\s+(.+?)\s*$", c)
        if m:
            out.append(path.parent / m.group(1).replace("\\", "/"))
    return out


def _wedge_uv(wedge, faces: np.ndarray, corner_of: np.ndarray | None) -> np.ndarray:
    """Each triangle corner's coordinates from a per-face ``texcoord`` list (MeshLab's wedge coordinates)."""
    w = np.asarray(wedge, dtype=np.float64) if not isinstance(wedge, list) else None
    if corner_of is None and w is not None and w.shape == (len(faces), 6):
        return w.reshape(-1, 2)
    if corner_of is None:
        n = len(faces)
        corner_of = np.stack([np.arange(n), np.zeros(n, np.int64), np.ones(n, np.int64), np.full(n, 2)], 1)
    polys = (
        [np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in wedge] if w is None else list(w.reshape(len(w), -1, 2))
    )
    return np.array([polys[f][c] for f, *cs in corner_of for c in cs]).reshape(-1, 2)


def _packed(
    path: Path,
    what: str,
    positions: np.ndarray,
    colours: np.ndarray | None,
    faces: np.ndarray,
    corner_of: np.ndarray | None,
    corner_uv: np.ndarray,
    face: dict,
    files: list[Path],
) -> SourceFrame:
    """A frame with several TextureFile images, each face's named by its ``texnumber``: packed into one."""
    if "texnumber" not in face:
        raise AssetError(
            path,
            f"{what}: names {len(files)} textures (TextureFile) but its faces do not say which they use "
            "(no texnumber); export it from MeshLab with its texture numbers, or with one texture",
        )
    number = np.asarray(face["texnumber"], dtype=np.int64).ravel()
    tri = number if corner_of is None else number[corner_of[:, 0]]
    if len(tri) and (tri.min() < 0 or tri.max() >= len(files)):
        bad = int(tri.max()) if tri.max() >= len(files) else int(tri.min())
        raise AssetError(path, f"{what}: a face's texnumber is {bad}, but the header names {len(files)} textures")
    for f in files:
        if not f.is_file():
            raise AssetError(f, f"{what}: texture image named by {path.name} not found")
    cells = [Cell(f.name, image=f) for f in files]
    packed = pack(positions, colours, faces.ravel(), corner_uv, np.repeat(tri, 3), cells, path, what)
    return classify(path, what, packed.positions, packed.faces, packed.uv, packed.colours, packed.texture)


def read_ply(path: Path, what: str = "frame") -> SourceFrame:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AssetError(path, f"{what}: unreadable ({exc})") from None
    fmt, elements, comments, body = _header(data, path, what)
    bare = [line for el in elements for line in el.bare]
    if fmt == "ascii":
        if bare:
            _check_bare_ascii(elements, data[body:], bare, comments, path, what)
        parsed = _ascii_elements(elements, data[body:], path, what)
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        parsed, pos, view = {}, body, memoryview(data)
        try:
            for el in elements:
                parsed[el.name], pos = _binary_element(el, view, pos, order, path, what)
        except AssetError:
            if not bare:
                raise
            pos = -1
        if bare and pos != len(data):
            raise AssetError(path, _bare_mismatch(bare, comments, what, len(data) - body))
    vertex = parsed.get("vertex")
    if vertex is None or not all(n in vertex for n in ("x", "y", "z")):
        raise AssetError(path, f"{what}: no vertex element with x, y, z")
    positions = np.stack([np.asarray(vertex[n], dtype=np.float64) for n in ("x", "y", "z")], axis=1)
    if len(positions) == 0:
        raise AssetError(path, f"{what}: empty (0 vertices)")
    names = _pick(vertex, _COLOUR_NAMES)
    colours = _colour_u8([vertex[n] for n in names]) if names else None
    uv_names = _pick(vertex, _UV_NAMES)
    uv = np.stack([np.asarray(vertex[n], dtype=np.float64) for n in uv_names], axis=1) if uv_names else None
    face = parsed.get("face")
    faces = None
    if face is not None:
        key = "vertex_indices" if "vertex_indices" in face else "vertex_index" if "vertex_index" in face else None
        if key is None and len(next(iter(face.values()), [])):
            raise AssetError(path, f"{what}: face element has no vertex_indices list")
        if key is not None and len(face[key]):
            faces, corner_of = _triangles(face[key], path, what)
            if faces.min(initial=0) < 0 or faces.max(initial=0) >= len(positions):
                bad = int(faces.max()) if faces.max() >= len(positions) else int(faces.min())
                raise AssetError(
                    path,
                    f"{what}: a face refers to vertex {bad}, but there are {len(positions)} vertices "
                    f"(0..{len(positions) - 1})",
                )
            wedge = face.get("texcoord")
            corner_uv = None
            if uv is None and wedge is not None and len(wedge):
                corner_uv = _wedge_uv(wedge, faces, corner_of)
            files = _texture_files(comments, path)
            if len(files) > 1 and (uv is not None or corner_uv is not None):
                if corner_uv is None:
                    corner_uv = uv[faces.ravel()]
                return _packed(path, what, positions, colours, faces, corner_of, corner_uv, face, files)
            if corner_uv is not None:
                # one vertex per distinct (vertex, uv) pair
                vi = faces.ravel()
                q = np.round(corner_uv * (1 << 20)).astype(np.int64)
                key_rows = np.stack([vi, q[:, 0], q[:, 1]], axis=1)
                _, first, inverse = np.unique(key_rows, axis=0, return_index=True, return_inverse=True)
                faces = inverse.reshape(-1, 3)
                positions, uv = positions[vi[first]], corner_uv[first]
                colours = None if colours is None else colours[vi[first]]
    texture = None
    if faces is not None and uv is not None:
        files = _texture_files(comments, path)
        if files:
            texture = files[0]
            if not texture.is_file():
                raise AssetError(texture, f"{what}: texture image named by {path.name} not found")
        else:
            texture = textures.beside(path)
    return classify(path, what, positions, faces, uv, colours, texture)
