"""Texture images: read and validate (RGB uint8, row 0 at the top)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from server.asset.errors import AssetError


def read_texture(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of the image at ``path``; AssetError when missing, truncated or not an image."""
    if not path.is_file():
        raise AssetError(path, "texture image not found")
    try:
        with Image.open(path) as img:
            img.load()
            rgb = np.asarray(img.convert("RGB"), dtype=np.uint8)
    except NotImplementedError as exc:  # Pillow's word for a DDS or TGA compression it has no decoder for
        raise AssetError(path, f"an image in an encoding vvcast cannot decode ({exc}); save it as PNG") from None
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise AssetError(path, f"not a readable image (truncated or corrupt?): {exc}") from None
    if rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise AssetError(path, f"empty texture image {rgb.shape}")
    return np.ascontiguousarray(rgb)
