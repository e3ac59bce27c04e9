"""Foveated encoding's frame layout (docs/foveation.md).

Each eye is rendered at its full resolution, then packed into a smaller image whose centre keeps every pixel and
whose periphery keeps one pixel in ``ratio`` along each axis (the technique ALVR ships; here a separable,
piecewise-linear map, so a packed pixel is an exact box of eye pixels). With two views the packed eyes sit side by
side, left eye first, as unfoveated ones do; the frame tag (docs/frametag.md) is stamped into the packed frame.

Along one axis of an eye ``E`` pixels long, ``C`` of them in the centre (``e = (E - C) / 2`` on each side), the
packed axis is ``P = C + 2 * e / ratio`` long. In pixel coordinates (0 at the eye's first pixel's outer edge)::

    x in [0, e)        -> X = x / ratio
    x in [e, e + C)    -> X = e / ratio + (x - e)
    x in [e + C, E]    -> X = e / ratio + C + (x - e - C) / ratio

Both ends are symmetric, so the map is the same whether rows count from the top or the bottom. The layout goes on
the wire per frame (``frame.foveation``: ``{"views": n, "eye": [w, h], "centre": [w, h], "packed": [w, h]}``,
pixels, per eye);
the client inverts the map in its shader (client_web/js/xr_renderer.js).

``pack`` and ``unpack`` here are the numpy reference: the server's GL pass (server/render/foveation_pass.py) and the
client's shader are tested against them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from server.protocol import frametag
from server.protocol.errors import ProtocolError

#: the default centre: half of each eye's width and height at full density (about +-35 deg of a Quest 3's eye)
DEFAULT_CENTRE = (0.5, 0.5)
#: the default edge ratio: the periphery at half density along each axis (a quarter of its pixels)
DEFAULT_EDGE_RATIO = 2
MIN_CENTRE, MAX_EDGE_RATIO = 0.2, 4


@dataclass(frozen=True)
class FoveationSettings:
    """What a session asked for (``hello.foveation``): the centre's share of each eye's width and height, kept at
    full density, and how many eye pixels along each axis one packed pixel of the periphery stands for."""

    centre: tuple[float, float] = DEFAULT_CENTRE
    edge_ratio: int = DEFAULT_EDGE_RATIO

    def __post_init__(self) -> None:
        for c in self.centre:
            if not MIN_CENTRE <= c <= 1.0:
                raise ValueError(f"foveation centre {c} is not in {MIN_CENTRE:g}..1")
        if not isinstance(self.edge_ratio, int) or not 2 <= self.edge_ratio <= MAX_EDGE_RATIO:
            raise ValueError(f"foveation edge_ratio {self.edge_ratio!r} is not an integer in 2..{MAX_EDGE_RATIO}")

    @classmethod
    def parse(cls, raw: Any) -> FoveationSettings | None:
        """``hello.foveation``: ``false``/null (off), ``true`` (the defaults) or ``{"centre": [fx, fy] or f,
        "edge_ratio": r}``; ProtocolError (bad_field, ref ``foveation``) on anything else."""
        if raw is None or raw is False:
            return None
        if raw is True:
            return cls()
        if not isinstance(raw, dict):
            raise ProtocolError("bad_field", "hello.foveation: expected true, false or an object", "foveation")
        unknown = sorted(set(raw) - {"centre", "edge_ratio"})
        if unknown:
            raise ProtocolError("bad_field", f"hello.foveation: unknown key {unknown[0]!r}", "foveation")
        centre = raw.get("centre", list(DEFAULT_CENTRE))
        if isinstance(centre, int | float) and not isinstance(centre, bool):
            centre = [centre, centre]
        ratio = raw.get("edge_ratio", DEFAULT_EDGE_RATIO)
        if (
            not isinstance(centre, list)
            or len(centre) != 2
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in centre)
        ):
            raise ProtocolError("bad_field", "hello.foveation.centre: expected a number or two numbers", "foveation")
        if isinstance(ratio, float) and ratio.is_integer():
            ratio = int(ratio)
        try:
            return cls((float(centre[0]), float(centre[1])), ratio)
        except ValueError as exc:
            raise ProtocolError("bad_field", f"hello.foveation: {exc}", "foveation") from None

    def to_json(self) -> dict[str, Any]:
        return {"centre": list(self.centre), "edge_ratio": self.edge_ratio}


@dataclass(frozen=True)
class AxisLayout:
    """One axis of one eye: ``eye_px`` long, ``centre_px`` of it at full density, packed into ``packed_px``."""

    eye_px: int
    centre_px: int
    packed_px: int

    def __post_init__(self) -> None:
        e2, p2 = self.eye_px - self.centre_px, self.packed_px - self.centre_px
        if not 0 < self.centre_px <= self.eye_px or e2 % 2 or p2 % 2 or p2 < 0:
            raise ValueError(f"foveation axis {self}: centre and edges must be whole pixels")
        if (p2 == 0) != (e2 == 0) or (p2 and (e2 % p2 or e2 // p2 > MAX_EDGE_RATIO)):
            raise ValueError(f"foveation axis {self}: the edge must shrink by a whole ratio of 1..{MAX_EDGE_RATIO}")

    @property
    def edge_px(self) -> int:
        return (self.eye_px - self.centre_px) // 2

    @property
    def packed_edge_px(self) -> int:
        return (self.packed_px - self.centre_px) // 2

    @property
    def ratio(self) -> int:
        return self.edge_px // self.packed_edge_px if self.packed_edge_px else 1

    def packed_from_eye(self, x: np.ndarray | float) -> np.ndarray:
        """Eye pixel coordinate(s) -> packed pixel coordinate(s) (continuous, 0 at the outer edge)."""
        x = np.asarray(x, dtype=float)
        e, c, r = self.edge_px, self.centre_px, self.ratio
        pe = self.packed_edge_px
        return np.where(x < e, x / r, np.where(x < e + c, pe + (x - e), pe + c + (x - e - c) / r))

    def eye_from_packed(self, X: np.ndarray | float) -> np.ndarray:
        """Packed pixel coordinate(s) -> eye pixel coordinate(s): the inverse of ``packed_from_eye``."""
        X = np.asarray(X, dtype=float)
        e, c, r = self.edge_px, self.centre_px, self.ratio
        pe = self.packed_edge_px
        return np.where(X < pe, X * r, np.where(X < pe + c, e + (X - pe), e + c + (X - pe - c) * r))


def _axis(eye_px: int, centre_fraction: float, ratio: int) -> AxisLayout:
    packed_edge = max(0, int(round(eye_px * (1.0 - centre_fraction) / (2 * ratio))))
    while eye_px - 2 * ratio * packed_edge < 2:
        packed_edge -= 1
    centre = eye_px - 2 * ratio * packed_edge
    return AxisLayout(eye_px, centre, centre + 2 * packed_edge)


@dataclass(frozen=True)
class FoveationLayout:
    """How one frame's eyes are packed: the same layout for each of ``views`` eyes side by side."""

    x: AxisLayout
    y: AxisLayout
    views: int = 1

    @classmethod
    def for_frame(cls, width: int, height: int, views: int, settings: FoveationSettings) -> FoveationLayout | None:
        """The layout for a ``width x height`` frame of ``views`` eyes side by side, or None when the packed frame
        would be too small to carry the frame tag (the frame is then sent unfoveated)."""
        eye_w = width // views
        layout = cls(
            _axis(eye_w, settings.centre[0], settings.edge_ratio),
            _axis(height, settings.centre[1], settings.edge_ratio),
            views,
        )
        if layout.packed_size == (width, height):
            return None
        w, h = layout.packed_size
        if w < frametag.N_BLOCKS * frametag.block_side_px(h):
            return None
        return layout

    @property
    def eye_size(self) -> tuple[int, int]:
        return self.x.eye_px, self.y.eye_px

    @property
    def packed_size(self) -> tuple[int, int]:
        """The whole packed frame (all eyes side by side), pixels."""
        return self.x.packed_px * self.views, self.y.packed_px

    @property
    def pixel_fraction(self) -> float:
        """Packed pixels / full-resolution pixels."""
        return (self.x.packed_px * self.y.packed_px) / (self.x.eye_px * self.y.eye_px)

    def to_json(self) -> dict[str, Any]:
        """``frame.foveation``: the number of eyes side by side and each one's sizes in pixels."""
        return {
            "views": self.views,
            "eye": [self.x.eye_px, self.y.eye_px],
            "centre": [self.x.centre_px, self.y.centre_px],
            "packed": [self.x.packed_px, self.y.packed_px],
        }

    @classmethod
    def parse(cls, obj: Any) -> FoveationLayout:
        """``frame.foveation`` back into a layout; ProtocolError (bad_field) when it is not a valid one."""
        try:
            if not isinstance(obj, dict):
                raise ValueError("expected an object")
            sizes = [obj[k] for k in ("eye", "centre", "packed")]
            if not all(
                isinstance(s, list) and len(s) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in s)
                for s in sizes
            ):
                raise ValueError("eye, centre and packed must be [w, h] integer pairs")
            (ew, eh), (cw, ch), (pw, ph) = sizes
            views = obj.get("views", 1)
            if views not in (1, 2) or isinstance(views, bool):
                raise ValueError(f"views {views!r} is not 1 or 2")
            return cls(AxisLayout(ew, cw, pw), AxisLayout(eh, ch, ph), views)
        except (KeyError, ValueError) as exc:
            raise ProtocolError("bad_field", f"frame.foveation: {exc}", "foveation") from None


