"""The content viewport's maths (server/render/content_box.py): a known cube at a known pose gives the expected pixel
box; behind the viewer -> absent; partly outside -> clipped to the eye grown by the margin, which only the eye's
edges get; the margin grows with the look-ahead; the boxes are laid side by side below the tag's strip; the
off-axis projection maps the box onto the whole viewport."""

from __future__ import annotations

import math

import numpy as np
import pytest

from predictor.pose import Pose
from server.asset.types import MeshFrame
from server.protocol.viewport import box_fits_eye
from server.render import content_box as cb
from server.render.camera import model_matrix_gl
from server.render.view import View

CUBE = cb.box_corners_m(np.array([-0.5, -0.5, -0.5]), np.array([0.5, 0.5, 0.5]))  # its outline: the corners
AHEAD = Pose(0.0, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))  # Unity: at the origin, looking +z
BEHIND = Pose(0.0, np.zeros(3), np.array([0.0, 1.0, 0.0, 0.0]))  # turned 180 deg about +y
F_PX = 240 / math.tan(math.radians(30))  # 60 deg vertical field of view at 480 rows (square pixels)


def test_a_known_cube_gives_the_expected_box() -> None:
    eye = View.mono(640, 480).eyes[0]
    box = cb.content_box(CUBE, np.array([0.0, 0.0, 3.0]), AHEAD, eye, 640, 480, grow_px=0)
    half = F_PX * 0.5 / 2.5  # the near face (z = 2.5 m) is the widest
    assert box == cb.Rect(
        math.floor(320 - half),
        math.floor(240 - half),
        math.ceil(320 + half) - math.floor(320 - half),
        math.ceil(240 + half) - math.floor(240 - half),
    )
    grown = cb.content_box(CUBE, np.array([0.0, 0.0, 3.0]), AHEAD, eye, 640, 480, grow_px=10)
    assert grown == cb.Rect(box.x - 10, box.y - 10, box.w + 20, box.h + 20)


def test_content_above_and_right_lands_up_and_right() -> None:
    eye = View.mono(640, 480).eyes[0]
    box = cb.content_box(CUBE, np.array([1.0, 1.0, 5.0]), AHEAD, eye, 640, 480, grow_px=0)
    assert box is not None and box.x > 320 and box.y + box.h < 240  # y down in pixels: up is smaller y


def test_behind_the_viewer_or_outside_the_eye_is_absent() -> None:
    eye = View.mono(640, 480).eyes[0]
    assert cb.content_box(CUBE, np.array([0.0, 0.0, 3.0]), BEHIND, eye, 640, 480, grow_px=20) is None
    assert cb.content_box(CUBE, np.array([10.0, 0.0, 3.0]), AHEAD, eye, 640, 480, grow_px=4) is None


def test_partly_outside_is_clipped_to_the_eye_and_its_margin_and_around_the_viewer_is_the_whole_eye() -> None:
    eye = View.mono(640, 480).eyes[0]
    box = cb.content_box(CUBE, np.array([1.5, 0.0, 3.0]), AHEAD, eye, 640, 480, grow_px=4)
    # the margin is rendered past the eye's edge too (reprojection brings it into view), and no farther
    assert box is not None and box.x + box.w == 640 + 4 and box.x > 320 and not box.inside(640, 480)
    around = cb.content_box(CUBE, np.array([0.0, 0.0, 0.2]), AHEAD, eye, 640, 480, grow_px=4)
    assert around == cb.Rect(-4, -4, 648, 488)
    # a margin past the protocol's overscan (a quarter of the eye) is cut there
    wide = cb.content_box(CUBE, np.array([0.0, 0.0, 0.2]), AHEAD, eye, 640, 480, grow_px=500)
    assert wide == cb.Rect(-160, -120, 960, 720)
    assert box_fits_eye(wide.as_tuple(), 640, 480)


def test_content_just_outside_the_eye_is_rendered_when_within_the_margin() -> None:
    eye = View.mono(640, 480).eyes[0]
    # the cube's left edge (x = 2.8 m) on its far face (z = 3.5 m) projects at 320 + F_PX * 2.8 / 3.5 ~ 652 px: 12 px
    # past the right edge of the eye, the nearest any of it comes
    anchor = np.array([3.3, 0.0, 3.0])
    assert cb.content_box(CUBE, anchor, AHEAD, eye, 640, 480, grow_px=4) is None
    near = cb.content_box(CUBE, anchor, AHEAD, eye, 640, 480, grow_px=40)
    assert near is not None and near.x < 640 < near.x + near.w == 640 + 40


