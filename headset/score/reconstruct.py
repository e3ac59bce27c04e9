"""The picture a headset shows for one eye, rebuilt from the decoded video frame as the web client draws it.

The web client's XR path (client_web/js/xr_renderer.js, reprojection.js) draws each eye's part of the video as a
textured quad into the eye's viewport: the quad's corners go through ``M = P_display R(conj(q_display) q_rendered)
P^-1`` (rotation reprojection; the identity without it), each covered pixel samples the video texture at its
perspective-correct quad coordinate, unpacked through the foveation layout (``packedFromEye``), clamped within the
eye's half, with GL_LINEAR (texel centres at half pixels, clamp to edge, no mipmaps); the frame tag's strip (plus one
block of margin) is drawn black; an alpha-blend display keys black to transparent (premultiplied alpha); the layer
holds 8 bits a channel. This module does the same per output pixel, inverse-mapped and vectorised in numpy (the taps
are numpy gathers: scipy.ndimage.map_coordinates matches GL_LINEAR at coordinate - 0.5 with mode "nearest", but ran
several times slower, one channel at a time).

With a content viewport (headset/score/viewport.py) the quad is the eye's box, at its place in the eye,
sampling the box's rect of the video (clamped within it; no tag strip to mask: the server never places a box over
it); an eye the viewport leaves out shows nothing. Method ``depth`` draws a grid mesh displaced by the frame's depth
grid and moved by the whole pose change, rotation and translation (headset/score/depth_mesh.py), instead of the quad.

Conventions: quaternions are ``(x, y, z, w)``, scalar last; ``EyeView.convention`` names their frame (``unity``,
the fake headset's and the server's, or ``webxr``, the web client's); the rendered and the display orientation must
be in the same one. The rotation is applied in the eye's OpenGL axes (WebXR: -z forward), as the client does: Unity
quaternions are mirrored to WebXR first (docs/conventions.md). Pictures are row 0 at the top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from headset.score.depth_mesh import EyePose, mesh_vertices, rasterise
from headset.score.video_texture import VideoTexture
from headset.score.viewport import Placement, ViewportError
from server.protocol.convention import WEBXR
from server.protocol.convention import convention as convention_named
from server.protocol.foveation import FoveationLayout
from server.protocol.viewport import box_fits_eye

METHODS = ("none", "rotation", "depth")
BLEND_MODES = ("opaque", "alpha-blend", "additive")
#: the alpha-blend key's smoothstep edges on max(r, g, b), 0..1 (xr_renderer.js ``u_key_black``)
KEY_LOW, KEY_HIGH = 0.03, 0.10

QuatXYZW = tuple[float, float, float, float]


@dataclass(frozen=True)
class EyeView:
    """One eye as the headset asked for it and as the frame was drawn.

    ``width_px`` x ``height_px``: the eye's full requested size (hello's view; the client's XR viewport).
    ``projection``: the eye's 4x4 OpenGL projection, math notation (``clip = P @ [x, y, z, 1]``), float64.
    ``rendered_xyzw``: the eye's orientation the frame was rendered for (the frame message's); ``display_xyzw``: the
    eye's orientation at the display time (the true pose). Both scalar last, in ``convention``.
    ``display_projection``: the projection at the display time (None: the same as ``projection``).
    ``blend_mode``: the display's environment blend mode; None: ``opaque`` when a background colour is given,
    ``alpha-blend`` (passthrough AR) when not.
    ``rendered_position_m``, ``display_position_m``: the head's position (m, ``convention``) at the two poses and
    ``eye_offset_m`` the eye's offset in the head frame (hello's): used by method ``depth`` only.
    """

    width_px: int
    height_px: int
    projection: np.ndarray
    rendered_xyzw: QuatXYZW
    display_xyzw: QuatXYZW
    convention: str = "unity"
    display_projection: np.ndarray | None = None
    blend_mode: str | None = None
    rendered_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    display_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    eye_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ShownEye:
    """What the display shows for one eye, ``(height_px, width_px)``, row 0 at the top.

    ``rgb``: float32 0..1, in steps of 1/255 as the XR layer (RGBA8) holds it. Opaque: the video where the quad
    covers, the background colour elsewhere. Alpha-blend: premultiplied by ``alpha`` (the picture over a black
    passthrough, what the XR layer holds). Additive: as drawn (the light added to the world; black adds nothing).
    ``alpha``: float32 0..1 (steps of 1/255), the content's coverage. Opaque: 1 where the quad covers, 0 where the
    background shows. Alpha-blend: the client's key (0 where passthrough shows). Additive: the same key, which the
    display applies by itself (black is see-through).
    ``valid``: False on the pixels that sampled the frame tag's strip (drawn black), which no metric counts.
    """

    rgb: np.ndarray
    alpha: np.ndarray
    valid: np.ndarray
    #: where the quad (or the box, or depth's mesh) covers the eye, whatever the display's blend; None: everywhere
    covered: np.ndarray | None = None


def _fail(what: str) -> ValueError:
    return ValueError(f"reconstruct_eye: {what}")


def _rotation(q: QuatXYZW, conv: str, what: str) -> Rotation:
    """A quaternion of ``conv`` as a rotation in the eye's OpenGL/WebXR axes."""
    try:
        q_xyzw = tuple(float(v) for v in q)
        if len(q_xyzw) != 4 or not np.all(np.isfinite(q_xyzw)) or np.hypot.reduce(q_xyzw) == 0:
            raise ValueError
    except (TypeError, ValueError):
        raise _fail(f"view.{what} {q!r} is not a non-zero quaternion (x, y, z, w)") from None
    q_webxr = WEBXR.orientation_from_unity(convention_named(conv).orientation_to_unity(q_xyzw))
    return Rotation.from_quat(q_webxr)


