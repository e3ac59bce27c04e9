"""A session's foveated encoding (docs/foveation.md): what its hello asked for, if the server allows it, and the
layout at the view's current size (recomputed only when the quality controller changes the size)."""

from __future__ import annotations

from server.protocol.foveation import FoveationLayout, FoveationSettings
from server.render.view import View


class FoveatedStream:
    """``settings`` None: whole frames. ``layout(view)`` is None too when the packed frame could not carry the tag."""

    def __init__(self, settings: FoveationSettings | None) -> None:
        self.settings = settings
        self._key: tuple[int, int, int] | None = None
        self._layout: FoveationLayout | None = None

    def layout(self, view: View | None) -> FoveationLayout | None:
        """The layout for ``view`` (its size and eyes; None before the hello), or None for a whole frame."""
        if self.settings is None or view is None:
            return None
        key = (view.width, view.height, len(view.eyes))
        if key != self._key:
            self._key, self._layout = key, FoveationLayout.for_frame(*key, self.settings)
        return self._layout