def test_the_margin_grows_with_the_lookahead_and_the_measured_error() -> None:
    short, long = cb.expected_error_deg(20.0), cb.expected_error_deg(120.0)
    assert short < long
    assert cb.expected_error_deg(20.0, registration_p95_deg=5.0) == 5.0  # a measured error replaces the prior ...
    assert cb.expected_error_deg(120.0, registration_p95_deg=0.5) == 0.5  # ... below it too
    with_position = cb.expected_error_deg(20.0, registration_p95_deg=5.0, position_p95_m=0.02, content_distance_m=2)
    assert with_position == pytest.approx(5.0 + math.degrees(0.01))


def _lattice(n: int = 9) -> np.ndarray:
    """Points filling the unit cube ``CUBE`` (asset-local, m): n x n x n of them, its surface included."""
    axis = np.linspace(-0.5, 0.5, n)
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)


def _pixel_x(point_world_gl: np.ndarray, pose: Pose, eye: object, width: int, height: int) -> float:
    extent = cb.project_box(point_world_gl[None, :], pose, eye, width, height)  # type: ignore[arg-type]
    assert extent is not None
    return extent[0]


def _yawed(yaw_deg: float) -> Pose:
    half = math.radians(yaw_deg) / 2
    return Pose(0.0, np.zeros(3), np.array([0.0, math.sin(half), 0.0, math.cos(half)]))


def _covers_what_a_turn_shows(box: cb.Rect, anchor: np.ndarray, eye: object, width: int, height: int, error: float):
    """Every point of the cube that a head turned by ``error`` deg either way sees inside the eye was rendered
    inside ``box`` at the unturned pose (the client reprojects the frame to the turned pose: what it shows of the
    content comes from the box), and some points were near enough to the eye's edge for that to be tested."""
    world = np.c_[_lattice(), np.ones(9**3)] @ model_matrix_gl(anchor).T
    seen_from_outside = 0
    for yaw in (-error, error):
        for point in world[:, :3]:
            if not 0.0 <= _pixel_x(point, _yawed(yaw), eye, width, height) < width:
                continue
            x = _pixel_x(point, AHEAD, eye, width, height)
            assert box.x <= x <= box.x + box.w, (yaw, box, x)
            seen_from_outside += not 0.0 <= x < width
    assert seen_from_outside > 0  # a turn brought content from beyond the eye's edge into view


def test_inside_the_eye_the_margin_adds_nothing() -> None:
    """The frame holds all of the content inside the eye, and reprojection to the display pose carries it along with
    its box, so a prediction error uncovers nothing there: the box is the content's extent and ``grow_px``, whatever
    the margin (the margin had grown every edge, a quarter of the demo's boxes' area or more,
    docs/measurements.md, 2026-12-24, "the margin inside the eye")."""
    eye = View.mono(640, 480).eyes[0]
    plain = cb.content_box(CUBE, np.array([0.0, 0.0, 3.0]), AHEAD, eye, 640, 480, grow_px=4)
    for margin_deg in (0.5, 2.0, 10.0):
        assert cb.content_box(CUBE, np.array([0.0, 0.0, 3.0]), AHEAD, eye, 640, 480, 4, margin_deg) == plain


def test_at_the_eyes_edge_the_margin_is_the_error_turned_there() -> None:
    """Content cut by the eye's side is rendered past it by the error turned at that edge, which near the side of a
    wide eye is more than f tan(error) pixels (a turn moves a point there further): whatever a turn of the error
    either way brings into view was rendered. The edge inside the eye stays at the content's extent."""
    wide = View.mono(1440, 936, vfov_deg=60.0).eyes[0]  # a HoloLens 2 class eye: about 83 deg across
    f_wide = 936 / 2 / math.tan(math.radians(30.0))
    anchor = np.array([2.6, 0.0, 3.0])  # across the eye's right side
    error = 1.5
    plain = cb.content_box(CUBE, anchor, AHEAD, wide, 1440, 936, grow_px=0)
    box = cb.content_box(CUBE, anchor, AHEAD, wide, 1440, 936, grow_px=0, margin_deg=error)
    assert plain is not None and box is not None and plain.x + plain.w == 1440
    assert box.x == plain.x and (box.x + box.w) - 1440 > 1.4 * f_wide * math.tan(math.radians(error))
    _covers_what_a_turn_shows(box, anchor, wide, 1440, 936, error)
    assert cb.widened_px(320.0, 640, 1.0, 0.0, 0.0, 1) == pytest.approx(320.0)  # no error: unmoved


