"""write_all on a real evaluation of real traces: every file exists and holds what it should."""

from __future__ import annotations

import csv
import dataclasses
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from predictor.evaluation.evaluate import EvalResult, evaluate
from predictor.evaluation.figures import method_colour
from predictor.evaluation.report import choose_box_lat, write_all
from predictor.evaluation.ttest import COLUMNS

METHODS = ["baseline", "kalman-paper", "autoreg"]
LATS = [20, 60, 100]
TRACES = ["1", "4", "8", "10"]  # 8 has a 603 ms gap and a tracking jump


@pytest.fixture(scope="module")
def result(hololens_dir: Path) -> EvalResult:
    """The real evaluation (geodesic metric) of four real traces, 20 s each, with all three methods."""
    paths = [hololens_dir / f"{t}.csv" for t in TRACES]
    train = hololens_dir / "3.csv"  # the paper's autoreg training trace
    return evaluate(paths, METHODS, LATS, n_samples=4001, progress=False, autoreg_train=train)


@pytest.fixture(scope="module")
def written(result: EvalResult, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    out = tmp_path_factory.mktemp("eval")
    return out, write_all(result, out, figures=True, box_lat_ms=60)


class _Page(HTMLParser):
    """Collects image sources, table row counts (by table id) and the visible text."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.rows: dict[str, int] = {}
        self.text: list[str] = []
        self._table: str | None = None
        self._in_body = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.images.append(str(a["src"]))
        elif tag == "table":
            self._table = str(a["id"])
            self.rows[self._table] = 0
        elif tag == "tbody":
            self._in_body = True
        elif tag == "tr" and self._in_body and self._table is not None:
            self.rows[self._table] += 1

    def handle_endtag(self, tag: str) -> None:
        if tag == "tbody":
            self._in_body = False
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _page(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def _rgb(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=int)


def _has_colour(img: np.ndarray, hex_colour: str, alpha: float = 1.0, tol: int = 3, min_pixels: int = 30) -> bool:
    """Whether at least ``min_pixels`` pixels show ``hex_colour`` (drawn with ``alpha`` over white)."""
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)], dtype=float)
    shown = alpha * rgb + (1.0 - alpha) * 255.0
    return int(np.sum(np.all(np.abs(img - shown) <= tol, axis=2))) >= min_pixels


def test_write_all_writes_ttests_figures_and_report(written: tuple[Path, list[Path]]) -> None:
    out, paths = written
    names = sorted(p.relative_to(out).as_posix() for p in paths)
    assert names == sorted(
        [
            "ttests.csv",
            "report.html",
            "figures/fig1_trace.png",
            "figures/fig2_speed_cdf.png",
            "figures/fig3_mean_speed.png",
            "figures/fig4_error_boxes_lat60ms.png",
            "figures/fig5_mae_vs_lat.png",
        ]
    )
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)


def test_ttests_csv_has_a_row_per_method_trace_lat_and_quantity(written: tuple[Path, list[Path]]) -> None:
    out, _ = written
    with (out / "ttests.csv").open() as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == COLUMNS
    assert len(rows) == (len(METHODS) - 1) * len(TRACES) * len(LATS) * 2
    assert {(r["method"], r["trace"], int(r["lat_ms"]), r["quantity"]) for r in rows} == {
        (m, t, lat, q) for m in METHODS[1:] for t in TRACES for lat in LATS for q in ("pos", "ang")
    }
    assert all(np.isfinite(float(r["t"])) and 0.0 <= float(r["p"]) <= 1.0 for r in rows)


@pytest.mark.parametrize(
    ("name", "size", "colours"),
    [
        ("fig1_trace.png", (1200, 600), [method_colour(i) for i in range(3)]),  # x/y/z and yaw/pitch/roll
        ("fig2_speed_cdf.png", (1000, 450), ["#000000"]),
        # figures 3 and 4 widen with the number of traces; these are their sizes for four traces
        ("fig3_mean_speed.png", (800, 450), [method_colour(0), method_colour(1)]),
        ("fig4_error_boxes_lat60ms.png", (1000, 750), []),  # box colours: checked with their alpha below
        ("fig5_mae_vs_lat.png", (1200, 480), [method_colour(i) for i in range(len(METHODS))]),
    ],
)
def test_figures_are_real_images(
    written: tuple[Path, list[Path]], name: str, size: tuple[int, int], colours: list[str]
) -> None:
    out, _ = written
    path = out / "figures" / name
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size == size
    img = _rgb(path)
    assert img.std() > 20  # not a blank canvas
    packed = (img[..., 0] << 16) | (img[..., 1] << 8) | img[..., 2]
    assert np.unique(packed).size > 100  # lines, text, antialiasing: many distinct colours
    for c in colours:
        assert _has_colour(img, c), f"{name} shows no {c}"


def test_box_plot_has_a_box_colour_per_method(written: tuple[Path, list[Path]]) -> None:
    out, _ = written
    img = _rgb(out / "figures" / "fig4_error_boxes_lat60ms.png")
    for i in range(len(METHODS)):
        assert _has_colour(img, method_colour(i), alpha=0.8, min_pixels=500), METHODS[i]


def test_report_shows_every_figure_and_table(written: tuple[Path, list[Path]], result: EvalResult) -> None:
    out, _ = written
    page = _page(out / "report.html")
    pngs = sorted(p.relative_to(out).as_posix() for p in (out / "figures").glob("*.png"))
    assert sorted(page.images) == pngs
    assert len(page.images) == 5
    assert all((out / src).is_file() for src in page.images)
    assert page.rows == {
        "summary": len(METHODS) * len(LATS),
        "ttests": (len(METHODS) - 1) * len(TRACES) * len(LATS) * 2,
        "speeds": len(TRACES),
        "results": len(result.rows),
    }
    assert len(result.rows) == len(METHODS) * len(TRACES) * len(LATS)
    text = " ".join(page.text)
    assert "Protocol:" in text and str(result.protocol) in text
    assert "Angle metric: geodesic" in " ".join(text.split())
    assert "half the rotation angle" in text  # the note on geodesic against the paper's metric
    for mark in ("***", "n.s."):
        assert mark in text


def test_no_figures_writes_only_the_ttests(result: EvalResult, tmp_path: Path) -> None:
    paths = write_all(result, tmp_path, figures=False)
    assert paths == [tmp_path / "ttests.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ttests.csv"]


def test_without_baseline_the_report_says_why_there_are_no_ttests(hololens_dir: Path, tmp_path: Path) -> None:
    res = evaluate([hololens_dir / "2.csv"], ["kalman-paper"], [40], metric="paper", n_samples=2001, progress=False)
    write_all(res, tmp_path, figures=True, box_lat_ms=60)
    assert (tmp_path / "ttests.csv").read_text().splitlines() == [",".join(COLUMNS)]
    page = _page(tmp_path / "report.html")
    assert "ttests" not in page.rows
    text = " ".join(" ".join(page.text).split())
    assert "No t-tests: the method baseline was not evaluated" in text
    assert "Angle metric: paper" in text
    assert "nearest evaluated LAT" in text  # 60 ms was asked for the box plots, only 40 ms was evaluated
    assert (tmp_path / "figures" / "fig4_error_boxes_lat40ms.png").is_file()
    assert page.rows["results"] == 1


def test_box_lat_falls_back_to_the_nearest_evaluated() -> None:
    assert choose_box_lat([20, 40, 60, 80, 100], 60) == 60
    assert choose_box_lat([20, 100], 60) == 20  # a tie goes to the shorter LAT
    assert choose_box_lat([40], 60) == 40
    with pytest.raises(ValueError, match="no look-ahead times"):
        choose_box_lat([], 60)


def test_a_result_without_traces_is_a_clear_error(result: EvalResult, tmp_path: Path) -> None:
    empty = dataclasses.replace(result, traces={}, prepared={}, errors=[], rows=[])
    with pytest.raises(ValueError, match="no traces to plot"):
        write_all(empty, tmp_path, figures=True)


def test_online_protocol_report_on_a_raw_trace_with_a_gap(hololens_dir: Path, tmp_path: Path) -> None:
    res = evaluate([hololens_dir / "8.csv"], ["baseline", "kalman-paper"], [60], protocol="online", progress=False)
    paths = write_all(res, tmp_path, figures=True, box_lat_ms=60)
    assert len(paths) == 7
    page = _page(tmp_path / "report.html")
    assert page.rows == {"summary": 2, "ttests": 2, "speeds": 1, "results": 2}
    text = " ".join(" ".join(page.text).split())
    assert "Protocol: online" in text
    assert "n_skipped_gap" in text  # targets in trace 8's 603 ms gap are skipped and counted
    assert "max 603 ms" in text  # the raw trace's uneven steps, as evaluated
    img = _rgb(tmp_path / "figures" / "fig1_trace.png")
    assert img.std() > 20