def _pack_axis(image: np.ndarray, axis: AxisLayout, along: int) -> np.ndarray:
    """Box-filter the edges of ``image`` (float) along axis ``along`` by the layout's ratio; keep the centre."""
    e, c, r = axis.edge_px, axis.centre_px, axis.ratio
    lo, mid, hi = np.split(image, [e, e + c], axis=along)
    if not e:
        return mid

    def shrink(a: np.ndarray) -> np.ndarray:
        shape = list(a.shape)
        shape[along : along + 1] = [a.shape[along] // r, r]
        return a.reshape(shape).mean(axis=along + 1)

    return np.concatenate([shrink(lo), mid, shrink(hi)], axis=along)


def pack(frame: np.ndarray, layout: FoveationLayout) -> np.ndarray:
    """The reference packing: (H, W, C) uint8 frame of ``layout.views`` eyes -> the packed (h, w, C) uint8 frame."""
    ew, eh = layout.eye_size
    if frame.shape[0] != eh or frame.shape[1] != ew * layout.views:
        raise ValueError(f"foveation.pack: a {frame.shape[1]}x{frame.shape[0]} frame does not match {layout}")
    eyes = []
    for k in range(layout.views):
        eye = frame[:, k * ew : (k + 1) * ew].astype(np.float64)
        eye = _pack_axis(_pack_axis(eye, layout.x, 1), layout.y, 0)
        eyes.append(eye)
    return np.rint(np.concatenate(eyes, axis=1)).clip(0, 255).astype(np.uint8)


def _bilinear_axis_weights(coords: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Texel indices (i0, i1) and the weight of i1 for sampling at continuous ``coords`` (texel centres at +0.5),
    clamped to the edge as GL's CLAMP_TO_EDGE does."""
    t = np.clip(coords - 0.5, 0.0, n - 1)
    i0 = np.floor(t).astype(int)
    i1 = np.minimum(i0 + 1, n - 1)
    return i0, i1, t - i0


def unpack(packed: np.ndarray, layout: FoveationLayout) -> np.ndarray:
    """The reference unpacking (what the client's shader does): the packed frame sampled bilinearly at each eye
    pixel's centre mapped through ``packed_from_eye`` -> (H, W, C) uint8 at the eyes' full size."""
    pw, ph = layout.x.packed_px, layout.y.packed_px
    if packed.shape[0] != ph or packed.shape[1] != pw * layout.views:
        raise ValueError(f"foveation.unpack: a {packed.shape[1]}x{packed.shape[0]} frame does not match {layout}")
    ew, eh = layout.eye_size
    x0, x1, wx = _bilinear_axis_weights(layout.x.packed_from_eye(np.arange(ew) + 0.5), pw)
    y0, y1, wy = _bilinear_axis_weights(layout.y.packed_from_eye(np.arange(eh) + 0.5), ph)
    eyes = []
    for k in range(layout.views):
        src = packed[:, k * pw : (k + 1) * pw].astype(np.float64)
        rows = src[y0] * (1 - wy)[:, None, None] + src[y1] * wy[:, None, None]
        eye = rows[:, x0] * (1 - wx)[None, :, None] + rows[:, x1] * wx[None, :, None]
        eyes.append(eye)
    return np.rint(np.concatenate(eyes, axis=1)).clip(0, 255).astype(np.uint8)


def centre_box(layout: FoveationLayout) -> tuple[slice, slice]:
    """(rows, columns) of one eye's full-density centre, in eye pixels."""
    return (
        slice(layout.y.edge_px, layout.y.edge_px + layout.y.centre_px),
        slice(layout.x.edge_px, layout.x.edge_px + layout.x.centre_px),
    )