def test_content_just_outside_the_eye_gets_a_box_within_the_angular_margin() -> None:
    eye = View.mono(640, 480).eyes[0]
    anchor = np.array([3.3, 0.0, 3.0])  # 12 px past the eye's right edge at the nearest (as above)
    assert cb.content_box(CUBE, anchor, AHEAD, eye, 640, 480, grow_px=4) is None
    box = cb.content_box(CUBE, anchor, AHEAD, eye, 640, 480, grow_px=4, margin_deg=4.0)
    nearest_px = 320 + F_PX * 2.8 / 3.5
    assert box is not None and box.x == math.floor(nearest_px) - 4 and box.x + box.w > nearest_px
    _covers_what_a_turn_shows(box, anchor, eye, 640, 480, 4.0)


def test_an_off_axis_eye_widens_about_its_own_axis() -> None:
    """A WebXR-style asymmetric projection (the eye's axis off the viewport's centre): what a turn by the error
    brings into view past the eye's edge was still rendered."""
    eye = View.mono(640, 480).eyes[0]
    skewed = np.array(eye.projection, dtype=float)
    skewed[0, 2], skewed[1, 2] = 0.2, -0.1  # the frustum shifted: NDC = P00 tan - P02
    off = type(eye)(projection=skewed, eye_offset_m=eye.eye_offset_m)
    anchor = np.array([1.9, 0.3, 3.0])  # across the eye's right edge
    box = cb.content_box(CUBE, anchor, AHEAD, off, 640, 480, grow_px=0, margin_deg=2.0)
    assert box is not None and box.x + box.w > 640
    _covers_what_a_turn_shows(box, anchor, off, 640, 480, 2.0)


def test_layout_side_by_side_below_the_tag_capped_to_fit() -> None:
    boxes = [(0, cb.Rect(100, 50, 200, 300)), (1, cb.Rect(80, 50, 200, 300))]
    plan = cb.layout(boxes, (640, 480), (640, 480), density=1.0, reserved_top_px=8)
    assert [b.video for b in plan.boxes] == [cb.Rect(0, 8, 200, 300), cb.Rect(200, 8, 200, 300)]
    assert plan.density == 1.0
    capped = cb.layout(boxes, (640, 480), (320, 240), density=1.0, reserved_top_px=8)
    assert capped.density < 1.0
    for b in capped.boxes:
        assert b.video.inside(320, 240) and b.video.y >= 8
    assert capped.boxes[0].video.x + capped.boxes[0].video.w <= capped.boxes[1].video.x
    assert abs(b.video.w / b.box.w - b.video.h / b.box.h) < 2 / b.box.h  # one density up to rounding
    assert cb.layout([], (640, 480), (640, 480), 1.0, 8).boxes == ()
    assert cb.layout(boxes, (640, 480), (640, 480), 1.0, 8).to_json()[1] == {
        "eye": 1,
        "box": [80, 50, 200, 300],
        "video": [200, 8, 200, 300],
    }


def test_plan_one_box_per_eye_in_view_and_none_without_geometry() -> None:
    view = View.stereo(1280, 480)
    request = cb.ViewportRequest((1280, 480), 1.0, margin_deg=2.0, reserved_top_px=8)
    plan = cb.plan(request, CUBE, np.array([0.0, 0.0, 3.0]), AHEAD, view.eyes, (640, 480))
    assert [b.eye for b in plan.boxes] == [0, 1]
    left, right = plan.boxes
    assert left.box.x > right.box.x  # the left eye sees the content further right (parallax)
    assert cb.plan(request, None, np.zeros(3), AHEAD, view.eyes, (640, 480)).boxes == ()
    assert cb.plan(request, CUBE, np.array([0.0, 0.0, 3.0]), BEHIND, view.eyes, (640, 480)).boxes == ()