def _projection(p: object, what: str) -> np.ndarray:
    m = np.asarray(p, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) < 1e-12:
        raise _fail(f"view.{what} must be an invertible, finite 4x4 matrix, got shape {m.shape}")
    return m


def reprojection_matrix(view: EyeView, method: str) -> np.ndarray:
    """The 4x4 taking the rendered image's NDC ``(x, y, 1, 1)`` to the display eye's clip space (reprojection.js's
    ``reprojectionMatrix``; the identity for method ``none``)."""
    if method not in METHODS:
        raise _fail(f"method {method!r} is not one of {', '.join(METHODS)}")
    if method == "none":
        return np.eye(4)
    if method == "depth":
        raise _fail("method 'depth' draws a mesh, not a quad: it has no single reprojection matrix")
    if view.convention not in ("unity", "webxr"):
        raise _fail(f"view.convention {view.convention!r} is not 'unity' or 'webxr'")
    p_rendered = _projection(view.projection, "projection")
    p_display = p_rendered if view.display_projection is None else _projection(view.display_projection, "display")
    delta = _rotation(view.display_xyzw, view.convention, "display_xyzw").inv() * _rotation(
        view.rendered_xyzw, view.convention, "rendered_xyzw"
    )
    r4 = np.eye(4)
    r4[:3, :3] = delta.as_matrix()
    return p_display @ r4 @ np.linalg.inv(p_rendered)


def _homography(m: np.ndarray) -> np.ndarray:
    """The vertex shader's ``c = M (ax, ay, 1, 1)``: its x, y and w rows as a 3x3 homography of (ax, ay, 1)."""
    return np.array([[m[r, 0], m[r, 1], m[r, 2] + m[r, 3]] for r in (0, 1, 3)])


def _ndc(n_px: int) -> np.ndarray:
    """Pixel centres across a viewport ``n_px`` long in NDC (-1..1)."""
    return (np.arange(n_px) + 0.5) * (2.0 / n_px) - 1.0


