"""The seen-picture score's reference (headset.score.reference): the server's renderer at the true pose, each eye alone
at its full size, the asked content frame, no tag; real Mesa rendering of the demo asset."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from headset.score.reference import AssetIdentity, ContentMissing, EyeSpec, ReferenceRenderer
from predictor.pose import Pose
from server.asset.default import default_asset_path
from server.protocol.constants import DEFAULT_HEAD_POSITION_M
from server.render.renderer import Renderer
from server.render.view import View

W, H = 192, 128  # one eye
POSITION = np.array(DEFAULT_HEAD_POSITION_M)
TURNED = np.array([0.0, np.sin(np.radians(4) / 2), 0.0, np.cos(np.radians(4) / 2)])  # 4 deg yaw, (x, y, z, w)


@pytest.fixture(scope="module")
def demo() -> Path:
    return default_asset_path()


@pytest.fixture(scope="module")
def reference(demo: Path) -> Iterator[ReferenceRenderer]:
    with ReferenceRenderer(demo) as renderer:
        yield renderer


def test_each_eye_equals_its_half_of_a_direct_stereo_render(demo: Path, reference: ReferenceRenderer) -> None:
    """The server's stereo frame of two W x H eyes, drawn directly, is the two references side by side."""
    stereo = View.stereo(2 * W, H, vfov_deg=60.0, ipd_m=0.064)
    frame = 7
    with Renderer(demo, tag=False) as direct:
        want = direct.render(Pose(0.0, POSITION, TURNED), stereo, t_s=(frame + 0.5) / direct.asset.fps)
    for i, eye in enumerate(stereo.eyes):
        spec = EyeSpec(W, H, eye.projection, tuple(eye.eye_offset_m))
        got = reference.render_eye(frame, POSITION, TURNED, spec)
        assert got.shape == (H, W, 3) and got.dtype == np.uint8
        np.testing.assert_array_equal(got, want[:, i * W : (i + 1) * W])
    assert (want > 0).any(), "the demo figure is in view"


def test_the_content_frame_asked_for_is_drawn(reference: ReferenceRenderer) -> None:
    eye = View.mono(W, H).eyes[0]
    spec = EyeSpec(W, H, eye.projection, (0.0, 0.0, 0.0))
    a = reference.render_eye(3, POSITION, TURNED, spec)
    b = reference.render_eye(20, POSITION, TURNED, spec)
    again = reference.render_eye(3, POSITION, TURNED, spec)
    assert not np.array_equal(a, b), "the demo figure moves between frames 3 and 20"
    np.testing.assert_array_equal(a, again)


def test_a_frame_the_content_lacks_is_named(reference: ReferenceRenderer) -> None:
    spec = EyeSpec(W, H, View.mono(W, H).eyes[0].projection, (0.0, 0.0, 0.0))
    with pytest.raises(ContentMissing, match=f"content frame {reference.frame_count} is not in"):
        reference.render_eye(reference.frame_count, POSITION, TURNED, spec)
    with pytest.raises(ContentMissing, match="no content_frame"):
        reference.render_eye(None, POSITION, TURNED, spec)


def test_the_assets_identity_tells_other_content_apart(demo: Path, tmp_path: Path) -> None:
    ident = AssetIdentity.of(demo)
    assert ident.frame_count == reference_frames(demo) and len(ident.sha256) == 64
    assert ident.differs(ident.to_json()) is None
    other = dict(ident.to_json(), sha256="0" * 64)
    assert "sha256" in (ident.differs(other) or "")


def reference_frames(path: Path) -> int:
    from server.asset import load

    return int(load(path).frame_count)
