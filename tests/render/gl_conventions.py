"""Coordinate checks with real renders on ONE backend (VVCAST_TEST_BACKEND), run by tests/test_conventions.py.

A small green cube (the marker) is placed at a known Unity-frame position; for each head pose the pixel where
it must appear is worked out by hand from docs/conventions.md (60 deg vertical field of view, 640 x 480, so
the focal length is f = 240 / tan(30 deg) = 415.7 px, principal point (320, 240), rows counted from the top).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from predictor.pose import Pose
from server.asset.draco import encode_mesh
from server.asset.types import MeshFrame
from server.render.camera import webxr_to_unity
from server.render.renderer import Renderer
from server.render.view import View

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
F = 240 / np.tan(np.radians(30))
VIEW = View.mono(640, 480)
GREEN = np.array([0, 255, 0])


@pytest.fixture(scope="module")
def marker_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("marker")
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    mesh = MeshFrame(np.asarray(box.vertices, np.float32), np.full((len(box.vertices), 2), 0.5, np.float32), box.faces)
    (d / "marker.drc").write_bytes(encode_mesh(mesh))
    Image.fromarray(np.full((4, 4, 3), GREEN, np.uint8)).save(d / "marker.png")
    return d / "marker.drc"


def centroid(img: np.ndarray) -> tuple[float, float]:
    """(x, y) pixel centroid of the marker, x from the left, y from the top."""
    mask = (img[..., 1] > 200) & (img[..., 0] < 60) & (img[..., 2] < 60)
    assert mask.sum() > 4, "marker not in view"
    ys, xs = np.nonzero(mask)
    return float(xs.mean()), float(ys.mean())


def shot(marker_file: Path, at_m: tuple[float, float, float], pose: Pose, view: View = VIEW) -> np.ndarray:
    with Renderer(marker_file, backend=BACKEND, anchor_m=np.array(at_m), tag=False) as r:
        return r.render(pose, view)


def unity(position_m, euler_deg=(0.0, 0.0, 0.0)) -> Pose:
    """Unity pose; euler 'xyz' degrees on the raw numbers (Unity semantics: +y yaw turns right)."""
    return Pose(0.0, position_m, Rotation.from_euler("xyz", euler_deg, degrees=True).as_quat())


CASES = {
    # name: (marker position, head pose, expected (x, y) pixel)
    "straight ahead": ((0, 0, 2), unity((0, 0, 0)), (320, 240)),
    "marker right (+x)": ((0.5, 0, 2), unity((0, 0, 0)), (320 + F * 0.25, 240)),
    "marker up (+y)": ((0, 0.5, 2), unity((0, 0, 0)), (320, 240 - F * 0.25)),
    "turn left 30 deg (yaw -30)": (
        (0, 0, 2),
        unity((0, 0, 0), (0, -30, 0)),
        (320 + F * np.tan(np.radians(30)), 240),
    ),
    "turn right 20 deg (yaw +20)": (
        (0, 0, 2),
        unity((0, 0, 0), (0, 20, 0)),
        (320 - F * np.tan(np.radians(20)), 240),
    ),
    "look up 20 deg (pitch -20)": (
        (0, 0, 2),
        unity((0, 0, 0), (-20, 0, 0)),
        (320, 240 + F * np.tan(np.radians(20))),
    ),
    "step forward 1 m": ((0.5, 0, 2), unity((0, 0, 1)), (320 + F * 0.5, 240)),
    "step right 0.5 m": ((0, 0, 2), unity((0.5, 0, 0)), (320 - F * 0.25, 240)),
    "rise 0.5 m": ((0, 0, 2), unity((0, 0.5, 0)), (320, 240 + F * 0.25)),
    "roll left 30 deg (roll +30)": (
        (0.5, 0, 2),
        unity((0, 0, 0), (0, 0, 30)),
        (320 + F * 0.25 * np.cos(np.radians(30)), 240 + F * 0.25 * np.sin(np.radians(30))),
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_marker_appears_where_it_must(marker_file: Path, name: str) -> None:
    at, pose, (ex, ey) = CASES[name]
    x, y = centroid(shot(marker_file, at, pose))
    assert abs(x - ex) < 1.5 and abs(y - ey) < 1.5, (name, (x, y), (ex, ey))


def test_webxr_pose_gives_the_same_image_as_the_unity_pose(marker_file: Path) -> None:
    # WebXR (right-handed, -z forward): step forward = -z, turn left = +30 deg about +y, look up = +15 about x
    q_webxr = Rotation.from_euler("YX", [30, 15], degrees=True).as_quat()  # x, y, z, w
    from_webxr = webxr_to_unity(np.array([0.2, 0.1, -0.5]), q_webxr)
    # the same head written in Unity directly: +z forward, turn left = -30 about +y, look up = -15 about +x
    by_hand = Pose(0.0, [0.2, 0.1, 0.5], Rotation.from_euler("YX", [-30, -15], degrees=True).as_quat())
    a = shot(marker_file, (-0.6, 0.3, 2.0), from_webxr)
    b = shot(marker_file, (-0.6, 0.3, 2.0), by_hand)
    assert np.array_equal(a, b) and centroid(a)  # identical, and the marker is in view


def test_left_eye_is_at_minus_x(marker_file: Path) -> None:
    img = shot(marker_file, (0, 0, 2), unity((0, 0, 0)), View.stereo(1280, 480, ipd_m=0.2))
    lx, _ = centroid(img[:, :640])
    rx, _ = centroid(img[:, 640:])
    # each half is 640 x 480 at 60 deg vertical (f = 415.7 px); the eye at -0.1 m sees the marker 0.1 m right
    assert abs(lx - (320 + F * 0.05)) < 1.5 and abs(rx - (320 - F * 0.05)) < 1.5, (lx, rx)
