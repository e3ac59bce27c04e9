"""benchmarks/box_margin.py on a scored run's frames written here: a box sent with 10 px more than the content's
own extent on every side reports the share of its area the content's box takes, one sent as that box reports 1,
and a missing file is one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.box_margin import main, margin_rows
from headset.score.reference import AssetIdentity
from headset.score.wiring import eyes_json
from predictor.pose import Pose
from server import protocol as p
from server.asset import load
from server.asset.default import default_asset_path
from server.render.camera import CONTENT_ANCHOR_M
from server.render.content_box import MARGIN_FLOOR_PX, content_box, mesh_outline
from server.render.view import EyeView

W, H = 640, 480
ORIGIN_M = (0.0, 1.6, 0.0)
HEAD_M = (0.1, 0.0, -0.4)  # the pose the frames carry (relative to the origin, Unity)


def _frames(folder: Path) -> tuple[Path, int, int]:
    """A frames.jsonl of one frame whose left box has a 10 px margin and right box none; (path, the left box's
    content area, its sent area)."""
    asset = default_asset_path()
    views = (p.ViewSpec(None, 60.0, (-0.032, 0.0, 0.0)), p.ViewSpec(None, 60.0, (0.032, 0.0, 0.0)))
    eyes = eyes_json(views, W, H)
    header = {"type": "vvcast-score", "convention": "unity", "origin_m": list(ORIGIN_M), "eyes": eyes}
    header["asset"] = AssetIdentity.of(asset).to_json()
    reader = load(asset).reader()
    try:
        outline = mesh_outline(reader.mesh(0))
    finally:
        reader.close()
    assert outline is not None
    pose = Pose(0.0, np.add(ORIGIN_M, HEAD_M), np.array([0.0, 0.0, 0.0, 1.0]))
    boxes, areas = [], []
    for k, eye in enumerate(eyes):
        view = EyeView(np.asarray(eye["projection"], float).reshape(4, 4), np.asarray(eye["eye_offset_m"], float))
        plain = content_box(outline, CONTENT_ANCHOR_M, pose, view, W, H, MARGIN_FLOOR_PX)
        assert plain is not None and plain.inside(W, H)
        grow = 10 if k == 0 else 0
        box = [plain.x - grow, plain.y - grow, plain.w + 2 * grow, plain.h + 2 * grow]
        boxes.append({"eye": k, "box": box, "video": [0, 8, 100, 100]})
        areas.append((plain.w * plain.h, box[2] * box[3]))
    meta = {"position": list(HEAD_M), "orientation": [0.0, 0.0, 0.0, 1.0], "content_frame": 0, "viewport": boxes}
    lines = [header, {"trace_t_s": 2.0, "meta": meta}, {"trace_t_s": 3.0, "meta": meta | {"viewport": []}}]
    path = folder / "frames.jsonl"
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    return path, *areas[0]


def test_a_box_sent_with_a_margin_reports_the_contents_share(tmp_path: Path) -> None:
    path, content_px, sent_px = _frames(tmp_path)
    rows, share = margin_rows(path)
    assert [(t, eye) for t, eye, _, _ in rows] == [(2.0, 0), (2.0, 1)]  # the frame without boxes has no row
    (_, _, sent0, plain0), (_, _, sent1, plain1) = rows
    assert (sent0, plain0) == (sent_px, content_px) and plain0 < sent0
    assert plain1 == sent1
    assert share == pytest.approx((plain0 + plain1) / (sent0 + sent1))


def test_a_missing_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="no such file"):
        main([str(tmp_path / "nothing.jsonl")])
