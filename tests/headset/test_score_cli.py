"""The seen-picture score without a server: a run's samples captured by headset.score.capture from frames the
server's renderer drew (tagged, stereo) for a head that turns at a known rate while the frames lag behind it, then
``vvcast score`` on it: the held frame's periods, the score's sanity (rotation reprojection must beat none), a content
frame the asset lacks named, and each bad input refused with one line, exit 2, nothing written."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import av
import numpy as np
import pytest

from headset.score.capture import CaptureSettings, ScoreCapture, score_folder
from headset.score.reference import AssetIdentity
from headset.score.wiring import eyes_json
from headset.trace_clock import TraceClock
from predictor.pose import Pose
from server import protocol as p
from server.asset.default import default_asset_path
from server.cli import main
from server.render.renderer import Renderer
from server.render.view import EyeView, View, perspective

EYE_W, EYE_H = 160, 96
DISPLAY_HZ = 60.0
YAW_DEG_S = 40.0  # the head turns steadily to the left ...
LAG_MS = 60.0  # ... and each frame was rendered for where it was this long before it is shown
ORIGIN_M = (0.0, 1.6, 0.0)
START_MS = 1000.0
SHOWN_MS = [START_MS + 5.0 + 33.4 * n for n in range(9) if n != 4]  # 30 fps; frame 4 dropped: frame 3 is held
END_MS = SHOWN_MS[-1] + 30.0


def _yaw(t_ms: float) -> np.ndarray:
    half = math.radians(YAW_DEG_S * (t_ms - START_MS) / 1000.0) / 2.0
    return np.array([0.0, math.sin(half), 0.0, math.cos(half)])  # (x, y, z, w), about +y (Unity)


def _true_poses(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The head at the origin turning at YAW_DEG_S, at trace times (s; trace 0 = client START_MS)."""
    quats = np.array([_yaw(START_MS + 1000.0 * t) for t in np.atleast_1d(t_s)])
    return np.zeros((len(quats), 3)), quats


def _views() -> tuple[p.ViewSpec, ...]:
    return (p.ViewSpec(None, 60.0, (-0.032, 0.0, 0.0)), p.ViewSpec(None, 60.0, (0.032, 0.0, 0.0)))


def _capture(folder: Path, asset: Path) -> tuple[ScoreCapture, dict[tuple[int, int], p.FrameMessage]]:
    eyes = eyes_json(_views(), EYE_W, EYE_H)
    settings = CaptureSettings(
        folder=folder,
        every=2,
        display_hz=DISPLAY_HZ,
        eyes=eyes,
        asset=AssetIdentity.of(asset).to_json(),
        origin_m=ORIGIN_M,
    )
    capture = ScoreCapture(settings)
    capture.start(START_MS, (START_MS, END_MS))
    proj = perspective(60.0, EYE_W / EYE_H)
    view = View(2 * EYE_W, EYE_H, (EyeView(proj, np.array([-0.032, 0, 0])), EyeView(proj, np.array([0.032, 0, 0]))))
    metas: dict[tuple[int, int], p.FrameMessage] = {}
    with Renderer(asset, tag=True) as renderer:
        for number, shown_ms in enumerate(SHOWN_MS, start=1):
            rendered_for = _yaw(shown_ms - LAG_MS)
            content = number % renderer.frame_count
            pose = Pose(0.0, np.array(ORIGIN_M), rendered_for)
            rgb = renderer.render(pose, view, t_s=(content + 0.5) / 30.0, frame_number=number)
            metas[(0, number)] = p.FrameMessage(
                number, number, shown_ms - LAG_MS, 0.0, shown_ms - LAG_MS, (0.0, 0.0, 0.0), tuple(rendered_for), None,
                None, content,
            )  # fmt: skip
            capture.on_picture(0, number, shown_ms, av.VideoFrame.from_ndarray(rgb, format="rgb24"))
    return capture, metas


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run's JSON and its scoring data (RUN.score/), as vvcast replay --score leaves them before scoring."""
    run = tmp_path_factory.mktemp("run") / "run.json"
    capture, metas = _capture(score_folder(run), default_asset_path())
    capture.finish(END_MS, metas, TraceClock(0.0, START_MS), _true_poses, (0.0, 10.0))
    window_s = (END_MS - START_MS) / 1000.0
    run.write_text(json.dumps({"frames": [], "summary": {"window_s": window_s, "trace": "turn"}, "stats": []}))
    return run


def _copy(saved_run: Path, tmp_path: Path) -> Path:
    run = tmp_path / saved_run.name
    shutil.copy(saved_run, run)
    shutil.copytree(score_folder(saved_run), score_folder(run))
    return run


