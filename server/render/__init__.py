"""Off-screen rendering of vvcast assets at a head pose (EGL or OSMesa). See docs/conventions.md."""

from server.render.backend import RendererUnavailable
from server.render.view import EyeView, View

__all__ = ["EyeView", "RendererUnavailable", "View"]
