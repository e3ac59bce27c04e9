"""The manifest shared by the volumetric formats (docs/assets.md): parsing with errors that name the file,
and the cache of validated videos (a video on disk is validated once per process, then reused while its files
are unchanged, so that every session of a server does not decode the whole sequence again)."""

from __future__ import annotations

import hashlib
import json
import threading
from pathlib import Path

from server.asset.errors import AssetError

FORMAT_NAME = "vvcast-volumetric"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
FRAME_DESCRIPTION = "unity (left-handed, +y up, +z forward), metres"


def manifest_path(path: Path) -> Path:
    """``path`` itself when it names a ``.json`` manifest, else ``path / manifest.json`` (a directory)."""
    return path if path.suffix.lower() == ".json" else path / MANIFEST


def field(manifest: dict, key: str, kind: type | tuple[type, ...], path: Path) -> object:
    if key not in manifest:
        raise AssetError(path, f"manifest has no {key!r} field")
    value = manifest[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise AssetError(path, f"manifest field {key!r} is {value!r}, not a {kind}")
    return value


def read_manifest(path: Path) -> tuple[Path, dict]:
    """(manifest path, its JSON object) for a volumetric video at ``path``, format and version checked."""
    mpath = manifest_path(path)
    if not mpath.is_file():
        raise AssetError(mpath, "manifest not found (a volumetric video is a directory with manifest.json)")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise AssetError(mpath, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    except UnicodeDecodeError as exc:
        raise AssetError(mpath, f"not UTF-8 text: {exc}") from None
    if not isinstance(manifest, dict):
        raise AssetError(mpath, "manifest is not a JSON object")
    if manifest.get("format") != FORMAT_NAME:
        raise AssetError(mpath, f"format is {manifest.get('format')!r}, expected {FORMAT_NAME!r}")
    if manifest.get("version") != FORMAT_VERSION:
        raise AssetError(mpath, f"version {manifest.get('version')!r} is not supported (only {FORMAT_VERSION})")
    return mpath, manifest


def file_sha256(path: Path) -> str:
    """sha256 of a file, read in 1 MiB blocks (memory independent of its size)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def _signature(paths: list[Path]) -> tuple:
    out = []
    for p in paths:
        st = p.stat()
        out.append((str(p.resolve()), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns))
    return tuple(out)


_LOCK = threading.Lock()
_VALIDATED: dict[tuple, object] = {}


def cached(paths: list[Path]) -> object | None:
    """The video validated earlier in this process from exactly these files (same inode, size, times), or None."""
    try:
        key = _signature(paths)
    except OSError:
        return None
    with _LOCK:
        return _VALIDATED.get(key)


def remember(paths: list[Path], video: object) -> None:
    key = _signature(paths)
    with _LOCK:
        if len(_VALIDATED) > 64:
            _VALIDATED.clear()
        _VALIDATED[key] = video