def _lines(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (score_folder(run) / "frames.jsonl").read_text().splitlines()]


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_every_other_display_period_is_sampled_and_a_dropped_frame_holds_the_last(saved_run: Path) -> None:
    header, *samples = _lines(saved_run)
    period = 1000.0 / DISPLAY_HZ
    # the refreshes from the first frame on (before it the display shows nothing of the stream)
    ticks = [START_MS + k * period for k in range(0, 100, 2) if SHOWN_MS[0] <= START_MS + k * period <= END_MS]
    assert [s["display_ms"] for s in samples] == pytest.approx(ticks)
    assert header["samples"] == len(samples) and header["origin_m"] == list(ORIGIN_M)
    for s in samples:  # each period shows the last frame shown before it
        before = [n for n, t in enumerate(SHOWN_MS, start=1) if t <= s["display_ms"]]
        assert s["frame"] == before[-1]
    held = [s for s in samples if s["frame"] == 4]  # frame 4 is the 4th shown: its successor was dropped
    assert held and max(s["held_periods"] for s in held) >= 2


def test_score_a_run_rotation_reprojection_beats_none(saved_run: Path, tmp_path: Path) -> None:
    run = _copy(saved_run, tmp_path)
    rotation, none = tmp_path / "rotation.json", tmp_path / "none.json"
    assert main(["score", str(run), "--out", str(rotation)]) == 0
    assert main(["score", str(run), "--out", str(none), "--reprojection", "none", "--workers", "1"]) == 0
    seen = json.loads(rotation.read_text())["summary"]["seen"]
    seen_none = json.loads(none.read_text())["summary"]["seen"]
    samples = len(_lines(run)) - 1
    assert seen["samples"] == seen["frames_scored"] == samples and seen["not_scored"] == {}
    assert seen["reprojection"] == "rotation" and seen_none["reprojection"] == "none"
    assert 0.0 < seen["flip_mean"] < seen_none["flip_mean"] < 1.0
    assert seen["reg_px_p50"] < seen_none["reg_px_p50"]
    # without reprojection the content sits the yaw turned since the frame's pose away: LAG_MS plus the wait for
    # the display (longer for a held frame), about focal_px * angle at the centre; rotation undoes all but a little
    focal_px = EYE_H / 2 / math.tan(math.radians(30))
    lag_ms = [s["display_ms"] - s["shown_ms"] + LAG_MS for s in _lines(run)[1:]]
    want_px = math.radians(YAW_DEG_S * float(np.median(lag_ms)) / 1000) * focal_px
    assert seen_none["reg_px_p50"] == pytest.approx(want_px, rel=0.25)
    assert seen["reg_px_p95"] < 1.5
    assert 0.0 <= seen["holes_pct"] < seen_none["holes_pct"] + 1.0
    frames = json.loads(rotation.read_text())["seen_frames"]
    assert len(frames) == samples and all(len(f["eyes"]) == 2 for f in frames if "eyes" in f)
    # each record keeps its sample's trace time, so that two runs' samples can be paired (benchmarks/seen_grid.py)
    assert [f["trace_t_s"] for f in frames] == [s.get("trace_t_s") for s in _lines(run)[1:]]
    assert all(f["trace_t_s"] is not None for f in frames if "eyes" in f)
    preview = score_folder(run) / frames[-1]["eyes"][0]["preview"]
    assert preview.is_file()


