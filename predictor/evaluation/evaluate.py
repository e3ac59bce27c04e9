"""Offline evaluation of predictors on recorded traces, by one of two protocols (docs/evaluation.md).

- ``resampled`` (the paper's): each trace is resampled with the paper's exact procedure to ``step_ms`` and its first
  ``n_samples`` kept; the prediction made at sample ``k`` for ``LAT`` is scored against sample ``k + LAT/step``.
- ``online``: the raw, unevenly spaced samples are fed one by one; at each sample time ``t_k`` the predictor
  predicts ``t_k + LAT`` and is scored against the raw trace interpolated there (linear / SLERP). Targets that fall
  in a gap longer than ``gap_s`` (100 ms) are skipped and counted; targets after the last sample are not scored.

A predictor class may offer batch methods that give the same numbers as feeding it sample by sample (tests check
this): ``predict_trace_lats(trace, lats_s)`` or ``predict_trace(trace, lat_s)``, each returning, per LAT,
``(position_m (N, 3), quaternion_xyzw (N, 4))`` for the predictions made at each sample (NaN rows: no prediction).
Otherwise the evaluation calls ``update`` and ``predict`` per sample.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from predictor.evaluation.metrics import METRICS, angle_error_deg, position_error_m, summarise
from predictor.registry import make_predictor
from predictor.resample import resample_paper
from predictor.traces.loader import load_trace, load_traces
from predictor.traces.sampling import interpolate
from predictor.traces.types import Trace

PROTOCOLS = ("resampled", "online")
#: the paper's AutoReg training trace (its config.toml: train_trace = "3.csv")
PAPER_AUTOREG_TRAIN = "3"
GAP_S = 0.1


@dataclass
class RunErrors:
    """Every scored error of one method on one trace at one look-ahead time.

    Attributes:
        pos_err_m: position errors, metres. ang_err_deg: angular errors, degrees (by the result's metric).
        skipped: targets not scored because they fell in a gap (online protocol; 0 for resampled).
    """

    method: str
    trace: str
    lat_ms: int
    pos_err_m: np.ndarray
    ang_err_deg: np.ndarray
    skipped: int = 0


@dataclass
class EvalResult:
    """What :func:`evaluate` computed. ``rows`` are results.csv's rows (one dict per method, trace and LAT)."""

    protocol: str
    metric: str
    methods: list[str]
    lat_ms: list[int]
    traces: dict[str, Trace]
    prepared: dict[str, Trace]
    errors: list[RunErrors] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    autoreg_trained_on: str | None = None


def _options(method: str, protocol: str, step_ms: float, autoreg_model: Any) -> dict[str, Any]:
    if method == "kalman-paper":
        return {"dt_s": step_ms / 1e3 if protocol == "resampled" else None}
    if method == "autoreg":
        return {"model": autoreg_model}
    return {}


def _predict_all(predictor: Any, trace: Trace, lats_s: Sequence[float]) -> list[tuple[np.ndarray, np.ndarray]]:
    if hasattr(predictor, "predict_trace_lats"):
        return list(predictor.predict_trace_lats(trace, list(lats_s)))
    if hasattr(predictor, "predict_trace"):
        return [predictor.predict_trace(trace, lat) for lat in lats_s]
    n = len(trace)
    pos = np.empty((len(lats_s), n, 3))
    quat = np.empty((len(lats_s), n, 4))
    predictor.reset()
    for k in range(n):
        t = float(trace.t_s[k])
        predictor.update(t, trace.position_m[k], trace.orientation_xyzw[k])
        for j, lat in enumerate(lats_s):
            pose = predictor.predict(t + lat)
            pos[j, k] = pose.position_m
            quat[j, k] = pose.orientation_xyzw
    return [(pos[j], quat[j]) for j in range(len(lats_s))]


def online_targets(trace: Trace, lat_s: float, gap_s: float = GAP_S) -> tuple[np.ndarray, np.ndarray, int]:
    """For predictions made at each sample of a raw trace: which are scored (bool (N,)), their target times, and
    how many were skipped because the target fell in a gap longer than ``gap_s``."""
    t = trace.t_s
    target = t + lat_s
    inside = target <= t[-1]
    i = np.clip(np.searchsorted(t, target, side="right") - 1, 0, len(t) - 2)
    at_sample = (t[i] == target) | (t[i + 1] == target)
    in_gap = inside & ~at_sample & ((t[i + 1] - t[i]) > gap_s)
    return inside & ~in_gap, target, int(np.count_nonzero(in_gap))


def scored_truth(
    protocol: str, trace: Trace, lat_s: float, step_s: float = 0.005, gap_s: float = GAP_S
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The ground truth for the predictions made at the samples of ``trace``, ``lat_s`` seconds ahead.

    Returns ``(k, true_pos_m (K,3), true_q_xyzw (K,4), skipped)``: the indices of the samples whose prediction is
    scored, their true poses, and how many targets were skipped in gaps. ``resampled``: sample k is scored against
    sample ``k + round(lat_s / step_s)`` of the same (resampled) trace. ``online``: against the raw trace
    interpolated at ``t_k + lat_s`` (linear / SLERP), skipping targets past the end or in a gap over ``gap_s``.
    """
    if protocol == "resampled":
        n_ahead = int(round(lat_s / step_s))
        k = np.arange(max(len(trace) - n_ahead, 0))
        return k, trace.position_m[k + n_ahead], trace.orientation_xyzw[k + n_ahead], 0
    scored, target, skipped = online_targets(trace, lat_s, gap_s)
    k = np.flatnonzero(scored)
    true_pos, true_q = interpolate(trace, target[k])
    return k, true_pos, true_q, skipped


def _score(
    protocol: str,
    trace: Trace,
    lat_ms: int,
    step_ms: float,
    pred: tuple[np.ndarray, np.ndarray],
    metric: str,
    gap_s: float,
) -> tuple[np.ndarray, np.ndarray, int]:
    pos, quat = pred
    k, true_pos, true_q, skipped = scored_truth(protocol, trace, lat_ms / 1e3, step_ms / 1e3, gap_s)
    finite = np.isfinite(pos[k]).all(axis=1) & np.isfinite(quat[k]).all(axis=1)
    k, true_pos, true_q = k[finite], true_pos[finite], true_q[finite]
    return position_error_m(true_pos, pos[k]), angle_error_deg(true_q, quat[k], metric), skipped


def _autoreg_training(traces: dict[str, Trace], autoreg_train: Path | str | Trace | None) -> Trace:
    if isinstance(autoreg_train, Trace):
        return autoreg_train
    if autoreg_train is None:
        if PAPER_AUTOREG_TRAIN in traces:
            return traces[PAPER_AUTOREG_TRAIN]
        first = next(iter(traces.values()))
        warnings.warn(
            f"autoreg: no trace named {PAPER_AUTOREG_TRAIN!r} (the paper's training trace); fitting on "
            f"{first.name!r} instead (choose with --autoreg-train)",
            stacklevel=3,
        )
        return first
    if str(autoreg_train) in traces:
        return traces[str(autoreg_train)]
    return load_trace(autoreg_train)


def evaluate(
    paths_or_traces: Iterable[Path | str | Trace],
    methods: Sequence[str],
    lat_ms: Sequence[int],
    metric: str = "geodesic",
    protocol: str = "resampled",
    step_ms: float = 5,
    n_samples: int | None = 12001,
    progress: bool = True,
    autoreg_train: Path | str | Trace | None = None,
    gap_s: float = GAP_S,
    trace_format: str = "auto",
    scene_settings: Path | str | None = None,
    method_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> EvalResult:
    """Evaluate ``methods`` on traces (files, directories of ``*.csv``, or :class:`Trace` objects).

    Args:
        lat_ms: look-ahead times in milliseconds (whole multiples of ``step_ms`` for the resampled protocol).
        metric: ``geodesic`` or ``paper`` (see predictor.evaluation.metrics).
        protocol: ``resampled`` (the paper's) or ``online``.
        step_ms, n_samples: the paper procedure's step and length (also how autoreg's training trace is prepared).
        progress: show a tqdm progress bar on stderr when stderr is a terminal.
        autoreg_train: autoreg's training trace: a trace name among the inputs, a file, or a Trace. Default: the
            trace named ``3`` (the paper's choice) if present, else the first trace (with a warning).
        gap_s: online protocol: targets in a gap longer than this are skipped.
        trace_format, scene_settings: how trace files are read (:func:`predictor.traces.loader.load_trace`'s ``fmt``:
            ``auto`` detects each file's format from its header; ``scene_settings``: an EyeNavGS dataset's
            ``scene_setting.csv``, found beside the recordings by default).
        method_options: per method, keyword arguments for its predictor beyond the protocol's (for example
            ``{"kalman": {"params": KalmanParams(...)}}``: other parameters than the defaults).
    """
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")
    lats = [int(x) for x in lat_ms]
    if protocol == "resampled":
        bad = [x for x in lats if abs(x / step_ms - round(x / step_ms)) > 1e-9 or x <= 0]
        if bad:
            raise ValueError(f"look-ahead times {bad} ms are not positive whole multiples of the {step_ms:g} ms step")
    traces = load_traces(paths_or_traces, trace_format, scene_settings)
    if not traces:
        raise ValueError("no traces to evaluate")
    if protocol == "resampled":
        prepared = {name: resample_paper(tr, step_ms, n_samples) for name, tr in traces.items()}
    else:
        prepared = dict(traces)
    result = EvalResult(protocol, metric, list(methods), lats, traces, prepared)

    autoreg_model = None
    if "autoreg" in methods:
        from predictor.autoreg import fit_autoreg

        train = _autoreg_training(traces, autoreg_train)
        autoreg_model = fit_autoreg(resample_paper(train, step_ms, n_samples))
        result.autoreg_trained_on = train.name

    from tqdm import tqdm

    runs = [(m, name) for m in methods for name in prepared]
    lats_s = [x / 1e3 for x in lats]
    for method, name in tqdm(runs, desc="vvcast eval", unit="run", disable=None if progress else True):
        trace = prepared[name]
        options = {**_options(method, protocol, step_ms, autoreg_model), **(method_options or {}).get(method, {})}
        predictor = make_predictor(method, **options)
        predictions = _predict_all(predictor, trace, lats_s)
        for lat, pred in zip(lats, predictions, strict=True):
            pos_err, ang_err, skipped = _score(protocol, trace, lat, step_ms, pred, metric, gap_s)
            result.errors.append(RunErrors(method, name, lat, pos_err, ang_err, skipped))
            row = {"method": method, "trace": name, "lat_ms": lat, **summarise(pos_err, ang_err)}
            result.rows.append(row)
    return result


def summary_rows(result: EvalResult) -> list[dict[str, Any]]:
    """Mean over traces per method and LAT of every results.csv column (plus trace and skipped counts)."""
    out = []
    for method in result.methods:
        for lat in result.lat_ms:
            rows = [r for r in result.rows if r["method"] == method and r["lat_ms"] == lat]
            errs = [e for e in result.errors if e.method == method and e.lat_ms == lat]
            row: dict[str, Any] = {"method": method, "lat_ms": lat, "n_traces": len(rows)}
            for col in rows[0]:
                if col not in ("method", "trace", "lat_ms"):
                    row[col] = float(np.mean([r[col] for r in rows]))
            row["n_scored"] = int(sum(len(e.pos_err_m) for e in errs))
            row["n_skipped_gap"] = int(sum(e.skipped for e in errs))
            out.append(row)
    return out
