"""YUV 4:2:0 as the encoder takes it, and which renderer converts on the GPU: no GL here (the pass itself is
server/render/yuv_pass.py, whose docstring gives the matrix). ``rgb_to_yuv420`` is the numpy reference, the test
oracle of the pass."""

from __future__ import annotations

import numpy as np

#: BT.601 video range, rows Y, Cb, Cr; columns R, G, B (0..1) -> code values 0..255 before the offsets
BT601_LIMITED = np.array(
    [[65.481, 128.553, 24.966], [-37.797, -74.203, 112.0], [112.0, -93.786, -18.214]], dtype=np.float64
)
OFFSETS = np.array([16.0, 128.0, 128.0])


def rgb_to_yuv420(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The numpy reference: (H, W, 3) uint8 RGB (H, W even) -> Y (H, W), Cb and Cr (H/2, W/2), uint8."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] % 2 or rgb.shape[1] % 2:
        raise ValueError(f"rgb_to_yuv420: need an (H, W, 3) frame with H and W even, got {rgb.shape}")
    x = rgb.astype(np.float64) / 255.0
    h, w = rgb.shape[:2]
    box = x.reshape(h // 2, 2, w // 2, 2, 3).mean(axis=(1, 3))
    y = x @ BT601_LIMITED[0] + OFFSETS[0]
    cb = box @ BT601_LIMITED[1] + OFFSETS[1]
    cr = box @ BT601_LIMITED[2] + OFFSETS[2]
    return tuple(np.clip(np.rint(p), 0, 255).astype(np.uint8) for p in (y, cb, cr))  # type: ignore[return-value]


#: GL_RENDERER names of Mesa's software rasterisers, where swscale converts faster than this pass
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "lavapipe")


def use_gpu_conversion(gl_renderer: str) -> bool:
    """Whether frames rendered by ``gl_renderer`` (GL_RENDERER) are converted by this pass: on hardware GPUs."""
    name = gl_renderer.lower()
    return not any(soft in name for soft in SOFTWARE_RENDERERS)


def fits(width: int, height: int) -> bool:
    """Whether a ``width x height`` frame can go through the pass (4:2:0 needs both even)."""
    return width >= 2 and height >= 2 and width % 2 == 0 and height % 2 == 0
