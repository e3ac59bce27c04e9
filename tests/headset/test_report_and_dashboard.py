"""Issue 19 against a real server: `vvcast replay --report` writes a page whose table matches its JSON and whose
figures are drawn, `vvcast report` lays that run beside another, and every metric the Grafana dashboard
(docker/grafana/vvcast-dashboard.json) queries is in the server's /metrics after that one short session."""

from __future__ import annotations

import asyncio
import importlib.util
import json
import re
import sys
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from prometheus_client.parser import text_string_to_metric_families
from report_check import assert_figures_drawn, assert_table_matches, figure_images, parse_page
from server_testkit import running_server

from server.cli import main
from server.config import ServerConfig
from server.stream.hwaccel import HardwareInfo

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

REPO_ROOT = Path(__file__).resolve().parents[2]
DASHBOARD = REPO_ROOT / "docker" / "grafana" / "vvcast-dashboard.json"
#: metrics whose series appear only with their first event (labelled, nothing to pre-create): declared is enough
EVENT_ONLY = {"vvcast_quality_changes_total"}
#: what the sessions' quality controller exports (issue 15, server/stream/quality.py); the dashboard shows it, so once
#: the server has the controller these must be in /metrics like every other
QUALITY_METRICS = {
    "vvcast_quality_changes_total",
    "vvcast_stream_scale_bucket",
    "vvcast_stream_fps_bucket",
    "vvcast_stream_bitrate_kbps_bucket",
}
HAS_QUALITY_CONTROLLER = importlib.util.find_spec("server.stream.quality") is not None


