"""Render checks on ONE backend (VVCAST_TEST_BACKEND = egl | osmesa), run in their own process by
test_render_backends.py. Real Mesa, real pixels, the real demo assets."""

from __future__ import annotations

import os

import numpy as np
import pytest

import assets
from assets import atlas
from predictor.pose import Pose
from server.protocol import frametag
from server.render.renderer import Renderer, RendererUnavailable
from server.render.view import View

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
HEAD = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])
F_PX_480 = 240 / np.tan(np.radians(30))  # focal length in px at 480 rows, 60 deg vertical field of view


def near(img: np.ndarray, colour: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    return np.abs(img.astype(int) - np.array(colour)).max(axis=-1) <= tol


@pytest.fixture(scope="module")
def static() -> Renderer:
    r = Renderer(assets.static_asset_path("drc"), backend=BACKEND)
    yield r
    r.close()


@pytest.fixture(scope="module")
def video() -> Renderer:
    r = Renderer(assets.default_asset_path(), backend=BACKEND)
    yield r
    r.close()


def test_backend_and_context(static: Renderer) -> None:
    assert static.backend_name == BACKEND
    assert static.gl_renderer  # e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"; an NVIDIA name on a GPU box
    assert float(static.gl_version.split()[0][:3]) >= 3.3, static.gl_version
    other = "osmesa" if BACKEND == "egl" else "egl"
    with pytest.raises(RendererUnavailable, match="already imported PyOpenGL"):
        Renderer(assets.static_asset_path("drc"), backend=other)


def test_figure_is_centred_and_the_right_size(static: Renderer) -> None:
    img = static.render(HEAD, View.mono(640, 480))
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    body = near(img, atlas.SHIRT) | near(img, atlas.TROUSERS)
    ys, xs = np.nonzero(body)
    assert abs(xs.mean() - 320) < 12, xs.mean()
    fg = img.max(axis=-1) > 30
    rows = np.nonzero(fg.any(axis=1))[0]
    # soles 0.85 m below eye height, 2 m ahead (front of the feet a little nearer): row 240 + f * 0.85 / z
    assert abs(rows.max() - (240 + F_PX_480 * 0.85 / 1.95)) < 8, rows.max()
    # the raised hand (1.785 m above the soles) is the top of the frame-0 figure
    assert abs(rows.min() - (240 - F_PX_480 * (1.785 - 0.85) / 2.0)) < 8, rows.min()
    assert (img[0:20, :] == 0).all() and (img[:, :150] == 0).all()  # black background around it


def test_texture_colours_appear_where_painted(static: Renderer) -> None:
    img = static.render(HEAD, View.mono(640, 480))
    expected = ((atlas.SHIRT, 2000), (atlas.TROUSERS, 3000), (atlas.SKIN, 800), (atlas.STRIPE, 400))
    for colour, min_px in expected:
        assert near(img, colour).sum() > min_px, colour
    # the shirt is above the trousers, the head above the shirt
    shirt_y = np.nonzero(near(img, atlas.SHIRT))[0].mean()
    trousers_y = np.nonzero(near(img, atlas.TROUSERS))[0].mean()
    skin_face = np.nonzero(near(img[:, 280:360], atlas.SKIN))[0]
    assert skin_face.min() < shirt_y < trousers_y
    # the front of the head shows the face: eye whites and the mouth
    assert near(img, atlas.EYE_WHITE, 30).sum() > 4
    assert near(img, atlas.MOUTH, 30).sum() > 4


def test_tag_decodes_and_can_be_switched_off(static: Renderer) -> None:
    view = View.mono(640, 480)
    assert frametag.decode(static.render(HEAD, view, frame_number=123457)) == 123457
    hd = static.render(HEAD, View.stereo(1280, 720), frame_number=9)
    assert frametag.decode(hd) == 9
    static.tag = False
    try:
        plain = static.render(HEAD, view, frame_number=5)
    finally:
        static.tag = True
    assert frametag.decode(plain) in (None, 0) and (plain[:8, :256] == 0).all()


def test_stereo_halves_show_the_figure_with_parallax(static: Renderer) -> None:
    img = static.render(HEAD, View.stereo(1280, 720, ipd_m=0.064))
    left, right = img[:, :640], img[:, 640:]
    cx = [np.nonzero(near(h, atlas.SHIRT) | near(h, atlas.TROUSERS))[1].mean() for h in (left, right)]
    # the left eye (at -x) sees the figure further right: disparity f * ipd / z at z = 2 m
    f_px = 360 / np.tan(np.radians(30))
    assert abs((cx[0] - cx[1]) - f_px * 0.064 / 2.0) < 3, cx


def test_mono_matches_the_left_eye_of_a_zero_ipd_stereo_frame(static: Renderer) -> None:
    mono = static.render(HEAD, View.mono(320, 480))
    stereo = static.render(HEAD, View.stereo(640, 480, ipd_m=0.0))
    assert np.array_equal(mono, stereo[:, :320])
    # the right viewport is offset by 320 px: float rounding in the viewport transform may move a few edge pixels
    differ = (np.abs(mono.astype(int) - stereo[:, 320:].astype(int)).max(axis=-1) > 40).sum()
    print(f"right eye vs mono: {differ} pixels differ")
    assert differ < 0.001 * mono.shape[0] * mono.shape[1], differ


def test_glb_renders_like_drc(static: Renderer) -> None:
    with Renderer(assets.static_asset_path("glb"), backend=BACKEND) as glb:
        a = glb.render(HEAD, View.mono(640, 480))
    b = static.render(HEAD, View.mono(640, 480))
    differ = (np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > 40).mean()
    assert differ < 0.002, differ


def test_an_rgba_texture_draws_what_the_rgb_one_does(static: Renderer) -> None:
    """The decoder thread hands the renderer RGBA textures (server/render/decoded_frame.py): the same mesh drawn
    with its texture uploaded as RGBA is the same picture, pixel for pixel, as with the RGB upload."""
    import dataclasses

    from server.render.decoded_frame import rgba_texture

    asset = static.asset
    with Renderer(dataclasses.replace(asset, texture=rgba_texture(asset.texture)), backend=BACKEND) as rgba:
        a = rgba.render(HEAD, View.mono(640, 480))
    b = static.render(HEAD, View.mono(640, 480))
    assert near(b, atlas.SHIRT).mean() > 0.01  # the figure's textured shirt is in the picture
    assert np.array_equal(a, b)


def test_volumetric_plays_in_step_and_loops(video: Renderer) -> None:
    view = View.mono(640, 480)
    assert video.frame_count == 60

    def eye_whites(t_s: float) -> int:
        img = video.render(HEAD, view, t_s=t_s)
        return int(near(img[:130, 250:390], atlas.EYE_WHITE, 30).sum())

    # the eyes blink on texture frames 40, 41, 42 only: the atlas shown is the one for t_s
    assert eye_whites(39 / 30) > 4 and eye_whites(43 / 30) > 4
    assert eye_whites(40 / 30 + 0.01) == 0 and eye_whites(41 / 30 + 0.01) == 0
    assert eye_whites((60 + 41) / 30 + 0.01) == 0  # one loop later (2 s), the same frame
    # the arm waves: frames a quarter cycle apart differ, one loop apart are identical
    a = video.render(HEAD, view, t_s=0.0)
    b = video.render(HEAD, view, t_s=0.25)
    c = video.render(HEAD, view, t_s=2.0)
    assert (np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > 40).sum() > 300
    assert np.array_equal(a, c)
    # t_s None is frame 0
    assert np.array_equal(video.render(HEAD, view, t_s=None), a)


def test_sequential_playback_frames_all_render(video: Renderer) -> None:
    view = View.mono(640, 480)
    for i in range(65):
        img = video.render(HEAD, view, t_s=i / 30, frame_number=i + 1)
        assert frametag.decode(img) == i + 1
        assert near(img, atlas.SHIRT).sum() > 1500


def test_same_image_as_pyrender_flat(static: Renderer) -> None:
    """Oracle: pyrender's own OffscreenRenderer (RenderFlags.FLAT) on the same mesh, texture and camera."""
    import pyrender
    import trimesh
    from PIL import Image

    from server.render.backend import release_context
    from server.render.camera import camera_to_world_gl

    asset = static.asset
    view = View.mono(640, 480)
    # the mesh straight into the OpenGL world, independently of the renderer's model matrix: shift by the anchor,
    # mirror z, and reverse each triangle so it stays counter-clockwise from outside
    world = (asset.mesh.positions_m + assets.DEMO_ANCHOR_M) * np.array([1.0, 1.0, -1.0])
    material = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.fromarray(asset.texture), baseColorFactor=[255, 255, 255, 255]
    )
    visual = trimesh.visual.TextureVisuals(uv=asset.mesh.uv, material=material)
    tm = trimesh.Trimesh(world, asset.mesh.faces[:, ::-1], visual=visual, process=False)
    scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[1.0, 1.0, 1.0])
    scene.add(pyrender.Mesh.from_trimesh(tm))

    class FixedCamera(pyrender.Camera):
        def get_projection_matrix(self, width=None, height=None):
            return view.eyes[0].projection

    scene.add(FixedCamera(znear=0.05, zfar=100.0), pose=camera_to_world_gl(HEAD))
    oracle = pyrender.OffscreenRenderer(640, 480)
    try:
        expected, _ = oracle.render(scene, flags=pyrender.RenderFlags.FLAT)
    finally:
        # pyrender's delete() would eglTerminate the display every renderer in this process shares
        oracle._platform.make_current()
        oracle._renderer.delete()
        release_context(BACKEND, oracle._platform)
        oracle._renderer = oracle._platform = None
    got = static.render(HEAD, view)
    fg_a, fg_b = expected.max(axis=-1) > 30, got.max(axis=-1) > 30
    iou = (fg_a & fg_b).sum() / (fg_a | fg_b).sum()
    differ = (np.abs(expected.astype(int) - got.astype(int)).max(axis=-1) > 40).mean()
    print(f"pyrender oracle: IoU {iou:.4f}, pixels differing {differ:.4%}")
    # pyrender multisamples on EGL (4x MSAA), so its silhouette edges are blended: IoU 0.97 there, 1.0 on OSMesa
    assert iou > 0.95 and differ < 0.01, (iou, differ)


