"""In-band frame tags: a 32-block black/white strip in the frame's top-left corner (spec: docs/frametag.md).

24-bit frame number (mod 2^24) then a CRC-8 (poly 0x07, init 0, no reflection, no xorout), MSB first.
"""

from __future__ import annotations

import numpy as np

N_BLOCKS = 32
NUMBER_BITS = 24
_CRC_POLY = 0x07


def block_side_px(height_px: int) -> int:
    """Block side b in pixels for a frame ``height_px`` high: ``max(8, 2 * floor(H / 120 + 0.5))``."""
    return max(8, 2 * int(np.floor(height_px / 120 + 0.5)))


def crc8(data: bytes) -> int:
    """CRC-8/SMBUS: polynomial 0x07, initial value 0, no reflection, no final xor."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _bits(number: int) -> np.ndarray:
    n = number % (1 << NUMBER_BITS)
    word = (n << 8) | crc8(n.to_bytes(3, "big"))
    return np.array([(word >> (N_BLOCKS - 1 - i)) & 1 for i in range(N_BLOCKS)], dtype=bool)


def fits(frame: np.ndarray) -> bool:
    """Whether a frame (H, W, 3) is large enough to carry a tag (at least 32*b wide and b high)."""
    h, w = frame.shape[:2]
    return fits_size(w, h)


def fits_size(width_px: int, height_px: int) -> bool:
    """Whether a ``width_px x height_px`` frame is large enough to carry a tag."""
    b = block_side_px(height_px)
    return width_px >= N_BLOCKS * b and height_px >= b


def _require_fits(width_px: int, height_px: int) -> int:
    """The block side for a frame that can carry the tag; ValueError when it is too small."""
    b = block_side_px(height_px)
    if not fits_size(width_px, height_px):
        raise ValueError(
            f"frametag.stamp: a {width_px}x{height_px} frame is too small for the tag ({N_BLOCKS * b}x{b} px)"
        )
    return b


def stamp(frame: np.ndarray, number: int) -> None:
    """Write the tag for ``number`` (taken mod 2^24) into ``frame`` (H, W, 3) uint8 RGB, in place.

    Raises ValueError when the frame is not (H, W, 3) uint8 or too small to carry the strip.
    """
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frametag.stamp: need an (H, W, 3) uint8 frame, got {frame.shape} {frame.dtype}")
    h, w = frame.shape[:2]
    b = _require_fits(w, h)
    strip = np.repeat(_bits(number).astype(np.uint8) * 255, b)  # (32*b,)
    frame[:b, : N_BLOCKS * b, :] = strip[None, :, None]


#: the tag's white and black in BT.601 video-range luma (what RGB 255 and 0 convert to), and the neutral chroma
LUMA_WHITE, LUMA_BLACK, CHROMA_NEUTRAL = 235, 16, 128


def stamp_yuv420(planes: tuple[np.ndarray, np.ndarray, np.ndarray], width_px: int, height_px: int, number: int) -> None:
    """``stamp`` for a YUV 4:2:0 frame of ``width_px x height_px`` in video range: Y (H, >= W), U and V (H/2, >= W/2)
    uint8 planes, in place. The blocks get the code values the stamped RGB frame converts to (white 235 or black
    16, chroma 128); the block side is even, so each block covers whole chroma samples."""
    b = _require_fits(width_px, height_px)
    y, u, v = planes
    bits = _bits(number).astype(np.uint8)
    y[:b, : N_BLOCKS * b] = np.repeat(LUMA_BLACK + bits * (LUMA_WHITE - LUMA_BLACK), b)[None, :]
    u[: b // 2, : N_BLOCKS * b // 2] = CHROMA_NEUTRAL
    v[: b // 2, : N_BLOCKS * b // 2] = CHROMA_NEUTRAL


def _decode_luma(luma: np.ndarray, b: int) -> int | None:
    """The number from the tag strip's luma rows ``lo .. lo + b/2`` (full range 0..255, float)."""
    lo, size = b // 4, b // 2
    blocks = luma.reshape(size, N_BLOCKS, b)[:, :, lo : lo + size]
    bits = blocks.mean(axis=(0, 2)) >= 128.0
    word = 0
    for bit in bits:
        word = (word << 1) | int(bit)
    n, crc = word >> 8, word & 0xFF
    return n if crc8(n.to_bytes(3, "big")) == crc else None


def decode_luma(y: np.ndarray, width_px: int, height_px: int, video_range: bool = True) -> int | None:
    """``decode`` from a decoded picture's luma plane ``y`` (H, >= W) uint8, without converting it to RGB: video
    range (16..235, as H.264 and VP8 streams carry it) unless ``video_range`` is False (0..255)."""
    if y.ndim != 2 or y.shape[0] < height_px or y.shape[1] < width_px or not fits_size(width_px, height_px):
        return None
    b = block_side_px(height_px)
    lo, size = b // 4, b // 2
    rows = y[lo : lo + size, : N_BLOCKS * b].astype(np.float32)
    if video_range:
        rows = (rows - LUMA_BLACK) * (255.0 / (LUMA_WHITE - LUMA_BLACK))
    return _decode_luma(rows, b)


def decode(frame: np.ndarray) -> int | None:
    """The frame number stamped in ``frame`` (H, W, 3) RGB, or None when there is no valid tag."""
    if frame.ndim != 3 or frame.shape[2] < 3 or not fits(frame):
        return None
    b = block_side_px(frame.shape[0])
    lo, size = b // 4, b // 2
    rows = frame[lo : lo + size, : N_BLOCKS * b, :3].astype(np.float32)
    return _decode_luma(rows @ np.array([0.299, 0.587, 0.114], dtype=np.float32), b)  # luma (size, 32*b)
