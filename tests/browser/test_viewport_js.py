"""The web client's content-viewport checks and depth mesh (client_web/js/viewport.js, depth_mesh.js) against the
fake headset's (headset/score/viewport.py, depth_mesh.py), run in node on the same cases: the same boxes refused
for the same reason, the same depth grids decoded or refused, the same mesh to float32 and the same fill."""

from __future__ import annotations

import base64
import json
import math
import subprocess
import zlib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headset.score.depth_mesh import EyePose, mesh_vertices, rasterise
from headset.score.viewport import ViewportError, encode_depth, filled_depth, parse_depth, parse_viewport

from .harness import REPO_ROOT

TOOL = REPO_ROOT / "tests" / "browser" / "js" / "viewport_tool.mjs"
GOOD = {"eye": 0, "box": [10, 10, 40, 30], "video": [64, 0, 40, 30]}
LAYOUT = {"views": 2, "eye": [320, 240], "centre": [160, 120], "packed": [240, 180]}  # a frame.foveation
#: (raw viewport, a phrase both refusals say); None: accepted
VIEWPORTS = [
    ([GOOD, {"eye": 1, "box": [0, 0, 80, 60], "video": [110, 0, 80, 60]}], None),
    ([], None),
    (None, None),
    ("box", "is not a list"),
    ([[1]], "is not an object"),
    ([{**GOOD, "eye": 2}], "is not an eye of this 2-eye stream"),
    ([GOOD, GOOD], "eye 0 placed twice"),
    ([{**GOOD, "box": [10, 10, 40]}], "is not [x, y, w, h]"),
    ([{**GOOD, "box": [10, 10, 40.5, 30]}], "is not four whole pixels"),
    ([{**GOOD, "box": [10, 10, 0, 30]}], "w, h >= 1"),
    # a box may reach a quarter of the eye past each edge (80 x 60 px here), no farther
    ([{**GOOD, "box": [-80, -60, 40, 30]}, {"eye": 1, "box": [360, 250, 40, 30], "video": [110, 0, 40, 30]}], None),
    ([{**GOOD, "box": [-81, 10, 40, 30]}], "is outside the 320x240 eye (+80/60 px overscan)"),
    ([{**GOOD, "box": [370, 10, 40, 30]}], "is outside the 320x240 eye"),
    ([{**GOOD, "box": [10, 271, 40, 30]}], "is outside the 320x240 eye"),
    ([{**GOOD, "video": [-1, 0, 40, 30]}], "x, y must be >= 0"),
    ([{**GOOD, "video": [200, 0, 40, 30]}], "is outside the 224x120 video frame"),
    ([{**GOOD, "video": [64, 0, 40, 60]}], "video 40x60 is not the box 40x30 at one density"),
]


def _bad_checksum(raw: bytes) -> str:
    """``raw`` zlib-compressed with its Adler-32 (the last four bytes) wrong: inflates, but is not the data sent."""
    z = bytearray(zlib.compress(raw))
    z[-1] ^= 0x01
    return base64.b64encode(bytes(z)).decode()


def _depth(**kw) -> dict:
    return {**encode_depth([np.arange(12.0).reshape(4, 3) * 0.25, np.full((4, 3), 2.0)]), **kw}


DEPTHS = [
    (_depth(), None),
    (_depth(format="png"), "zlib-u16le-mm"),
    (_depth(cols=4), "holds 24 bytes, not 4x4 uint16"),
    (_depth(rows=0), "depth.rows 0 is not a whole number"),
    (_depth(eyes=[_depth()["eyes"][0]]), "one grid for each of the 2 eyes"),
    (_depth(eyes=["!!", "!!"]), "depth.eyes[0] is not base64 of zlib data"),
    (_depth(eyes=[base64.b64encode(b"raw").decode()] * 2), "is not base64 of zlib data"),
    (_depth(eyes=[base64.b64encode(zlib.compress(b"\0" * 25)).decode()] * 2), "holds 25 bytes"),
    (_depth(eyes=[_bad_checksum(np.full(12, 1500, "<u2").tobytes())] * 2), "is not base64 of zlib data"),
    (_depth(eyes=[base64.b64encode(zlib.compress(b"\0" * 24)[:-6]).decode()] * 2), "is not base64 of zlib data"),
]


def _projection(aspect: float, fovy_deg: float) -> np.ndarray:
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2)
    n, far = 0.05, 100.0
    return np.array(
        [[f / aspect, 0, 0, 0], [0, f, 0, 0], [0, 0, (far + n) / (n - far), 2 * far * n / (n - far)], [0, 0, -1, 0]]
    )


