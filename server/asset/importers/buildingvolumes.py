"""Folders written by BuildingVolumes' Geometry Sequence Converter (the Unity/Unreal Geometry Sequence Player's
tool): one binary little-endian ``*.ply`` per frame, a ``sequence.json`` beside them, and for textured meshes one
``.dds`` (and ``.astc``) texture per frame (or one for all, ``textureMode`` 1).

The frames' PLY headers cannot be trusted: the converter lists the vertex's float lines without the ``property``
keyword and lists normals (and for meshes texture coordinates) whether or not the data holds them. What a vertex
holds is what the player reads, as ``sequence.json`` says (docs/assets.md): position float32 x3, normal float32 x3
when ``hasNormals``, texture coordinates float32 x2 when ``hasUVs``, colour RGBA uint8 x4 for a point cloud; with
``useCompression`` the floats are float16 (positions scaled by ``boundsSize`` about ``boundsCenter``) and the colour
RGB uint8 x3. A mesh's faces follow: uint8 3 and three uint32 indices each. ``headerSizes[i]``,
``verticeCounts[i]`` and ``indiceCounts[i]`` give frame i's header length and counts, frame i being the i-th
``.ply`` in the natural order of the names (the player's); every file's size is checked against them.

The converter has already mirrored x into Unity's left-handed frame (the project's: docs/conventions.md) and
reversed the triangles with it, so positions and faces are taken as stored; texture coordinates have v = 0 at the
bottom of the image and the DDS holds the image top row first, as the project's convention is.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from server.asset.errors import AssetError
from server.asset.importers.source import SourceFrame, classify
from server.asset.importers.textures import IMAGE_SUFFIXES

SEQUENCE_FILE = "sequence.json"
POINT, MESH, TEXTURED_MESH = 0, 1, 2  # sequence.json's geometryType
TEXTURE_NONE, TEXTURE_SINGLE, TEXTURE_PER_FRAME = 0, 1, 2  # its textureMode
DDS_HEADER_BYTES = 128  # what the player skips before a texture's data (texconv's DXT1 header)
FACE_BYTES = 13  # uint8 3 + uint32 x3


@dataclass(frozen=True)
class Sequence:
    """A converter folder as ``sequence.json`` describes it (units: bytes, counts; bounds in metres, Unity frame).

    ``frames`` are the ``.ply`` files in the player's order, ``textures`` the DDS files (one per frame, or one for
    the whole sequence), ``bounds_m`` the stated (lo, hi) box or None when the file has none that can be read."""

    directory: Path
    geometry: int
    has_normals: bool
    has_uvs: bool
    compressed: bool
    texture_mode: int
    frames: tuple[Path, ...]
    header_bytes: tuple[int, ...]
    vertex_counts: tuple[int, ...]
    index_counts: tuple[int, ...]
    textures: tuple[Path, ...] = ()
    texture_size: tuple[int, int] = (0, 0)
    texture_data_bytes: int = 0
    bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    version: str | None = None

    @property
    def vertex_bytes(self) -> int:
        """Bytes per vertex as the player reads them."""
        f = 2 if self.compressed else 4
        size = 3 * f + (3 * f if self.has_normals else 0) + (2 * f if self.has_uvs else 0)
        if self.geometry == POINT:
            size += 3 if self.compressed else 4
        return size

    def layout(self) -> str:
        """The vertex layout in words, for messages."""
        parts = ["position"] + (["normal"] if self.has_normals else [])
        parts += ["RGB" if self.compressed else "RGBA"] if self.geometry == POINT else []
        parts += ["s t"] if self.has_uvs else []
        return ", ".join(parts) + (" (float16)" if self.compressed else "")

    def index_of(self, path: Path) -> int:
        try:
            return self.frames.index(path)
        except ValueError:
            raise AssetError(path, f"not one of the frames {self.directory / SEQUENCE_FILE} describes") from None

    def texture_of(self, index: int) -> Path | None:
        if not self.textures:
            return None
        return self.textures[0] if self.texture_mode == TEXTURE_SINGLE else self.textures[index]


def natural_key(path: Path) -> str:
    """The player's file order: names compared with every run of digits padded to 9 places."""
    return re.sub(r"\d+", lambda m: m.group(0).zfill(9), path.name)


#: the fields that make a sequence.json the converter's (another tool's file of that name is left alone)
_SIGNATURE = ("verticeCounts", "headerSizes")