@pytest.fixture(scope="module")
def replayed(hololens_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One `vvcast replay --json --report` (3 s of trace 2) against an in-process server, then its /metrics."""
    out = tmp_path_factory.mktemp("replay")

    async def go() -> dict[str, Any]:
        # the hardware as `vvcast serve` exports it (detected there; given here, the tests' app detects nothing)
        hardware = HardwareInfo(gpu=None, render_backend="egl", egl_vendor="mesa", h264_encoder="libx264")
        async with running_server(ServerConfig(), hardware=hardware) as (url, _state):
            cmd = [sys.executable, "-m", "server.cli", "replay", str(hololens_dir / "2.csv"), "--url", url]
            cmd += ["--start", "10", "--duration", "3", "--warmup", "0.5", "--predictor", "kalman", "--quiet"]
            cmd += ["--json", str(out / "run.json"), "--report", str(out / "run.html")]
            proc = await asyncio.create_subprocess_exec(
                *cmd, cwd=REPO_ROOT, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
            )
            stdout, stderr = await asyncio.wait_for(proc.communicate(), 180)
            async with aiohttp.ClientSession() as http:
                async with http.ws_connect(url + "/ws") as ws:  # one refused message: vvcast_bad_input_total
                    await ws.send_str("{not json")
                    await asyncio.wait_for(ws.receive(), 10)
                async with http.get(url + "/metrics") as r:
                    metrics = await r.text()
        return {"rc": proc.returncode, "stderr": stderr.decode(), "metrics": metrics, "dir": out}

    return asyncio.run(go())


def test_replay_report_matches_its_json(replayed: dict[str, Any]) -> None:
    assert replayed["rc"] == 0, replayed["stderr"]
    data = json.loads((replayed["dir"] / "run.json").read_text())
    assert data["summary"]["frames_measured"] > 30, data["summary"]
    # the records carry the pose each frame was rendered from and the error it would have had without prediction
    frame = next(f for f in data["frames"] if f["unpredicted_angle_error_deg"] is not None)
    assert len(frame["pose_position_m"]) == 3 and len(frame["pose_orientation_xyzw"]) == 4
    assert data["summary"]["unpredicted_error"]["angle_deg"]["n"] > 30
    page = parse_page((replayed["dir"] / "run.html").read_text())
    assert_table_matches(
        page,
        [data],
        [
            "fps",
            "m2p_ms.p50",
            "m2p_ms.p95",
            "m2p_split_ms.pose_to_encoder.p50",
            "registration_error.angle_deg.mean",
            "unpredicted_error.angle_deg.mean",
            "ratio.angle",
            "max_gap_ms",
            "bitrate_kbps",
            "predictor",
        ],
    )
    assert_figures_drawn(figure_images(page))


def test_vvcast_report_puts_runs_side_by_side(replayed: dict[str, Any], tmp_path: Path) -> None:
    data = json.loads((replayed["dir"] / "run.json").read_text())
    other = json.loads(json.dumps(data))
    other["summary"]["predictor"] = "baseline"
    other["summary"]["m2p_ms"]["p50"] = data["summary"]["m2p_ms"]["p50"] + 10.0
    (tmp_path / "other.json").write_text(json.dumps(other))
    out = tmp_path / "both.html"
    assert main(["report", str(replayed["dir"] / "run.json"), str(tmp_path / "other.json"), "--out", str(out)]) == 0
    page = parse_page(out.read_text())
    assert_table_matches(page, [data, other], ["m2p_ms.p50", "registration_error.angle_deg.mean"])
    assert "baseline − kalman" in page.headers
    assert 'data-diff="10.0"' in out.read_text() or "+10.0" in out.read_text()
    assert_figures_drawn(figure_images(page))


# ------------------------------------------------------------------------------------------ the dashboard

_GROUPING = re.compile(r"\b(by|without|on|ignoring|group_left|group_right)\s*\([^)]*\)")
_KEYWORDS = {"by", "without", "on", "ignoring", "group_left", "group_right", "offset", "bool", "and", "or", "unless"}


def promql_metric_names(expr: str) -> set[str]:
    """The metric names an expression selects: identifiers left once strings, label matchers, ranges, grouping
    clauses and Grafana variables are taken out, other than function and aggregation names (followed by '(')."""
    s = re.sub(r'"(?:[^"\\]|\\.)*"|\'(?:[^\'\\]|\\.)*\'', "", expr)
    s = re.sub(r"\{[^}]*\}", "", s)
    s = re.sub(r"\[[^\]]*\]", "", s)
    s = _GROUPING.sub("", s)
    s = re.sub(r"\$\{[^}]*\}|\$\w+", "", s)
    names = set()
    for m in re.finditer(r"(?<![\w.])([a-zA-Z_:][a-zA-Z0-9_:]*)(\s*\()?", s):
        if m.group(2) is None and m.group(1) not in _KEYWORDS and m.group(1).lower() not in ("inf", "nan"):
            names.add(m.group(1))
    return names


def test_promql_names() -> None:
    expr = (
        'histogram_quantile(0.95, sum by (le)(rate(vvcast_m2p_seconds_bucket{job="vv", le!="+Inf"}[$__rate_interval])))'
        " / on (instance) group_left(gpu) vvcast_hardware_info * 8 + sum without (reason) (vvcast_x_total offset 5m)"
    )
    assert promql_metric_names(expr) == {"vvcast_m2p_seconds_bucket", "vvcast_hardware_info", "vvcast_x_total"}
    assert promql_metric_names("sum(rate(a_total[1m])) / clamp_min(sum(b), 1) > bool 1e3") == {"a_total", "b"}


def _expressions(node: Any) -> list[str]:
    if isinstance(node, dict):
        found = [node["expr"]] if isinstance(node.get("expr"), str) else []
        return found + [e for v in node.values() for e in _expressions(v)]
    if isinstance(node, list):
        return [e for v in node for e in _expressions(v)]
    return []


def _resolves(name: str, samples: dict[str, str], declared: dict[str, str]) -> bool:
    """Whether ``name`` is a series the exposition has, as Prometheus names them: a histogram's ``_bucket``,
    ``_sum`` and ``_count`` belong to a histogram (or summary), a ``_total`` to a counter, an ``_info`` to an info
    (a gauge in the text format), anything else to a gauge."""
    for suffix, kinds in (
        ("_bucket", {"histogram"}),
        ("_sum", {"histogram", "summary"}),
        ("_count", {"histogram", "summary"}),
    ):
        if name.endswith(suffix) and declared.get(name[: -len(suffix)]) in kinds:
            return name in samples
    if name in samples:
        family_type = samples[name]
        if name.endswith("_total"):
            return family_type == "counter"
        if name.endswith("_info"):  # an Info is a gauge of value 1 in the text format
            return family_type in ("info", "gauge")
        return family_type in ("gauge", "untyped", "unknown")
    return False


def test_every_metric_the_dashboard_queries_is_exported(replayed: dict[str, Any]) -> None:
    dashboard = json.loads(DASHBOARD.read_text())
    exprs = _expressions(dashboard["panels"])
    assert len(exprs) >= 20, exprs
    used = set().union(*(promql_metric_names(e) for e in exprs))
    text = replayed["metrics"]
    samples = {s.name: f.type for f in text_string_to_metric_families(text) for s in f.samples}
    declared = {m.group(1): m.group(2) for m in re.finditer(r"^# TYPE (\S+) (\S+)$", text, re.M)}
    checked = used if HAS_QUALITY_CONTROLLER else used - QUALITY_METRICS
    missing = sorted(n for n in checked if not _resolves(n, samples, declared) and n not in EVENT_ONLY)
    assert not missing, f"the dashboard queries metrics /metrics does not have: {missing}"
    for name in EVENT_ONLY & checked:
        assert declared.get(name) == "counter", f"{name} is not even declared in /metrics"
    # what the issue asks the dashboard to show
    for wanted in (
        "vvcast_sessions_open",
        "vvcast_frames_sent_total",
        "vvcast_m2p_seconds_bucket",
        "vvcast_frames_dropped_total",
        "vvcast_video_sent_bytes_total",
        *QUALITY_METRICS,
    ):
        assert wanted in used, wanted
    # the one session left real numbers: M2P observed, bytes counted, both drop reasons exported
    assert samples and re.search(r"^vvcast_m2p_seconds_count [1-9]", text, re.M)
    assert re.search(r"^vvcast_video_sent_bytes_total [1-9]", text, re.M), "no video bytes counted"
    assert 'vvcast_frames_dropped_total{reason="late"}' in text and 'reason="stale"' in text
    for panel in dashboard["panels"]:
        assert panel["datasource"]["uid"] == "${datasource}" and panel["targets"], panel["title"]