def test_crop_projection_maps_the_box_onto_the_viewport() -> None:
    eye = View.mono(640, 480).eyes[0]
    box = cb.Rect(236, 100, 168, 200)
    cropped = cb.crop_projection(eye.projection, box, 640, 480)
    rng = np.random.default_rng(3)
    points = np.c_[rng.uniform(-1, 1, (20, 2)), -rng.uniform(1, 5, 20), np.ones(20)]  # camera space, -z ahead

    def pixels(p: np.ndarray, w: int, h: int) -> np.ndarray:
        clip = points @ p.T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) * w / 2, (1 - ndc[:, 1]) * h / 2]

    in_eye = pixels(eye.projection, 640, 480)
    in_box = pixels(cropped, 84, 100)  # drawn at density 0.5
    np.testing.assert_allclose(in_box, (in_eye - [box.x, box.y]) * 0.5, atol=1e-9)
    np.testing.assert_array_equal(cropped[2:], eye.projection[2:])  # depth unchanged


def test_mesh_bounds_and_an_empty_mesh() -> None:
    mesh = MeshFrame(np.array([[0, 0, 0], [1, 2, 3], [-1, 0, 1]], np.float32), None, np.array([[0, 1, 2]], np.uint32))
    lo, hi = cb.mesh_bounds(mesh)
    np.testing.assert_array_equal(lo, [-1, 0, 0])
    np.testing.assert_array_equal(hi, [1, 2, 3])
    assert cb.mesh_bounds(MeshFrame(mesh.positions_m, None, np.zeros((0, 3), np.uint32))) is None


def _extent(points_m: np.ndarray, pose: Pose, anchor_m: np.ndarray) -> tuple[float, float, float, float]:
    """The pixel extent of asset-local ``points_m`` seen by a 640x480 mono eye at ``pose``."""
    world = np.c_[points_m, np.ones(len(points_m))] @ model_matrix_gl(anchor_m).T
    extent = cb.project_box(world[:, :3], pose, View.mono(640, 480).eyes[0], 640, 480)
    assert extent is not None
    return extent


def test_the_demo_meshs_outline_projects_to_its_whole_extent_and_inside_its_bounds() -> None:
    """The demo's first mesh (tens of thousands of vertices): its outline is a few hundred of them, and at head
    poses turned and moved about the figure the rectangle around the projected outline is the rectangle around
    every projected vertex (to float rounding), inside the bounding box corners' rectangle and smaller."""
    import assets
    from server.asset import load

    video = load(assets.default_asset_path())
    reader = video.reader()
    try:
        frame = cb.with_outline(reader.frame(0))
    finally:
        reader.close()
    mesh, outline = frame.mesh, frame.outline_m
    assert outline is not None and 20 < len(outline) < len(mesh.positions_m) / 10
    corners = cb.box_corners_m(*cb.mesh_bounds(mesh))
    anchor = np.array([0.0, -0.9, 2.0])  # the figure's middle ahead of the eye
    rng = np.random.default_rng(5)
    areas = []
    for _ in range(12):
        yaw, pitch = np.radians(rng.uniform(-12, 12, 2))
        q = np.array([np.sin(pitch / 2) * np.cos(yaw / 2), np.sin(yaw / 2) * np.cos(pitch / 2), 0.0, 1.0])
        pose = Pose(0.0, rng.uniform(-0.3, 0.3, 3), q / np.linalg.norm(q))
        hull = _extent(outline, pose, anchor)
        every = _extent(mesh.positions_m.astype(float), pose, anchor)
        box = _extent(corners, pose, anchor)
        np.testing.assert_allclose(hull, every, atol=1e-3)
        assert box[0] <= hull[0] and box[1] <= hull[1] and hull[2] <= box[2] and hull[3] <= box[3]
        areas.append((hull[2] - hull[0]) * (hull[3] - hull[1]) / ((box[2] - box[0]) * (box[3] - box[1])))
    assert max(areas) < 0.95


def test_outlines_of_small_flat_and_empty_meshes() -> None:
    """A small mesh is its own outline; a flat one (no 3-D hull) falls back to its bounding box's corners, which
    hold every vertex; a mesh with no triangle has none."""
    tri = MeshFrame(np.array([[0, 0, 0], [1, 2, 3], [-1, 0, 1]], np.float32), None, np.array([[0, 1, 2]], np.uint32))
    np.testing.assert_array_equal(cb.mesh_outline(tri), tri.positions_m)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 10), np.linspace(0, 2, 10)), -1).reshape(-1, 2)
    flat = MeshFrame(np.c_[grid, np.full(len(grid), 3.0)].astype(np.float32), None, np.array([[0, 1, 2]], np.uint32))
    outline = cb.mesh_outline(flat)
    assert outline is not None and len(outline) == 8
    assert (outline.min(axis=0) <= flat.positions_m.min(axis=0)).all()
    assert (outline.max(axis=0) >= flat.positions_m.max(axis=0)).all()
    assert cb.mesh_outline(MeshFrame(tri.positions_m, None, np.zeros((0, 3), np.uint32))) is None


