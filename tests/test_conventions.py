"""docs/conventions.md, checked: the pure conversions here, real renders (EGL and OSMesa, each in its own
process) in tests/render/gl_conventions.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from render.glrun import run_checks
from scipy.spatial.transform import Rotation

from predictor.pose import Pose
from server.render.camera import (
    camera_to_world_gl,
    mirror_position,
    mirror_quaternion,
    view_matrix_gl,
    webxr_to_unity,
)
from server.render.view import EyeView, View, perspective, projection_from_webxr

S = np.diag([1.0, 1.0, -1.0])
GL_CHECKS = Path(__file__).parent / "render" / "gl_conventions.py"


def test_quaternion_mirror_is_the_reflection_conjugate() -> None:
    rng = np.random.default_rng(3)
    for q in Rotation.random(50, random_state=rng).as_quat():
        r = Rotation.from_quat(q).as_matrix()
        assert np.allclose(Rotation.from_quat(mirror_quaternion(q)).as_matrix(), S @ r @ S)
        assert np.allclose(mirror_quaternion(mirror_quaternion(q)), q)  # its own inverse


def test_position_mirror() -> None:
    assert np.allclose(mirror_position([1, 2, 3]), [1, 2, -3])


def test_identity_head_looks_along_unity_plus_z() -> None:
    c = camera_to_world_gl(Pose(0, [0, 1.6, 0], [0, 0, 0, 1]))
    forward_gl = -c[:3, 2]  # an OpenGL camera looks down its -z
    assert np.allclose(S @ forward_gl, [0, 0, 1])  # back in Unity: +z
    assert np.allclose(c[:3, 3], [0, 1.6, 0])


def test_unity_yaw_plus_turns_right() -> None:
    # Unity: Quaternion.Euler(0, 90, 0) * forward = right; the raw-number rotation does the same
    q = Rotation.from_euler("y", 90, degrees=True).as_quat()
    c = camera_to_world_gl(Pose(0, [0, 0, 0], q))
    assert np.allclose(S @ -c[:3, 2], [1, 0, 0])


def test_webxr_forward_is_unity_forward() -> None:
    pose = webxr_to_unity(np.array([0.0, 1.6, -1.0]), np.array([0, 0, 0, 1.0]))
    assert np.allclose(pose.position_m, [0, 1.6, 1.0])


def test_view_is_inverse_of_camera_pose() -> None:
    q = Rotation.from_euler("xyz", [10, -40, 5], degrees=True).as_quat()
    pose = Pose(0, [0.3, 1.5, -0.2], q)
    off = np.array([0.032, 0, 0])
    assert np.allclose(view_matrix_gl(pose, off) @ camera_to_world_gl(pose, off), np.eye(4))


def test_eye_offset_is_in_the_head_frame() -> None:
    q = Rotation.from_euler("y", 90, degrees=True).as_quat()  # facing +x: the head's right is -z (Unity)
    c = camera_to_world_gl(Pose(0, [0, 0, 0], q), np.array([0.05, 0, 0]))
    assert np.allclose(S @ c[:3, 3], [0, 0, -0.05])


def test_webxr_projection_is_column_major() -> None:
    p = perspective(60.0, 4 / 3)
    assert np.allclose(projection_from_webxr(p.T.reshape(-1)), p)
    with pytest.raises(ValueError, match="16 numbers"):
        projection_from_webxr([1.0] * 15)


def test_view_validation() -> None:
    with pytest.raises(ValueError, match="even width"):
        View.stereo(641, 480)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        EyeView(np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="1 or 2 eyes"):
        View(640, 480, ())
    v = View.stereo(1280, 720)
    assert v.viewports() == [(0, 0, 640, 720), (640, 0, 640, 720)]
    assert v.eyes[0].eye_offset_m[0] < 0 < v.eyes[1].eye_offset_m[0]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_rendered_marker_positions(backend: str) -> None:
    run_checks(GL_CHECKS, backend)


def test_the_protocols_convention_is_the_renderers_mirror() -> None:
    from server.protocol import UNITY, WEBXR

    rng = np.random.default_rng(7)
    for q in Rotation.random(20, random_state=3).as_quat():
        p = rng.normal(size=3)
        pos, quat = WEBXR.pose_to_unity(tuple(p), tuple(q))
        assert np.allclose(pos, mirror_position(p)) and np.allclose(quat, mirror_quaternion(q))
        assert UNITY.pose_to_unity(tuple(p), tuple(q)) == (tuple(p), tuple(q))


def test_the_closed_form_camera_equals_scipy_s_rotation() -> None:
    """camera_to_world_gl's closed-form quaternion -> matrix (the render thread's, four times a frame) against its
    oracle, scipy's Rotation, on random and unnormalised quaternions and an eye offset: S R S and S p."""
    rng = np.random.default_rng(3)
    for q in [*rng.normal(size=(50, 4)), np.array([0.0, 0.0, 0.0, 2.0]), np.array([1e-3, 0.0, 0.0, 0.0])]:
        position, offset = rng.normal(size=3), rng.normal(size=3) * 0.05
        r = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        expected = np.eye(4)
        expected[:3, :3] = S @ r @ S
        expected[:3, 3] = S @ (position + r @ offset)
        assert np.allclose(camera_to_world_gl(Pose(0, position, q), offset), expected, atol=1e-12)
    with pytest.raises(ValueError, match="is not a rotation"):
        camera_to_world_gl(Pose(0, [0, 0, 0], [0, 0, 0, 0]))
