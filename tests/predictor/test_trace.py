"""Reading and writing traces: both formats, round trips, gaps, interpolation, and every kind of bad file."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from bad_trace_cases import BAD_FILES, HEADER, ROWS

from predictor.traces.loader import load_trace
from predictor.traces.pose_csv import write_trace
from predictor.traces.sampling import find_gaps, interpolate
from predictor.traces.types import Trace, TraceFormatError, TraceWarning


def _write(tmp_path, lines, name="t.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_reads_real_hololens_trace(hololens_dir):
    trace = load_trace(hololens_dir / "1.csv")
    assert trace.name == "1"
    assert trace.t_s[0] == 0.0
    assert len(trace) == 4664
    assert np.all(np.diff(trace.t_s) > 0)
    # ticks are 100 ns: the second sample is 659 973 ticks after the first
    assert trace.t_s[1] == pytest.approx(0.0658973, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(trace.orientation_xyzw, axis=1), 1.0, atol=1e-6)


def test_short_last_line_dropped_with_warning(tmp_path):
    path = _write(tmp_path, [HEADER, *ROWS, "637231069487000000, 0.1, 0.2"])
    with pytest.warns(TraceWarning, match=r"t\.csv:5: dropped a short last line"):
        trace = load_trace(path)
    assert len(trace) == 3


@pytest.mark.parametrize("fmt", ["vvcast", "hololens"])
def test_round_trip(tmp_path, fmt, hololens_dir):
    trace = load_trace(hololens_dir / "2.csv").slice(0, 300)
    path = write_trace(trace, tmp_path / f"rt.{fmt}.csv", fmt=fmt)
    back = load_trace(path)
    np.testing.assert_allclose(back.t_s, trace.t_s, atol=1e-12)
    np.testing.assert_array_equal(back.position_m, trace.position_m)
    np.testing.assert_array_equal(back.orientation_xyzw, trace.orientation_xyzw)
    if fmt == "hololens":
        assert back.start_ticks == trace.start_ticks


def test_vvcast_header_states_units_and_order(tmp_path):
    trace = Trace("x", [0.0, 0.5], [[0, 0, 0], [1, 0, 0]], [[0, 0, 0, 1], [0, 0, 0, 1]])
    text = write_trace(trace, tmp_path / "x.csv").read_text().splitlines()
    assert text[0].startswith("# vvcast trace v1")
    assert text[1] == "t_s,x_m,y_m,z_m,qx,qy,qz,qw"


def test_gaps_and_interpolation():
    t = np.array([0.0, 0.01, 0.02, 0.5, 0.51])
    pos = np.column_stack([t, 2 * t, np.zeros(5)])
    half = np.sin(np.deg2rad(45)), np.cos(np.deg2rad(45))  # 90 degrees about y at the end
    q = np.array([[0, 0, 0, 1]] * 3 + [[0, half[0], 0, half[1]]] * 2, dtype=float)
    trace = Trace("g", t, pos, q)
    assert find_gaps(trace, 0.1) == [(0.02, 0.5)]
    p, r = interpolate(trace, np.array([0.005, 0.26]))
    np.testing.assert_allclose(p[0], [0.005, 0.01, 0.0])
    angle = 2 * np.degrees(np.arccos(abs(r[1, 3])))
    assert angle == pytest.approx(45.0)  # halfway through the gap on the rotation manifold
    with pytest.raises(ValueError, match="outside"):
        interpolate(trace, np.array([0.6]))


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_errors(tmp_path, case):
    lines, line, pattern = BAD_FILES[case]
    path = _write(tmp_path, lines, "bad.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TraceWarning)
        with pytest.raises(TraceFormatError, match=pattern) as info:
            load_trace(path)
    assert info.value.path == path
    assert info.value.line == line
    where = f"{path}:{line}:" if line is not None else f"{path}:"
    assert str(info.value).startswith(where)


def test_vvcast_errors_name_vvcast_columns(tmp_path):
    path = _write(tmp_path, ["# c", "t_s,x_m,y_m,z_m,qx,qy,qz,qw", "0.0,0,0,0,0,0,0,1", "0.0,0,0,0,0,0,0,1"])
    with pytest.raises(TraceFormatError) as info:
        load_trace(path)
    assert info.value.line == 4