@pytest.mark.parametrize(("codec", "bit_rate"), [("libvpx", 300_000), ("libx264", 1_000_000)])
def test_rendered_tags_survive_video_coding(video: Renderer, codec: str, bit_rate: int) -> None:
    import fractions

    import av

    view = View.mono(640, 480)
    frames = [video.render(HEAD, view, t_s=i / 30, frame_number=1000 + 37 * i) for i in range(30)]
    enc = av.CodecContext.create(codec, "w")
    enc.width, enc.height, enc.pix_fmt = 640, 480, "yuv420p"
    enc.time_base, enc.framerate = fractions.Fraction(1, 30), fractions.Fraction(30, 1)
    enc.bit_rate = bit_rate
    enc.options = (
        {"preset": "ultrafast", "tune": "zerolatency"}
        if codec == "libx264"
        else {"deadline": "realtime", "cpu-used": "8", "lag-in-frames": "0"}
    )
    packets = []
    for i, arr in enumerate(frames):
        vf = av.VideoFrame.from_ndarray(arr, format="rgb24")
        vf.pts = i
        packets += enc.encode(vf)
    packets += enc.encode(None)
    dec = av.CodecContext.create("h264" if codec == "libx264" else "vp8", "r")
    decoded = [f.to_ndarray(format="rgb24") for p in [*packets, None] for f in dec.decode(p)]
    assert [frametag.decode(f) for f in decoded] == [1000 + 37 * i for i in range(30)]


def test_renderers_on_separate_threads_render_concurrently(static: Renderer) -> None:
    """The server runs one Renderer per session, each on its own thread."""
    import threading

    expected = static.render(HEAD, View.mono(640, 480), frame_number=3)
    results: dict[int, list[bool]] = {}
    errors: list[BaseException] = []

    def session(k: int) -> None:
        try:
            with Renderer(assets.static_asset_path("drc"), backend=BACKEND) as r:
                results[k] = [
                    np.array_equal(r.render(HEAD, View.mono(640, 480), frame_number=3), expected) for _ in range(10)
                ]
        except BaseException as exc:  # reported below, with the thread's own error
            errors.append(exc)

    threads = [threading.Thread(target=session, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    assert results == {k: [True] * 10 for k in range(3)}
    assert np.array_equal(static.render(HEAD, View.mono(640, 480), frame_number=3), expected)


def test_a_loaded_asset_can_be_shared(video: Renderer) -> None:
    with Renderer(video.asset, backend=BACKEND) as other:
        assert other.asset is video.asset
        a = other.render(HEAD, View.mono(640, 480), t_s=0.5)
    assert np.array_equal(a, video.render(HEAD, View.mono(640, 480), t_s=0.5))
