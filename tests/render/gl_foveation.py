"""The foveation pass on ONE backend (VVCAST_TEST_BACKEND), run in its own process by test_foveation_pass.py: the
GPU packing equals the numpy reference (server/protocol/foveation.py) and the tag lands in the packed frame."""

from __future__ import annotations

import os

import numpy as np
import pytest

import assets
from predictor.pose import Pose
from server.protocol import foveation, frametag
from server.protocol.foveation import FoveationLayout, FoveationSettings
from server.render.renderer import Renderer
from server.render.view import View

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
HEAD = Pose(0.0, [0.0, 1.6, 0.5], [0, 0, 0, 1])


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    r = Renderer(assets.default_asset_path(), backend=BACKEND, tag=True)
    yield r
    r.close()


@pytest.mark.parametrize(
    ("view", "settings"),
    [
        (View.mono(640, 480), FoveationSettings()),
        (View.stereo(1024, 512), FoveationSettings((0.4, 0.6), 2)),
        (View.stereo(1440, 720), FoveationSettings((0.3, 0.3), 4)),
    ],
)
def test_gpu_packing_equals_the_reference(renderer: Renderer, view: View, settings: FoveationSettings) -> None:
    """Ratio 2: the reference's box average up to rounding; ratio 4 (a bilinear sample of each box): close to it."""
    layout = FoveationLayout.for_frame(view.width, view.height, len(view.eyes), settings)
    assert layout is not None
    full = renderer.render(HEAD, view, t_s=0.0)  # no frame number: no tag, so both see the same picture
    packed = renderer.render(HEAD, view, t_s=0.0, foveation=layout)
    assert packed.shape == (layout.packed_size[1], layout.packed_size[0], 3)
    reference = foveation.pack(full, layout)
    diff = np.abs(packed.astype(int) - reference.astype(int))
    if settings.edge_ratio == 2:
        assert diff.max() <= 1, f"GPU packing differs from the reference by up to {diff.max()}"
    else:
        psnr = 10 * np.log10(255.0**2 / max(1e-9, float((diff.astype(float) ** 2).mean())))
        assert psnr >= 30.0, psnr
    assert (full > 0).any(axis=-1).mean() > 0.01, "the figure is in the picture"
    # the centre is every pixel of the eye's centre, untouched
    rows, cols = foveation.centre_box(layout)
    pw, pe_x, pe_y = layout.x.packed_px, layout.x.packed_edge_px, layout.y.packed_edge_px
    ew = layout.x.eye_px
    for k in range(layout.views):
        centre = packed[pe_y : pe_y + layout.y.centre_px, k * pw + pe_x : k * pw + pe_x + layout.x.centre_px]
        assert np.array_equal(centre, full[rows, k * ew + cols.start : k * ew + cols.stop])


def test_the_tag_is_stamped_into_the_packed_frame(renderer: Renderer) -> None:
    view = View.stereo(1280, 640)
    layout = FoveationLayout.for_frame(view.width, view.height, 2, FoveationSettings())
    packed = renderer.render(HEAD, view, t_s=0.0, frame_number=4242, foveation=layout)
    assert frametag.decode(packed) == 4242


def test_a_layout_that_does_not_match_the_view_is_refused(renderer: Renderer) -> None:
    layout = FoveationLayout.for_frame(640, 480, 1, FoveationSettings())
    with pytest.raises(ValueError, match="does not match"):
        renderer.render(HEAD, View.mono(800, 480), foveation=layout)


def test_switching_foveation_on_and_off_between_frames(renderer: Renderer) -> None:
    view = View.mono(640, 480)
    layout = FoveationLayout.for_frame(640, 480, 1, FoveationSettings())
    a = renderer.render(HEAD, view, t_s=0.0)
    renderer.render(HEAD, view, t_s=0.0, foveation=layout)
    b = renderer.render(HEAD, view, t_s=0.0)
    assert np.array_equal(a, b)
