"""What the predictor fits share: the traces, the two protocols, the look-ahead times, the per-trace cases and the
leave-one-trace-out folds (benchmarks.tune_kalman, benchmarks.fit_kalman_residual, benchmarks.fit_head_frame_linear).

A *case* is one trace in one protocol, as ``vvcast eval`` scores it (docs/evaluation.md): ``online`` feeds the raw,
unevenly spaced samples; ``resampled`` is the paper's 5 ms resampling. Its targets are, per look-ahead time, which
samples' predictions are scored and the true pose they are scored against (predictor.evaluation.evaluate.scored_truth).
Leave-one-trace-out: each trace is scored with what was fitted on the other traces.
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from predictor.evaluation.evaluate import scored_truth
from predictor.resample import resample_paper
from predictor.traces.loader import collect_trace_paths, load_trace
from predictor.traces.types import Trace

#: the protocols every fit scores, in the order their tables print
PROTOCOLS = ("online", "resampled")
#: the look-ahead times the fits score (s): 20-100 ms, as the evaluation's LATs
LATS_S = (0.02, 0.04, 0.06, 0.08, 0.10)
#: the resampled protocol's step (ms), the paper's
PAPER_STEP_MS = 5.0
#: the HoloLens traces, beside the repository (../shared/traces/hololens)
DEFAULT_TRACE_DIR = Path(__file__).resolve().parents[2] / "shared/traces/hololens"


def add_trace_dir_argument(parser: argparse.ArgumentParser) -> None:
    """The optional positional ``TRACE_DIR`` (default :data:`DEFAULT_TRACE_DIR`)."""
    parser.add_argument(
        "trace_dir", nargs="?", default=str(DEFAULT_TRACE_DIR), help=f"directory of *.csv traces ({DEFAULT_TRACE_DIR})"
    )


def load_traces(trace_dir: Path | str) -> list[Trace]:
    """The ``*.csv`` traces of ``trace_dir`` in natural order (1, 2, ..., 10), with the readers' warnings about
    tolerated lines silenced. FileNotFoundError when there are none."""
    paths = collect_trace_paths([Path(trace_dir)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [load_trace(p) for p in paths]


def prepare(trace: Trace, protocol: str) -> Trace:
    """The samples a predictor sees in ``protocol``: the raw trace (online) or the paper's 5 ms resampling."""
    if protocol == "online":
        return trace
    if protocol == "resampled":
        return resample_paper(trace, PAPER_STEP_MS)
    raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")


class Case:
    """One trace in one protocol: the samples (``trace``) and, per LAT of ``lats_s``, ``targets[j] = (k, true
    position (K, 3) m, true orientation (K, 4) quaternion x, y, z, w)``: the samples whose predictions are scored
    and their true poses, as ``vvcast eval`` scores them."""

    def __init__(self, trace: Trace, protocol: str, lats_s: Sequence[float] = LATS_S) -> None:
        self.protocol = protocol
        self.lats_s = tuple(lats_s)
        self.trace = prepare(trace, protocol)
        self.targets = []
        for lat in self.lats_s:
            k, p, q, _ = scored_truth(protocol, self.trace, lat)
            self.targets.append((k, p, q))


def folds(n: int) -> list[tuple[int, np.ndarray]]:
    """Leave-one-trace-out over ``n`` traces: ``(held-out index, indices of the other traces)`` for each trace."""
    return [(i, np.array([j for j in range(n) if j != i])) for i in range(n)]
