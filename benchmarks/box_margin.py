"""Content box margin: how much of each content box a scored run's frames carried lies beyond the content's own
extent, i.e. what its margin took.

    .venv/bin/python -m benchmarks.box_margin RUN.score/frames.jsonl [...]    # repo root

For each scored frame with ``viewport`` boxes (``vvcast replay --content-viewport --score``), the box the server sent
is set against the box the same outline (the content frame's mesh hull), rendered pose and eye give with no margin
(server/render/content_box.py ``content_box`` with ``margin_deg`` 0 and the same 4 px floor). Rows: each box's
area, the no-margin box's area and its share of the sent one; then per file the share over all boxes (area without
the margin / area sent). A box of content wholly outside the eye (only the margin past its edge brought it in) has
no no-margin box and counts 0.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def margin_rows(frames_jsonl: Path) -> tuple[list[tuple[float, int, int, int]], float]:
    """(trace s, eye, area sent, area without margin) per box of ``frames_jsonl``, and the file's share (area
    without margin over area sent; 1.0 with no box)."""
    import numpy as np

    from headset.score.scoring import content_pose, eye_specs
    from predictor.pose import Pose
    from server.asset import load
    from server.render.camera import CONTENT_ANCHOR_M
    from server.render.content_box import MARGIN_FLOOR_PX, content_box, mesh_outline
    from server.render.view import EyeView

    lines = frames_jsonl.read_text().splitlines()
    header = json.loads(lines[0])
    specs = eye_specs(header)
    eyes = [EyeView(s.projection, np.asarray(s.eye_offset_m, dtype=float)) for s in specs]
    reader = load(Path(header["asset"]["path"])).reader()
    outlines: dict[int, np.ndarray | None] = {}
    rows = []
    try:
        for line in lines[1:]:
            sample = json.loads(line)
            meta = sample["meta"]
            if not meta.get("viewport"):
                continue
            index = int(meta["content_frame"])
            if index not in outlines:
                outlines[index] = mesh_outline(reader.mesh(index))
            outline = outlines[index]
            position, orientation = content_pose(header, meta["position"], meta["orientation"])
            pose = Pose(0.0, position, orientation)
            for b in meta["viewport"]:
                k = int(b["eye"])
                spec = specs[k]
                plain = None
                if outline is not None:
                    plain = content_box(
                        outline, CONTENT_ANCHOR_M, pose, eyes[k], spec.width_px, spec.height_px, MARGIN_FLOOR_PX
                    )
                sent = int(b["box"][2]) * int(b["box"][3])
                rows.append((float(sample.get("trace_t_s", 0.0)), k, sent, 0 if plain is None else plain.w * plain.h))
    finally:
        reader.close()
    total = sum(r[2] for r in rows)
    return rows, (sum(r[3] for r in rows) / total if total else 1.0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("frames", nargs="+", type=Path, help="a scored run's frames.jsonl")
    args = parser.parse_args(argv)
    for path in args.frames:
        if not path.is_file():
            raise SystemExit(f"box_margin: {path}: no such file (a scored run's RUN.score/frames.jsonl)")
        rows, share = margin_rows(path)
        print(f"{path}")
        print(f"{'trace s':>8s} {'eye':>3s} {'box px':>9s} {'no margin':>9s} {'share':>6s}")
        for t_s, eye, sent, plain in rows:
            print(f"{t_s:8.1f} {eye:3d} {sent:9d} {plain:9d} {plain / sent:6.2f}")
        print(f"area without the margin / area sent, all boxes: {share:.3f}")


if __name__ == "__main__":
    main()