def test_an_outline_beside_the_viewer_is_cut_at_the_near_plane() -> None:
    """A cube level with the eye and 3 m to its side straddles the near plane but is nowhere in view: no box (the
    whole eye, before). A cube half behind the eye and ahead of it to one side gives the extent of its part in
    front: that of a fine grid of its points in front of the near plane, which lies inside it."""
    eye = View.mono(640, 480).eyes[0]
    assert cb.content_box(CUBE, np.array([3.0, 0.0, 0.0]), AHEAD, eye, 640, 480, grow_px=20) is None
    anchor = np.array([0.9, 0.2, 0.3])  # z from -0.2 to 0.8 m: partly behind the eye
    box = cb.content_box(CUBE, anchor, AHEAD, eye, 640, 480, grow_px=0)
    axis = np.linspace(-0.5, 0.5, 81)
    grid = np.stack(np.meshgrid(axis, axis, axis), -1).reshape(-1, 3)
    world = np.c_[grid, np.ones(len(grid))] @ model_matrix_gl(anchor).T
    cam = world @ cb.view_matrix_gl(AHEAD, eye.eye_offset_m).T
    seen = world[-cam[:, 2] > cb.NEAR_M + 1e-9, :3]
    x0, y0, x1, y1 = cb.project_box(seen, AHEAD, eye, 640, 480)
    assert box is not None and box.w < 640  # not the whole eye
    # the grid's extent, clipped to the eye as the box is, within the box and within a few pixels of it
    gx0, gy0, gx1, gy1 = max(x0, 0), max(y0, 0), min(x1, 640), min(y1, 480)
    assert box.x <= gx0 and box.y <= gy0 and box.x + box.w >= gx1 and box.y + box.h >= gy1
    assert gx0 - box.x < 8 and gy0 - box.y < 8 and box.x + box.w - gx1 < 8 and box.y + box.h - gy1 < 8


def test_a_straddling_outline_with_many_points_is_cut_by_its_bounds() -> None:
    """Past MAX_CUT_PAIRS segments the bounding box's corners are cut instead: a box that holds the points' own."""
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.5, 0.5, (400, 3))
    anchor = np.array([0.9, 0.2, 0.3])
    eye = View.mono(640, 480).eyes[0]
    many = cb.content_box(points, anchor, AHEAD, eye, 640, 480, grow_px=0)
    few = cb.content_box(cb.box_corners_m(points.min(0), points.max(0)), anchor, AHEAD, eye, 640, 480, grow_px=0)
    assert many == few and many is not None and many.w < 640


def test_a_frames_bounds_from_its_outline_are_its_meshs_own() -> None:
    """The renderer takes a content frame's bounds (for its levels of detail) from the outline the decoder thread
    made: exactly the mesh's, for the demo's frames (a hull of thousands of vertices), a mesh of a few vertices
    (its own outline) and a flat one (its bounding box's corners); a mesh without triangles has none."""
    import assets
    from server.asset import load

    reader = load(assets.default_asset_path()).reader()
    try:
        meshes = [reader.mesh(k) for k in (0, 17, 41)]
    finally:
        reader.close()
    few = MeshFrame(np.array([[0, 0, 0], [1, 2, 3], [-1, 0, 1]], np.float32), None, np.array([[0, 1, 2]], np.uint32))
    flat = MeshFrame(
        np.array([[x, y, 0.5] for x in range(10) for y in range(10)], np.float32),
        None,
        np.array([[a, a + 1, a + 10] for a in range(80) if a % 10 < 9], np.uint32),
    )
    for mesh in [*meshes, few, flat]:
        lo, hi = cb.frame_bounds(mesh, cb.mesh_outline(mesh))
        want_lo, want_hi = cb.mesh_bounds(mesh)
        np.testing.assert_array_equal(lo, want_lo)
        np.testing.assert_array_equal(hi, want_hi)
    empty = MeshFrame(few.positions_m, None, np.zeros((0, 3), np.uint32))
    assert cb.frame_bounds(empty, None) is None
    no_outline = cb.frame_bounds(few, None)  # a frame no decoder thread prepared: the mesh's own bounds
    assert no_outline is not None
    np.testing.assert_array_equal(no_outline[1], cb.mesh_bounds(few)[1])
