"""The demo figure's painted texture atlas (512 x 512 RGB), one image per frame.

The atlas rows 0..7 carry the frame's own number as a frame tag (server/protocol/frametag.py, value = index + 1), on
no part of the mesh, so playback tests can check that mesh and texture stay in step. The eyes blink on a few
frames so the texture track really changes over time.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from assets.humanoid import ATLAS_PX, PARTS
from server.protocol import frametag

# Named colours (RGB), also used by the render tests to find the figure's parts in a frame.
SHIRT = (200, 30, 40)
STRIPE = (250, 210, 40)
TROUSERS = (30, 60, 200)
SKIN = (230, 180, 140)
HAIR = (70, 40, 20)
SHOES = (90, 90, 100)
BELT = (120, 70, 30)
EYE_WHITE = (250, 250, 250)
PUPIL = (20, 20, 60)
MOUTH = (170, 40, 60)

_PART_COLOURS = {
    "head": SKIN,
    "neck": SKIN,
    "torso": SHIRT,
    "pelvis": TROUSERS,
    "upper_arm_l": SHIRT,
    "upper_arm_r": SHIRT,
    "forearm_l": SKIN,
    "forearm_r": SKIN,
    "hand_l": SKIN,
    "hand_r": SKIN,
    "thigh_l": TROUSERS,
    "thigh_r": TROUSERS,
    "shin_l": TROUSERS,
    "shin_r": TROUSERS,
    "foot_l": SHOES,
    "foot_r": SHOES,
}


def _rect_xy(name: str, u: float, t: float) -> tuple[float, float]:
    """Atlas pixel (x, y from the top) of part-relative (u around, t along) coordinates."""
    x0, y0, x1, y1 = PARTS[name].atlas_px
    return x0 + u * (x1 - x0), y0 + t * (y1 - y0)


def base_atlas() -> Image.Image:
    img = Image.new("RGB", (ATLAS_PX, ATLAS_PX), (0, 0, 0))
    d = ImageDraw.Draw(img)
    for name, colour in _PART_COLOURS.items():
        d.rectangle(PARTS[name].atlas_px, fill=colour)
    # shirt: two yellow stripes around the chest, a yellow star-ish badge on the front (u = 0.25)
    for t0, t1 in ((0.30, 0.38), (0.48, 0.56)):
        x0, y0 = _rect_xy("torso", 0.0, t0)
        x1, y1 = _rect_xy("torso", 1.0, t1)
        d.rectangle((x0, y0, x1, y1), fill=STRIPE)
    for name in ("upper_arm_l", "upper_arm_r"):
        x0, y0 = _rect_xy(name, 0.0, 0.75)
        x1, y1 = _rect_xy(name, 1.0, 0.85)
        d.rectangle((x0, y0, x1, y1), fill=STRIPE)
    # belt
    x0, y0 = _rect_xy("pelvis", 0.0, 0.0)
    x1, y1 = _rect_xy("pelvis", 1.0, 0.25)
    d.rectangle((x0, y0, x1, y1), fill=BELT)
    # shoes' soles / socks band at the bottom of the shins
    for name in ("shin_l", "shin_r"):
        x0, y0 = _rect_xy(name, 0.0, 0.9)
        x1, y1 = _rect_xy(name, 1.0, 1.0)
        d.rectangle((x0, y0, x1, y1), fill=SHOES)
    # hair: the crown and the back of the head
    x0, y0 = _rect_xy("head", 0.0, 0.0)
    x1, y1 = _rect_xy("head", 1.0, 0.28)
    d.rectangle((x0, y0, x1, y1), fill=HAIR)
    x0, y0 = _rect_xy("head", 0.45, 0.0)
    x1, y1 = _rect_xy("head", 1.0, 0.75)
    d.rectangle((x0, y0, x1, y1), fill=HAIR)
    # mouth and nose on the front
    x0, y0 = _rect_xy("head", 0.21, 0.66)
    x1, y1 = _rect_xy("head", 0.29, 0.71)
    d.ellipse((x0, y0, x1, y1), fill=MOUTH)
    return img


def atlas_for_frame(index: int, frame_count: int, base: Image.Image | None = None) -> np.ndarray:
    """(512, 512, 3) uint8 atlas for frame ``index``: the base painting, eyes (blinking), the frame code."""
    img = (base_atlas() if base is None else base).copy()
    d = ImageDraw.Draw(img)
    blink = index % frame_count in (40, 41, 42)
    for du in (-0.045, 0.045):
        cx, cy = _rect_xy("head", 0.25 + du, 0.48)
        if blink:
            d.rectangle((cx - 7, cy - 1, cx + 7, cy + 1), fill=PUPIL)
        else:
            d.ellipse((cx - 8, cy - 6, cx + 8, cy + 6), fill=EYE_WHITE)
            d.ellipse((cx - 4, cy - 4, cx + 4, cy + 4), fill=PUPIL)
    arr = np.array(img, dtype=np.uint8)
    frametag.stamp(arr, index + 1)
    return arr
