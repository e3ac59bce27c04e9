"""Texture images of source frames: found beside a frame, read with Pillow (any format it reads, DDS included),
and fitted to the fixed-size atlas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from server.asset.errors import AssetError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".dds", ".tga", ".bmp", ".tif", ".tiff", ".webp")


def beside(frame: Path) -> Path | None:
    """An image with the frame file's stem beside it (``f001.drc`` -> ``f001.png``/``.jpg``/...), or None."""
    for suffix in IMAGE_SUFFIXES:
        for candidate in (frame.with_suffix(suffix), frame.with_suffix(suffix.upper())):
            if candidate.is_file():
                return candidate
    return None


def undecodable(exc: Exception) -> str:
    """The message for an image in an encoding Pillow cannot decode (ASTC, BC6H, an unknown DDS FourCC)."""
    return (
        f"texture image unreadable: an encoding vvcast cannot decode ({exc}); "
        "save it as PNG or JPEG, or as DDS with DXT1, DXT5 or BC7"
    )


def image_size(path: Path, what: str) -> tuple[int, int]:
    """(width, height) of the image at ``path`` without decoding it."""
    try:
        with Image.open(path) as img:
            return img.size
    except FileNotFoundError:
        raise AssetError(path, f"{what}: texture image not found") from None
    except NotImplementedError as exc:  # Pillow's word for a DDS or TGA compression it has no decoder for
        raise AssetError(path, f"{what}: {undecodable(exc)}") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise AssetError(path, f"{what}: texture image unreadable: {exc}") from None


def read_atlas(texture: Path | np.ndarray, size: tuple[int, int], what: str, name: Path) -> np.ndarray:
    """The texture as an atlas frame: (height, width, 3) uint8 RGB for ``size`` = (width, height), row 0 at the
    top. A JPEG larger than the atlas is decoded at a reduced scale directly (Pillow's draft mode)."""
    w, h = size
    try:
        if isinstance(texture, np.ndarray):
            img = Image.fromarray(np.ascontiguousarray(texture[..., :3], dtype=np.uint8))
        else:
            img = Image.open(texture)
            if img.format == "JPEG" and (img.width > w or img.height > h):
                img.draft("RGB", (w, h))
            img.load()
        if img.mode != "RGB":
            img = img.convert("RGBA").convert("RGB") if "A" in img.getbands() or img.mode == "P" else img.convert("RGB")
        if img.size != (w, h):
            img = img.resize((w, h), Image.Resampling.BILINEAR, reducing_gap=2.0)
        out = np.asarray(img, dtype=np.uint8)
    except FileNotFoundError:
        raise AssetError(name, f"{what}: texture image not found") from None
    except NotImplementedError as exc:
        raise AssetError(name, f"{what}: {undecodable(exc)}") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise AssetError(name, f"{what}: texture image unreadable (truncated or corrupt?): {exc}") from None
    if out.shape != (h, w, 3):
        raise AssetError(name, f"{what}: texture decoded to shape {out.shape}")
    return np.ascontiguousarray(out)