def _run(node_bin: str, tmp_path, cases: dict) -> dict:
    src = tmp_path / "cases.json"
    src.write_text(json.dumps(cases))
    r = subprocess.run(
        [node_bin, str(TOOL), str(src)], cwd=REPO_ROOT / "client_web", capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _python(f):
    try:
        return {"ok": f()}
    except ViewportError as e:
        return {"error": str(e)}


def test_the_js_and_python_checks_refuse_the_same_boxes_and_grids(node_bin, tmp_path) -> None:
    got = _run(
        node_bin,
        tmp_path,
        {
            "viewports": [{"raw": raw, "eyes": 2, "eye": [320, 240], "video": [224, 120]} for raw, _ in VIEWPORTS]
            + [{"raw": [GOOD], "eyes": 2, "eye": [320, 240], "video": [224, 120], "foveation": LAYOUT}],
            "depths": [{"raw": raw, "eyes": 2} for raw, _ in DEPTHS],
            "meshes": [],
            "fills": [],
        },
    )
    packed = got["viewports"][len(VIEWPORTS)]
    py = _python(lambda: parse_viewport([GOOD], 2, (320, 240), (224, 120), foveation=LAYOUT))
    assert "never packed" in packed.get("error", "") and "never packed" in py.get("error", ""), (packed, py)
    for (raw, phrase), js in zip(VIEWPORTS, got["viewports"][: len(VIEWPORTS)], strict=True):
        py = _python(lambda raw=raw: parse_viewport(raw, 2, (320, 240), (224, 120)))
        if phrase is None:
            assert "ok" in js and "ok" in py, (raw, js, py)
            if py["ok"] is None:
                assert js["ok"] is None
            else:
                assert {int(k): (v["box"], v["video"]) for k, v in js["ok"].items()} == {
                    k: (list(p.box), list(p.video)) for k, p in py["ok"].items()
                }
        else:
            assert phrase in js.get("error", "") and phrase in py.get("error", ""), (raw, js, py)
            assert "\n" not in js["error"]
    for (raw, phrase), js in zip(DEPTHS, got["depths"], strict=True):
        py = _python(lambda raw=raw: parse_depth(raw, 2))
        if phrase is None:
            assert [np.reshape(g, (js["ok"]["rows"], js["ok"]["cols"])).tolist() for g in js["ok"]["eyes"]] == [
                g.tolist() for g in py["ok"]
            ]
        else:
            assert phrase in js.get("error", "") and phrase in py.get("error", ""), (raw, js, py)


def test_the_js_mesh_is_the_python_mesh(node_bin, tmp_path) -> None:
    rng = np.random.default_rng(5)
    grid = rng.uniform(0.8, 3.0, (6, 5))
    grid[rng.random((6, 5)) < 0.3] = 0.0
    p_r, p_d = _projection(1.1, 90.0), _projection(1.1, 88.0)
    rendered = EyePose(
        (0.1, 1.6, -0.2), tuple(Rotation.from_euler("YX", [10, -3], degrees=True).as_quat()), (-0.032, 0, 0)
    )
    display = EyePose(
        (0.13, 1.58, -0.21), tuple(Rotation.from_euler("YX", [12, -4], degrees=True).as_quat()), (-0.032, 0, 0)
    )
    box, eye = (30, 40, 200, 150), (320, 290)
    got = _run(
        node_bin,
        tmp_path,
        {
            "viewports": [],
            "depths": [],
            "meshes": [
                {
                    "box": box,
                    "eye": eye,
                    "depth": {"rows": 6, "cols": 5, "grid": grid.ravel().tolist()},
                    "projRendered": p_r.T.ravel().tolist(),  # column-major
                    "rendered": {
                        "position": rendered.position_m,
                        "orientation": rendered.orientation_xyzw,
                        "offset": rendered.eye_offset_m,
                    },
                    "projDisplay": p_d.T.ravel().tolist(),
                    "display": {
                        "position": display.position_m,
                        "orientation": display.orientation_xyzw,
                        "offset": display.eye_offset_m,
                    },
                }
            ],
            "fills": [
                {"grid": grid.ravel().tolist(), "rows": 6, "cols": 5},
                {"grid": [0, 0, 0, 0], "rows": 2, "cols": 2},
            ],
        },
    )
    clip, quad, tris = mesh_vertices(box, eye, grid, p_r, rendered, p_d, display)
    js = got["meshes"][0]
    np.testing.assert_allclose(np.reshape(js["clip"], (-1, 4)), clip.astype(np.float32), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(np.reshape(js["quad"], (-1, 2)), quad.astype(np.float32))
    assert np.reshape(js["indices"], (-1, 3)).tolist() == tris.tolist()
    assert got["fills"][0] == filled_depth(grid).ravel().tolist()
    assert got["fills"][1] == [10.0] * 4


@pytest.mark.parametrize("n", [1, 3])
def test_a_grid_of_one_cell_or_a_few_makes_a_closed_mesh(n: int) -> None:
    clip, quad, tris = mesh_vertices(
        (0, 0, 10, 10),
        (10, 10),
        np.full((n, n), 2.0),
        np.eye(4),
        EyePose((0, 0, 0), (0, 0, 0, 1)),
        np.eye(4),
        EyePose((0, 0, 0), (0, 0, 0, 1)),
    )
    assert len(clip) == (n + 2) ** 2 and len(tris) == 2 * (n + 1) ** 2 and tris.max() == len(clip) - 1


def test_a_mesh_wholly_outside_the_eye_covers_nothing() -> None:
    """A box past the eye's edge (the overscan) that the display pose moves wholly out of view draws nothing, as
    GL clips it, instead of failing on the empty pixel list."""
    p = _projection(1.0, 60.0)
    turned = EyePose((0, 0, 0), tuple(Rotation.from_euler("y", 90, degrees=True).as_quat()))
    clip, quad, tris = mesh_vertices(
        (-20, 0, 40, 40), (100, 100), np.full((4, 4), 2.0), p, EyePose((0, 0, 0), (0, 0, 0, 1)), p, turned
    )
    u, v, covered = rasterise(clip, quad, tris, 100, 100)
    assert covered.shape == (100, 100) and not covered.any()