def _quad_coordinates(hi: np.ndarray, x_ndc: np.ndarray, y_ndc: np.ndarray) -> tuple[np.ndarray, ...]:
    """For the pixel centres (x_ndc (W,), y_ndc (rows,)): the quad coordinate ``v_eye`` (u, v in 0..1, v up) that the
    rasteriser's perspective-correct interpolation gives each (the homography's inverse ``hi`` applied), and whether
    the quad covers it (inside the quad, in front: w > 0); (rows, W) float32, as the client's shader computes."""
    xs, ys = x_ndc.astype(np.float32)[None, :], y_ndc.astype(np.float32)[:, None]
    s = hi[2, 0] * xs + hi[2, 1] * ys + hi[2, 2]
    covered = s > 0
    half_inv_s = np.divide(np.float32(0.5), s, out=np.zeros_like(s), where=covered)
    u = (hi[0, 0] * xs + hi[0, 1] * ys + hi[0, 2]) * half_inv_s  # ax / 2
    v = (hi[1, 0] * xs + hi[1, 1] * ys + hi[1, 2]) * half_inv_s
    covered &= (np.abs(u) <= 0.5) & (np.abs(v) <= 0.5)
    u += np.float32(0.5)
    v += np.float32(0.5)
    return u, v, covered


def _composite(c: np.ndarray, covered: np.ndarray | None, mode: str, background: np.ndarray | None) -> np.ndarray:
    """Sampled RGBX (0..255, tag already black) -> RGBA 0..1 for the display ``mode`` (ShownEye's meaning), in
    place, rounded to 8 bits as the XR layer (RGBA8) stores the shader's output; ``covered`` None: the quad covers
    every pixel; ``background``: the opaque display's RGBA (alpha 1), 0..1."""
    uncovered = None if covered is None or covered.all() else ~covered[..., None]
    if mode == "opaque":
        np.rint(c, out=c)
        c *= np.float32(1 / 255)
        c[..., 3] = 1.0
        if uncovered is not None:
            np.copyto(c, background, where=uncovered)
            c[..., 3] = covered
        return c
    key = np.maximum(np.maximum(c[..., 0], c[..., 1]), c[..., 2])
    key *= np.float32(1 / (255 * (KEY_HIGH - KEY_LOW)))
    key -= np.float32(KEY_LOW / (KEY_HIGH - KEY_LOW))
    np.clip(key, 0.0, 1.0, out=key)
    alpha = key * key * (3.0 - 2.0 * key)  # GLSL smoothstep
    if mode == "alpha-blend":
        c *= alpha[..., None]  # premultiplied
    c[..., 3] = alpha * 255
    if uncovered is not None:
        np.copyto(c, 0.0, where=uncovered)
    np.rint(c, out=c)
    c *= np.float32(1 / 255)
    return c


#: output rows drawn at a time on the general (reprojected) path: keeps the temporaries in the CPU's cache
_BAND_ROWS = 64


def _check_inputs(picture: np.ndarray, eye: int, eyes: int, layout: FoveationLayout | None, view: EyeView) -> None:
    if not isinstance(picture, np.ndarray) or picture.ndim != 3 or picture.shape[2] != 3 or picture.dtype != np.uint8:
        got = f"{picture.shape} {picture.dtype}" if isinstance(picture, np.ndarray) else type(picture).__name__
        raise _fail(f"picture must be an (H, W, 3) uint8 RGB array, got {got}")
    if eyes not in (1, 2) or eye not in range(eyes):
        raise _fail(f"eye {eye!r} of {eyes!r} eyes: eyes must be 1 or 2 and eye in 0..eyes-1")
    if not (isinstance(view.width_px, int) and isinstance(view.height_px, int) and view.width_px > 0 < view.height_px):
        raise _fail(f"view size {view.width_px!r}x{view.height_px!r} must be positive whole pixels")
    if view.blend_mode is not None and view.blend_mode not in BLEND_MODES:
        raise _fail(f"view.blend_mode {view.blend_mode!r} is not one of {', '.join(BLEND_MODES)}")
    if layout is not None:
        pw, ph = layout.packed_size
        if layout.views != eyes or (picture.shape[1], picture.shape[0]) != (pw, ph):
            raise _fail(
                f"the foveation layout ({layout.views} eyes packed into {pw}x{ph}) does not match the "
                f"{picture.shape[1]}x{picture.shape[0]} picture of {eyes} eyes"
            )


