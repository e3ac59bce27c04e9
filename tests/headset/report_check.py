"""Reading a replay report (headset.report) back for the tests: its table cells and its figures."""

from __future__ import annotations

import base64
import io
import json
import math
from html.parser import HTMLParser
from typing import Any

import numpy as np
from PIL import Image

from headset.report import FIGURES, ROWS, Row, run_from_json


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.cells: list[dict[str, Any]] = []  # every table cell with data-key: attributes and text
        self.images: dict[str, str] = {}  # img id -> src
        self.headers: list[str] = []
        self._cell: dict[str, Any] | None = None
        self._th: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "td" and "data-key" in a:
            self._cell = {**a, "text": ""}
        elif tag == "img":
            self.images[a.get("id") or ""] = a.get("src") or ""
        elif tag == "th":
            self._th = []

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell["text"] += data
        if self._th is not None:
            self._th.append(data)

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None:
            self.cells.append(self._cell)
            self._cell = None
        elif tag == "th" and self._th is not None:
            self.headers.append("".join(self._th))
            self._th = None


def parse_page(text: str) -> _Page:
    page = _Page()
    page.feed(text)
    return page


def figure_images(page: _Page) -> dict[str, np.ndarray]:
    """Every figure of the report, decoded (RGB arrays by figure id); asserts each is there and is a PNG."""
    out = {}
    for fig_id, _ in FIGURES:
        src = page.images.get(f"img-{fig_id}")
        assert src and src.startswith("data:image/png;base64,"), f"figure {fig_id} is not inline: {str(src)[:60]}"
        png = base64.b64decode(src.split(",", 1)[1])
        assert png[:8] == b"\x89PNG\r\n\x1a\n", fig_id
        out[fig_id] = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    return out


def assert_figures_drawn(images: dict[str, np.ndarray]) -> None:
    for fig_id, img in images.items():
        h, w, _ = img.shape
        assert w >= 400 and h >= 150, (fig_id, img.shape)
        colours = len(np.unique(img.reshape(-1, 3)[::7], axis=0))
        assert colours > 30, f"figure {fig_id} looks empty ({colours} colours)"
        assert (img.sum(axis=2) < 600).mean() > 0.02, f"figure {fig_id} has almost nothing drawn"


def _row(key: str) -> Row:
    return next(r for r in ROWS if r.key == key)


def _json_value(row: Row, data: dict[str, Any]) -> Any:
    """The row's value computed here from the JSON, independently of the report's own code where it derives it."""
    s = data["summary"]
    if row.derive is None:
        v: Any = s
        for k in row.key.split("."):
            v = v.get(k) if isinstance(v, dict) else None
        return v
    if row.key.startswith("ratio."):
        kind = "angle_deg" if row.key.endswith("angle") else "position_m"
        a = s["registration_error"][kind]["mean"]
        b = (s.get("unpredicted_error") or {}).get(kind, {}).get("mean")
        return None if a is None or not b else a / b
    if row.key == "bitrate_kbps":
        values = [m["bitrate_kbps"] for m in data["stats"] if m.get("bitrate_kbps") is not None]
        return float(np.mean(values)) if values else None
    if row.key in ("sessions", "reconnects"):
        return len(s[row.key]) if isinstance(s.get(row.key), list) else None
    return row.derive(run_from_json(data))


def assert_table_matches(page: _Page, runs: list[dict[str, Any]], must_have: list[str]) -> None:
    """Every numeric cell of the summary table holds the JSON's own number, shown at the row's precision."""
    seen = set()
    for cell in page.cells:
        row = _row(cell["data-key"])
        i = int(cell["data-run"])
        expected = _json_value(row, runs[i])
        if "data-value" not in cell:
            assert expected is None, (row.key, i, expected)
            continue
        got = json.loads(cell["data-value"])
        seen.add(row.key)
        if row.kind == "num":
            assert math.isclose(got, expected, rel_tol=1e-9, abs_tol=1e-12), (row.key, i, got, expected)
            assert cell["text"] == f"{expected * row.scale:.{row.digits}f}", (row.key, cell["text"], expected)
        else:
            assert got == str(expected), (row.key, got, expected)
    missing = [k for k in must_have if k not in seen]
    assert not missing, f"rows missing from the table: {missing}"