def find_sequence(frames: list[Path]) -> Sequence | None:
    """The converter folder the ``.ply`` frames are in, or None when there is no converter's ``sequence.json``
    beside them."""
    if not frames or frames[0].suffix.lower() != ".ply":
        return None
    directory = frames[0].parent
    if not (directory / SEQUENCE_FILE).is_file():
        return None
    return read_sequence(directory, required=False)


def _field(meta: dict, name: str, kind: type | tuple[type, ...], where: Path):
    if name not in meta:
        raise AssetError(where, f"has no {name!r} (is it a Geometry Sequence Converter sequence.json?)")
    value = meta[name]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise AssetError(where, f"{name!r} is {value!r}, not {getattr(kind, '__name__', kind)}")
    return value


def _flag(meta: dict, name: str, where: Path) -> bool:
    """An optional true/false (false when absent)."""
    value = meta.get(name, False)
    if not isinstance(value, bool):
        raise AssetError(where, f"{name!r} is {value!r}, not true or false")
    return value


def _number(meta: dict, name: str, default: int, where: Path) -> int:
    """An optional whole number (``default`` when absent)."""
    value = meta.get(name, default)
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise AssetError(where, f"{name!r} is {value!r}, not a non-negative whole number")
    return value


def _counts(meta: dict, name: str, where: Path) -> tuple[int, ...]:
    values = _field(meta, name, list, where)
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in values):
        raise AssetError(where, f"{name!r} holds something other than counts (non-negative whole numbers)")
    return tuple(values)


def _vector(value, where: Path, name: str) -> np.ndarray:
    if isinstance(value, dict):
        value = [value.get(k) for k in ("x", "y", "z")]
    arr = np.asarray(value, dtype=object)
    if arr.shape != (3,) or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in arr):
        raise AssetError(where, f"{name!r} is not three numbers: {value!r}")
    out = arr.astype(np.float64)
    if not np.isfinite(out).all():
        raise AssetError(where, f"{name!r} is not finite: {value!r}")
    return out


def _bounds(meta: dict, where: Path) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    """The stated box: ``boundsCenter``/``boundsSize`` (converter 1.2.1 on, as objects or lists), or the older
    ``maxBounds`` (max x y z then min x y z, with x's pair mirrored); None when neither is there."""
    if "boundsCenter" in meta and "boundsSize" in meta:
        centre = _vector(meta["boundsCenter"], where, "boundsCenter")
        half = np.abs(_vector(meta["boundsSize"], where, "boundsSize")) / 2  # one version wrote size x negated
        lo, hi = centre - half, centre + half
    elif "maxBounds" in meta:
        v = meta["maxBounds"]
        if not isinstance(v, list) or len(v) != 6:
            raise AssetError(where, f"'maxBounds' is not six numbers: {v!r}")
        a, b = _vector(v[:3], where, "maxBounds"), _vector(v[3:], where, "maxBounds")
        lo, hi = np.minimum(a, b), np.maximum(a, b)
    else:
        return None
    return tuple(lo.tolist()), tuple(hi.tolist())  # type: ignore[return-value]


