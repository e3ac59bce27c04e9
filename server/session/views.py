"""The view a session renders: the eyes its ``hello`` describes (projection or field of view, eye offset in the
client's convention, side by side), or one mono view with the server's field of view."""

from __future__ import annotations

import numpy as np

from server.protocol import Convention, Hello
from server.render.view import EyeView, View, perspective


def view_for_hello(msg: Hello, width: int, height: int, vfov_deg: float, convention: Convention) -> View:
    """The view of ``width`` x ``height`` pixels (the whole frame); ValueError for a bad eye."""
    if not msg.views:
        return View.mono(width, height, vfov_deg)
    eye_width = width / len(msg.views)
    eyes = []
    for spec in msg.views:
        if spec.projection is not None:
            projection = np.array(spec.projection, dtype=float)
        else:
            assert spec.vfov_deg is not None
            projection = perspective(spec.vfov_deg, eye_width / height)
        offset = convention.vector_to_unity(spec.eye_offset_m)
        eyes.append(EyeView(projection=projection, eye_offset_m=np.array(offset, dtype=float)))
    return View(width, height, tuple(eyes))