def test_a_content_frame_the_asset_lacks_is_counted_and_named(saved_run: Path, tmp_path: Path) -> None:
    run = _copy(saved_run, tmp_path)
    lines = _lines(run)
    lines[-1]["meta"]["content_frame"] = 999
    (score_folder(run) / "frames.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["score", str(run), "--no-flip", "--workers", "1"]) == 0
    seen = json.loads(run.read_text())["summary"]["seen"]
    assert seen["not_scored"].get("content missing") == 1 and seen["flip_mean"] is None
    named = [f for f in seen["not_scored_frames"] if f["reason"].startswith("content missing")]
    assert named[0]["frame"] == lines[-1]["frame"] and "999" in named[0]["reason"]


def test_a_frame_with_boxes_and_a_foveation_layout_is_refused_as_the_client_refuses_it(
    saved_run: Path, tmp_path: Path
) -> None:
    run = _copy(saved_run, tmp_path)
    lines = _lines(run)
    from server.protocol.foveation import FoveationLayout, FoveationSettings

    layout = FoveationLayout.for_frame(1280, 480, 2, FoveationSettings())
    assert layout is not None
    lines[-1]["meta"]["viewport"] = []
    lines[-1]["meta"]["foveation"] = layout.to_json()
    lines[-2]["meta"]["foveation"] = {"views": 2}  # not a layout: refused too, in one line
    (score_folder(run) / "frames.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["score", str(run), "--no-flip", "--workers", "1"]) == 0
    seen = json.loads(run.read_text())["summary"]["seen"]
    assert seen["not_scored"].get("refused") == 2
    named = {f["frame"]: f["reason"] for f in seen["not_scored_frames"] if f["reason"].startswith("refused")}
    assert "never packed" in named[lines[-1]["frame"]] and "foveation" in named[lines[-2]["frame"]]


@pytest.mark.parametrize("fault", ["missing run", "no scoring data", "cut mid-line", "lines missing", "other content"])
def test_bad_input_one_line_exit_2_nothing_written(
    fault: str, saved_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _copy(saved_run, tmp_path)
    frames = score_folder(run) / "frames.jsonl"
    out = tmp_path / "out.json"
    args = ["score", str(run), "--out", str(out), "--workers", "1"]
    if fault == "missing run":
        run.unlink()
        named = run.name
    elif fault == "no scoring data":
        shutil.rmtree(score_folder(run))
        named = "frames.jsonl"
    elif fault == "cut mid-line":
        frames.write_bytes(frames.read_bytes()[:-40])
        named = "frames.jsonl"
    elif fault == "lines missing":
        frames.write_text("".join(frames.read_text().splitlines(keepends=True)[:-2]))
        named = "frames.jsonl"
    else:
        args += ["--asset", str(default_asset_path().with_name("figure.glb"))]
        named = "figure.glb"
    before = run.read_bytes() if run.exists() else None
    assert main(args) == 2
    err = _one_line_error(capsys)
    assert err.startswith("vvcast score: ") and named in err
    assert {"cut mid-line": "truncated", "lines missing": "truncated", "other content": "other content"}.get(
        fault, ""
    ) in err
    assert not out.exists()
    assert (run.read_bytes() if run.exists() else None) == before


def test_the_default_sampling_scores_40_display_periods_a_minute() -> None:
    from headset.score.capture import default_every

    assert default_every(60.0) == 90 and default_every(72.0) == 108  # one every 1.5 s: 40 a minute
    assert default_every(0.5) == 1


def test_replay_score_needs_json(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(hololens_dir / "1.csv"), "--score"]) == 2
    assert "--score needs --json" in _one_line_error(capsys)


def test_replay_score_with_content_that_cannot_be_read(
    hololens_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["replay", str(hololens_dir / "1.csv"), "--score", "--json", str(tmp_path / "r.json")]
    assert main([*args, "--asset", str(tmp_path / "nothing.glb")]) == 2
    assert "nothing.glb" in _one_line_error(capsys)
    assert not (tmp_path / "r.score").exists()


def test_the_quads_coverage_is_where_the_reconstruction_draws_the_frame() -> None:
    """scoring.quad_coverage (the registration's area) is where reconstruct_eye covers an opaque display."""
    from headset.score.reconstruct import EyeView as ShownView
    from headset.score.reconstruct import reconstruct_eye
    from headset.score.scoring import quad_coverage

    proj = perspective(60.0, EYE_W / EYE_H)
    turned = _yaw(START_MS + 150.0)  # 6 deg of yaw, and a little pitch below
    pitched = (turned + np.array([0.02, 0.0, 0.0, 0.0])) / np.linalg.norm(turned + np.array([0.02, 0.0, 0.0, 0.0]))
    view = ShownView(EYE_W, EYE_H, proj, tuple(_yaw(START_MS)), tuple(pitched))
    picture = np.full((EYE_H, 2 * EYE_W, 3), 200, np.uint8)
    shown = reconstruct_eye(picture, 1, 2, None, view, "rotation", (0.1, 0.2, 0.3, 1.0))
    covered = quad_coverage(view, "rotation")
    assert covered is not None and 0.5 < covered.mean() < 0.98
    drawn = shown.alpha > 0.5
    assert (covered != drawn).mean() < 0.01  # the edges' pixels may round either way
    assert quad_coverage(view, "none") is None


def test_registration_counts_only_where_the_quad_covers() -> None:
    from headset.score import metrics as m

    ref = np.zeros((EYE_H, EYE_W, 3), np.float32)
    ref[20:80, 10:30] = 0.8  # a figure cut by the quad's edge at x = 20 ...
    ref[20:80, 60:90] = 0.6
    shown = np.zeros_like(ref)
    shown[20:80, 20:30] = 0.8  # ... the shown frame never had its left part: a hole, not a shift
    shown[20:80, 60:90] = 0.6
    covered = np.zeros((EYE_H, EYE_W), bool)
    covered[:, 20:] = True
    valid = np.ones((EYE_H, EYE_W), bool)
    score, _ = m.score_eye(ref, shown, valid, ppd=None, coverage=covered)
    assert score.reg_px == pytest.approx(0.0, abs=0.1)
    assert score.holes_share == pytest.approx(10 * 60 / (20 * 60 + 30 * 60))