def _blend_mode(view: EyeView, background_rgba: tuple[float, float, float, float] | None) -> str:
    mode = view.blend_mode or ("opaque" if background_rgba is not None else "alpha-blend")
    if (mode == "opaque") != (background_rgba is not None):
        raise _fail(f"a {mode} display takes {'a' if mode == 'opaque' else 'no'} background colour")
    if background_rgba is not None and (
        len(background_rgba) != 4 or not all(0.0 <= float(c) <= 1.0 for c in background_rgba)
    ):
        raise _fail(f"background_rgba {background_rgba!r} must be four numbers in 0..1")
    return mode


def _box_matrix(box: tuple[int, int, int, int], width_px: int, height_px: int) -> np.ndarray:
    """The quad's corners (-1..1) -> the box's NDC in the eye (xr_renderer.js ``u_box``): the identity for the whole
    eye."""
    x, y, w, h = box
    a = np.eye(4)
    a[0, 0], a[0, 3] = w / width_px, (2 * x + w) / width_px - 1.0
    a[1, 1], a[1, 3] = h / height_px, 1.0 - (2 * y + h) / height_px
    return a


def _mesh_coordinates(
    view: EyeView, box: tuple[int, int, int, int], depth_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Method ``depth``: the displaced grid mesh drawn into the eye (depth_mesh.py): per pixel u, v, coverage."""
    if view.convention not in ("unity", "webxr"):
        raise _fail(f"view.convention {view.convention!r} is not 'unity' or 'webxr'")
    p_rendered = _projection(view.projection, "projection")
    p_display = p_rendered if view.display_projection is None else _projection(view.display_projection, "display")
    conv = convention_named(view.convention)

    def webxr(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return WEBXR.vector_from_unity(conv.vector_to_unity(tuple(float(c) for c in v)))

    def pose(position: tuple[float, float, float], q: QuatXYZW, what: str) -> EyePose:
        return EyePose(webxr(position), tuple(_rotation(q, view.convention, what).as_quat()), webxr(view.eye_offset_m))

    rendered = pose(view.rendered_position_m, view.rendered_xyzw, "rendered_xyzw")
    display = pose(view.display_position_m, view.display_xyzw, "display_xyzw")
    size = (view.width_px, view.height_px)
    clip, quad, tris = mesh_vertices(box, size, depth_m, p_rendered, rendered, p_display, display)
    return tuple(np.ascontiguousarray(a) for a in rasterise(clip, quad, tris, view.width_px, view.height_px))


def _nothing(view: EyeView, mode: str, bg: np.ndarray | None) -> ShownEye:
    """An eye the viewport leaves out: the background (opaque) or passthrough, all of it valid."""
    shape = (view.height_px, view.width_px)
    rgb = np.zeros((*shape, 3), np.float32)
    if mode == "opaque":
        rgb[:] = bg[:3]
    return ShownEye(rgb, np.zeros(shape, np.float32), np.ones(shape, bool), np.zeros(shape, bool))


def reconstruct_eye(
    picture: np.ndarray,
    eye: int,
    eyes: int,
    layout: FoveationLayout | None,
    view: EyeView,
    method: str,
    background_rgba: tuple[float, float, float, float] | None,
    viewport: dict[int, Placement] | None = None,
    depth_m: np.ndarray | None = None,
) -> ShownEye:
    """What the display shows for ``eye`` (0 left, 1 right; mono 0) of the decoded ``picture`` ((H, W, 3) uint8 RGB,
    row 0 at the top, ``eyes`` side by side), unpacked through ``layout`` (None: a whole frame), scaled to the view's
    size, reprojected by ``method`` (``none`` | ``rotation`` | ``depth``) and composited for the display:
    ``background_rgba`` (0..1; its alpha is not used: an opaque display) where the quad leaves the eye uncovered,
    None on AR. ``viewport``: the frame's placements (viewport.parse_viewport; None: whole eyes; an eye absent from
    it shows nothing); ``depth_m``: this eye's depth grid (viewport.parse_depth), needed by ``depth``.
    ValueError (one line) on bad input."""
    _check_inputs(picture, eye, eyes, layout, view)
    if method not in METHODS:
        raise _fail(f"method {method!r} is not one of {', '.join(METHODS)}")
    mode = _blend_mode(view, background_rgba)
    bg = None if background_rgba is None else np.r_[np.rint(np.asarray(background_rgba[:3]) * 255) / 255, 1.0]
    placement = None
    if viewport is not None:
        if eye not in viewport:
            return _nothing(view, mode, bg)
        placement = viewport[eye]
        x, y, w, h = placement.box
        vx, vy, vw, vh = placement.video
        if not box_fits_eye((x, y, w, h), view.width_px, view.height_px) or (
            vx + vw > picture.shape[1] or vy + vh > picture.shape[0]
        ):
            raise ViewportError(f"reconstruct_eye: the placement {placement} does not fit the eye or the picture")
    box = (0, 0, view.width_px, view.height_px) if placement is None else placement.box
    texture = VideoTexture(picture, eye, eyes, layout, placement)
    x_ndc, y_ndc = _ndc(view.width_px), -_ndc(view.height_px)  # row 0 at the top
    mesh = None
    if method == "depth":
        if depth_m is None or np.ndim(depth_m) != 2:
            raise _fail("method 'depth' needs this eye's depth grid (rows, cols), the frame has none")
        mesh = _mesh_coordinates(view, box, np.asarray(depth_m, np.float64))
        separable = False
    else:
        h3 = _homography(reprojection_matrix(view, method) @ _box_matrix(box, view.width_px, view.height_px))
        # the quad fills the viewport: coordinates in float64, so a picture at the eye's size comes back exactly
        separable = np.allclose(h3, np.eye(3), rtol=0.0, atol=1e-12)
        hi = np.linalg.inv(h3).astype(np.float32)
    shape = (view.height_px, view.width_px)
    rgb, alpha, valid = np.empty((*shape, 3), np.float32), np.empty(shape, np.float32), np.empty(shape, bool)
    coverage = None if separable else np.empty(shape, bool)
    for y0 in range(0, view.height_px, _BAND_ROWS):
        band = slice(y0, min(y0 + _BAND_ROWS, view.height_px))
        if separable:
            (col, tag_x), (row, tag_y) = texture.columns(x_ndc * 0.5 + 0.5), texture.rows(y_ndc[band] * 0.5 + 0.5)
            col, row = np.broadcast_arrays(col[None, :], row[:, None])
            tag, covered = tag_x[None, :] & tag_y[:, None], None
        else:
            if mesh is None:
                u, v, covered = _quad_coordinates(hi, x_ndc, y_ndc[band])
            else:
                u, v, covered = (m[band] for m in mesh)
            (col, tag_x), (row, tag_y) = texture.columns(u), texture.rows(v)
            tag = tag_x & tag_y & covered
        c = texture.sample(col, row)
        if tag.any():
            c[tag] = 0.0
        c = _composite(c, covered, mode, bg)
        rgb[band], alpha[band] = c[..., :3], c[..., 3]
        valid[band] = ~tag
        if coverage is not None:
            coverage[band] = covered
    return ShownEye(rgb, alpha, valid, coverage)