def read_sequence(directory: Path, required: bool = True) -> Sequence | None:
    """Read and check ``sequence.json`` against the folder's files; AssetError (one line naming the file). A JSON
    object without the converter's per-frame lists is another tool's: None unless ``required``."""
    where = directory / SEQUENCE_FILE
    try:
        meta = json.loads(where.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise AssetError(where, f"unreadable ({exc})") from None
    except json.JSONDecodeError as exc:
        raise AssetError(where, f"not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    if not isinstance(meta, dict):
        raise AssetError(where, "not a JSON object")
    if not required and not any(name in meta for name in _SIGNATURE):
        return None
    geometry = _field(meta, "geometryType", int, where)
    if geometry not in (POINT, MESH, TEXTURED_MESH):
        raise AssetError(where, f"geometryType {geometry} is none of 0 (points), 1 (mesh), 2 (textured mesh)")
    if geometry == MESH:
        raise AssetError(
            where,
            "an untextured mesh sequence (geometryType 1): its vertices carry no colour to show; "
            "convert the source with its textures (a textured mesh, geometryType 2) or as a point cloud",
        )
    has_uvs = _field(meta, "hasUVs", bool, where)
    has_normals = _flag(meta, "hasNormals", where)  # converters before 1.2.0 wrote no normals and no flag
    compressed = _flag(meta, "useCompression", where)  # 1.2.2 on
    texture_mode = _number(meta, "textureMode", TEXTURE_NONE, where)
    headers = _counts(meta, "headerSizes", where)
    vertices = _counts(meta, "verticeCounts", where)
    indices = _counts(meta, "indiceCounts", where)
    frames = _files(directory, (".ply",))
    if not (len(headers) == len(vertices) == len(indices) == len(frames)):
        raise AssetError(
            where,
            f"describes {len(vertices)} frames (headerSizes {len(headers)}, indiceCounts {len(indices)}), "
            f"but the folder holds {len(frames)} .ply files: the player needs one for each",
        )
    if geometry == TEXTURED_MESH and not has_uvs:
        raise AssetError(where, "a textured mesh (geometryType 2) without texture coordinates (hasUVs false)")
    for i, n in enumerate(indices):
        if geometry != POINT and n % 3:
            raise AssetError(frames[i], f"frame {i}: sequence.json's indiceCounts[{i}] = {n} is not triangles")
    bounds = _bounds(meta, where)
    if compressed and bounds is None:
        raise AssetError(where, "useCompression without boundsCenter and boundsSize, which decode the positions")
    seq = Sequence(
        directory,
        geometry,
        has_normals,
        has_uvs,
        compressed,
        texture_mode,
        frames,
        headers,
        vertices,
        indices,
        bounds_m=bounds,
        version=meta.get("sequenceVersion") if isinstance(meta.get("sequenceVersion"), str) else None,
    )
    if geometry != TEXTURED_MESH:
        return seq
    return _with_textures(seq, meta, where)


def _with_textures(seq: Sequence, meta: dict, where: Path) -> Sequence:
    if seq.texture_mode not in (TEXTURE_SINGLE, TEXTURE_PER_FRAME):
        raise AssetError(where, f"a textured mesh with textureMode {seq.texture_mode} (1: one texture, 2: per frame)")
    wanted = 1 if seq.texture_mode == TEXTURE_SINGLE else len(seq.frames)
    dds = _files(seq.directory, (".dds",))
    if not dds:
        # converted without texture compression: the source images, where they are beside the frames
        images = _files(seq.directory, tuple(s for s in IMAGE_SUFFIXES if s != ".dds"))
        if len(images) == wanted:
            return replace(seq, textures=images)
        astc = _files(seq.directory, (".astc",))
        if astc:
            raise AssetError(
                seq.directory,
                f"holds its textures as ASTC only ({len(astc)} .astc files), which vvcast cannot decode: "
                "convert the sequence again with DDS textures ticked (the player's desktop format)",
            )
        raise AssetError(
            seq.directory, f"a textured mesh sequence without its textures (.dds files, or {wanted} images)"
        )
    if len(dds) < wanted or (seq.texture_mode == TEXTURE_PER_FRAME and len(dds) != wanted):
        raise AssetError(
            seq.directory,
            f"holds {len(dds)} .dds textures for {len(seq.frames)} frames (textureMode {seq.texture_mode})",
        )
    size = (_number(meta, "textureWidth", 0, where), _number(meta, "textureHeight", 0, where))
    data = _number(meta, "textureSizeDDS", 0, where)
    return replace(seq, textures=dds, texture_size=size, texture_data_bytes=data)


def _files(directory: Path, suffixes: tuple[str, ...]) -> tuple[Path, ...]:
    """The folder's files with one of ``suffixes``, in the player's order."""
    return tuple(
        sorted((p for p in directory.iterdir() if p.suffix.lower() in suffixes and p.is_file()), key=natural_key)
    )


def _header_counts(data: bytes, path: Path, what: str) -> tuple[int, dict[str, int]]:
    """The header's length and its elements' counts (the property lines are not read: they are not reliable)."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0 or data.find(b"\n", end) < 0:
        raise AssetError(path, f"{what}: not a PLY file (no 'ply' ... 'end_header' header)")
    text = data[:end].decode("latin-1")
    if "binary_little_endian" not in text:
        raise AssetError(path, f"{what}: not a binary little-endian PLY, as the converter writes")
    counts = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "element" and parts[2].isdigit():
            counts[parts[1]] = int(parts[2])
    return data.index(b"\n", end) + 1, counts


def read_frame(seq: Sequence, path: Path, what: str) -> SourceFrame:
    """Frame ``path`` of the sequence, its layout from sequence.json and checked against the file."""
    i = seq.index_of(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AssetError(path, f"{what}: unreadable ({exc})") from None
    header, counts = _header_counts(data, path, what)
    nv, ni = seq.vertex_counts[i], seq.index_counts[i]
    nf = ni // 3 if seq.geometry != POINT else 0
    if header != seq.header_bytes[i] or counts.get("vertex") != nv or counts.get("face", 0) != nf:
        raise AssetError(
            path,
            f"{what}: its header ({header} bytes, {counts.get('vertex')} vertices, {counts.get('face', 0)} faces) "
            f"is not the one sequence.json describes for frame {i} ({seq.header_bytes[i]} bytes, {nv} vertices, "
            f"{nf} faces): sequence.json belongs to another conversion",
        )
    vb = seq.vertex_bytes
    expected = header + nv * vb + nf * FACE_BYTES
    if len(data) != expected:
        raise AssetError(
            path,
            f"{what}: {len(data):,} bytes, but sequence.json says {expected:,} (a {header}-byte header, {nv:,} "
            f"vertices of {vb} bytes: {seq.layout()}"
            + (f", {nf:,} faces of {FACE_BYTES}" if nf else "")
            + "): the file is truncated or sequence.json belongs to another conversion",
        )
    if nv == 0:
        raise AssetError(path, f"{what}: empty (0 vertices)")
    positions, uv, colours = _vertices(seq, data, header, nv)
    faces = None
    if nf:
        rec = np.frombuffer(data, np.dtype([("n", "u1"), ("i", "<u4", (3,))]), count=nf, offset=header + nv * vb)
        if (rec["n"] != 3).any():
            bad = int(np.flatnonzero(rec["n"] != 3)[0])
            raise AssetError(path, f"{what}: face {bad} has {int(rec['n'][bad])} corners; the converter writes 3")
        faces = rec["i"].astype(np.int64)
    texture = None
    if seq.geometry == TEXTURED_MESH:
        texture = seq.texture_of(i)
        _check_texture(seq, texture, what)
    return classify(path, what, positions, faces, uv, colours, texture, right_handed=False)


def _vertices(seq: Sequence, data: bytes, offset: int, count: int):
    f = "<f2" if seq.compressed else "<f4"
    fields: list[tuple] = [("p", f, (3,))]
    if seq.has_normals:
        fields.append(("n", f, (3,)))
    if seq.geometry == POINT:
        fields.append(("c", "u1", (3 if seq.compressed else 4,)))
    if seq.has_uvs:
        fields.append(("uv", f, (2,)))
    rec = np.frombuffer(data, np.dtype(fields), count=count, offset=offset)
    positions = rec["p"].astype(np.float64)
    if seq.compressed:
        assert seq.bounds_m is not None
        lo, hi = np.asarray(seq.bounds_m[0]), np.asarray(seq.bounds_m[1])
        positions = positions * (hi - lo) + (lo + hi) / 2
    uv = rec["uv"].astype(np.float64) if seq.has_uvs and seq.geometry != POINT else None
    colours = rec["c"][:, :3] if seq.geometry == POINT else None
    return positions, uv, colours


def _check_texture(seq: Sequence, texture: Path | None, what: str) -> None:
    """The DDS holds as many bytes after its header as sequence.json says the player reads."""
    if texture is None:
        return
    try:
        size = texture.stat().st_size
    except OSError as exc:
        raise AssetError(texture, f"{what}: texture unreadable ({exc})") from None
    if seq.texture_data_bytes and size != DDS_HEADER_BYTES + seq.texture_data_bytes:
        w, h = seq.texture_size
        raise AssetError(
            texture,
            f"{what}: {size:,} bytes, but sequence.json says a {w}x{h} texture of {seq.texture_data_bytes:,} bytes "
            f"after the {DDS_HEADER_BYTES}-byte DDS header: all of a sequence's textures have one size and format",
        )


def bounds_notes(sequence: Sequence, box: tuple, scale: float, offset: np.ndarray) -> tuple[str, ...]:
    """A note when the frames reach outside the box sequence.json states (which converters before 1.2.1 wrote
    wrongly): the imported video's own bounds are the frames', so the stated box is only a check."""
    if sequence.bounds_m is None:
        return ()
    lo = np.asarray(sequence.bounds_m[0]) * scale + offset
    hi = np.asarray(sequence.bounds_m[1]) * scale + offset
    slack = 0.01 * float((hi - lo).max()) + 1e-3
    if (np.asarray(box[0]) >= lo - slack).all() and (np.asarray(box[1]) <= hi + slack).all():
        return ()
    return (
        f"the frames reach outside sequence.json's bounds ({np.round(lo, 3).tolist()} .. {np.round(hi, 3).tolist()} m);"
        " converters before 1.2.1 wrote them wrongly, and the frames' own are used",
    )
