"""The paper's resampling equals the reference's pandas + scipy procedure (the oracle); plain interpolation
and the gap report."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation, Slerp

from predictor.resample import gap_report, resample_interp, resample_paper
from predictor.traces.loader import load_trace
from predictor.traces.types import Trace


def _pandas_reference(path):
    df = pd.read_csv(path, skipfooter=1, engine="python")
    df["timestamp"] *= 100
    df["timestamp"] -= df["timestamp"].iloc[0]
    df = df.astype(float)
    qs = df.loc[:, ["timestamp", "qx", "qy", "qz", "qw"]].to_numpy()
    pos = df.loc[:, "timestamp":"z"].copy()
    pos["timestamp"] = pd.to_timedelta(pos["timestamp"], unit="ns")
    binned = pos.resample("5ms", on="timestamp").mean().interpolate("linear")
    t = binned.index.to_numpy().astype(float)
    quat = Slerp(qs[:, 0], Rotation.from_quat(qs[:, 1:]))(t).as_quat()
    return t[:12001] / 1e9, binned.to_numpy()[:12001], quat[:12001]


@pytest.mark.parametrize("name", ["3", "8"])
def test_paper_resampling_equals_pandas(hololens_dir, name):
    t, pos, quat = _pandas_reference(hololens_dir / f"{name}.csv")
    ours = resample_paper(load_trace(hololens_dir / f"{name}.csv"))
    assert len(ours) == 12001
    np.testing.assert_allclose(ours.t_s, t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ours.position_m, pos)
    np.testing.assert_array_equal(ours.orientation_xyzw, quat)


def test_interp_resampling_and_gap_report():
    t = np.array([0.0, 0.016, 0.033, 0.2, 0.216])
    pos = np.column_stack([t, np.zeros(5), np.zeros(5)])
    trace = Trace("r", t, pos, np.tile([0, 0, 0, 1.0], (5, 1)))
    even = resample_interp(trace, 0.005)
    assert len(even) == 44
    np.testing.assert_allclose(even.position_m[:, 0], even.t_s)
    report = gap_report(trace, 0.1)
    assert report.gaps == [(0.033, 0.2)]
    assert "1 gap(s) over 100 ms, longest 167.0 ms" in report.describe()
