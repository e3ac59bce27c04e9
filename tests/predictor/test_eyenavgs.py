"""The EyeNavGS reader (predictor/traces/eyenavgs.py): pairing of the eye rows, scale, gravity, timestamps, the frame
convention, detection by load_trace, directories of scene folders, and every kind of bad file; then the real
recordings in ../shared/traces/eyenavgs."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from eyenavgs_files import HEADER, IPD_M, SETTINGS, eye_rows, simple_rows, write_dataset
from scipy.spatial.transform import Rotation

from predictor.quaternion import rotate
from predictor.traces.eyenavgs import load_eyenavgs, read_eyenavgs_frames
from predictor.traces.eyenavgs_scenes import find_scene_settings, read_scene_settings, scene_settings_candidates
from predictor.traces.loader import collect_trace_paths, load_trace, load_traces
from predictor.traces.types import TraceFormatError, TraceWarning

UP = np.array([0.0, 1.0, 0.0])
FORWARD = np.array([0.0, 0.0, 1.0])  # vvcast (Unity): the viewer looks down +z
RIGHT = np.array([1.0, 0.0, 0.0])


def _one(tmp_path, rows, name="level/user1", settings=SETTINGS):
    root = write_dataset(tmp_path / "ds", {name: rows}, settings)
    scene, user = name.split("/")
    return root / scene / f"{user}_{scene}.csv"


# ---------------------------------------------------------------------------------------------- synthetic files
def test_pairs_the_eye_rows_and_takes_the_centre_eye(tmp_path):
    t = [0, 14, 28, 42]
    head = np.array([[0.1, 1.6, 0.5], [0.2, 1.61, 0.4], [0.3, 1.62, 0.3], [0.4, 1.6, 0.2]])
    quat = Rotation.from_euler("yx", [[10, 5], [20, 0], [30, -5], [40, 0]], degrees=True).as_quat()
    path = _one(tmp_path, eye_rows(t, head, quat, decimals=None))
    frames = read_eyenavgs_frames(path)
    assert len(frames.t_ms) == 4
    np.testing.assert_array_equal(frames.line, [2, 4, 6, 8])  # each frame's left eye row
    np.testing.assert_allclose(np.linalg.norm(frames.right - frames.left, axis=1), IPD_M, atol=1e-12)
    trace = load_trace(path)
    assert len(trace) == 4
    # the centre eye, mirrored into vvcast's frame (z negated)
    np.testing.assert_allclose(trace.position_m, head * [1, 1, -1], atol=1e-12)


def test_divides_positions_by_the_scene_scale(tmp_path):
    t = [0, 14, 28]
    head_m = np.array([[0.1, 1.6, 0.5], [0.2, 1.6, 0.5], [0.3, 1.6, 0.5]])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    scale = 0.8
    settings = SETTINGS + 'scaled,"0, 0, 0, 1",0.8,"0,0,0"\n'
    path = _one(tmp_path, eye_rows(t, head_m * scale, quat, scale=scale, decimals=None), "scaled/u", settings)
    trace = load_trace(path)
    np.testing.assert_allclose(trace.position_m, head_m * [1, 1, -1], atol=1e-12)
    frames = read_eyenavgs_frames(path)
    ipd_m = np.linalg.norm(frames.right - frames.left, axis=1) / scale
    np.testing.assert_allclose(ipd_m, IPD_M, atol=1e-12)


@pytest.mark.parametrize("decimals", [None, 3])
def test_a_tilted_scene_comes_back_level(tmp_path, decimals):
    """The scene 'tilted' is 20 deg off gravity about x (scene_setting.csv's Quaternion); heads that are level in
    the real world, recorded in that scene's frame, come back with +y up."""
    n = 36
    yaw = np.linspace(-170, 170, n)
    true = Rotation.from_euler("y", yaw[:, None], degrees=True)  # level heads, turning round
    true_pos = np.column_stack([np.linspace(0, 2, n), np.full(n, 1.6), np.linspace(1, -1, n)])
    g = Rotation.from_quat([-0.1736482, 0.0, 0.0, 0.9848078])
    scale = 2.0
    raw_q = (g.inv() * true).as_quat()
    raw_head = g.inv().apply(true_pos) * scale
    path = _one(tmp_path, eye_rows(list(range(0, 14 * n, 14)), raw_head, raw_q, scale, decimals=decimals), "tilted/u")
    trace = load_trace(path)
    up = rotate(trace.orientation_xyzw, UP)
    tilt_deg = np.degrees(np.arccos(np.clip(up @ UP, -1, 1)))
    assert tilt_deg.max() < (1e-6 if decimals is None else 0.3)
    height = trace.position_m[:, 1]
    np.testing.assert_allclose(height, 1.6, atol=1e-9 if decimals is None else 2e-3)
    # without the scene's Quaternion the same heads would be 20 deg off
    unaligned = rotate(raw_q, UP)
    assert np.degrees(np.arccos(unaligned @ UP)).min() == pytest.approx(20.0, abs=0.01)


def test_timestamps_are_the_left_eye_rows_milliseconds_in_seconds(tmp_path):
    t = [0, 14, 27, 41, 55]
    head = np.tile([0.0, 1.6, 0.0], (5, 1))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (5, 1))
    path = _one(tmp_path, eye_rows(t, head, quat, right_delay_ms=6))
    trace = load_trace(path)
    np.testing.assert_array_equal(trace.t_s, np.array(t) / 1000.0)
    assert read_eyenavgs_frames(path).right_t_ms.tolist() == [6, 20, 33, 47, 61]


def test_frame_convention_right_handed_minus_z_forward_to_unity(tmp_path):
    """The recordings are right-handed, viewer looking down -z, right eye at +x (checked on the real data below);
    vvcast's frame is Unity's (+z forward, docs/conventions.md): z is mirrored, as for WebXR poses."""
    t = [0, 14, 28]
    head = np.array([[0.1, 1.6, 0.5]] * 3)
    file_rot = Rotation.from_euler("y", [[0.0], [30.0], [-45.0]], degrees=True)  # right-handed: +30 turns left
    path = _one(tmp_path, eye_rows(t, head, file_rot.as_quat(), decimals=None))
    trace = load_trace(path)
    mirror = np.array([1.0, 1.0, -1.0])
    # the viewing direction: -z of the file's head frame, +z of vvcast's, the same direction in the world
    file_forward = file_rot.apply([0.0, 0.0, -1.0])
    np.testing.assert_allclose(rotate(trace.orientation_xyzw, FORWARD), file_forward * mirror, atol=1e-12)
    assert trace.orientation_xyzw[0] == pytest.approx([0, 0, 0, 1])  # identity: looking down +z in vvcast
    # turning left is a negative yaw in Unity (docs/conventions.md): the file's +30 deg comes back as -30 deg
    yaw = Rotation.from_quat(trace.orientation_xyzw).as_euler("yxz", degrees=True)[:, 0]
    np.testing.assert_allclose(yaw, [0.0, -30.0, 45.0], atol=1e-9)
    # the right eye is at +x of the head frame in both
    frames = read_eyenavgs_frames(path)
    ear = (frames.right - frames.left) * mirror
    np.testing.assert_allclose(rotate(trace.orientation_xyzw, RIGHT) * IPD_M, ear, atol=1e-12)
    np.testing.assert_allclose(trace.position_m[0], [0.1, 1.6, -0.5], atol=1e-12)


def test_load_trace_detects_the_format_and_format_option(tmp_path):
    path = _one(tmp_path, simple_rows())
    assert load_trace(path).name == "level/user1"
    assert load_trace(path, fmt="eyenavgs").name == "level/user1"
    with pytest.raises(TraceFormatError, match=r"expected a hololens header line \(--format hololens\), found a "):
        load_trace(path, fmt="hololens")
    holo = tmp_path / "h.csv"
    holo.write_text("timestamp,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n100000,0,0,0,0,0,0,1\n")
    with pytest.raises(TraceFormatError, match=r"h\.csv:1: expected a eyenavgs header line"):
        load_trace(holo, fmt="eyenavgs")
    with pytest.raises(ValueError, match="unknown trace format"):
        load_trace(path, fmt="quest")


def test_scene_settings_found_beside_the_scene_folder_or_its_parent_or_given(tmp_path):
    # the dataset's own layout: scene_setting.csv beside dataset/, the recordings in dataset/SCENE/
    root = write_dataset(tmp_path / "repo" / "dataset", {"level/user1": simple_rows()}, settings=None)
    (tmp_path / "repo" / "scene_setting.csv").write_text(SETTINGS)
    path = root / "level" / "user1_level.csv"
    assert find_scene_settings(path) == (tmp_path / "repo" / "scene_setting.csv").resolve()
    assert len(load_trace(path)) == 4
    # given explicitly (any name, anywhere)
    elsewhere = tmp_path / "mine.csv"
    elsewhere.write_text(SETTINGS.replace("level,", "other,"))
    with pytest.raises(TraceFormatError, match="unknown scene"):
        load_trace(path, scene_settings=elsewhere)
    assert load_eyenavgs(path, scene_settings=elsewhere, scene="other").name == "other/user1_level"


def test_missing_scene_settings_names_where_it_looked(tmp_path):
    path = _one(tmp_path, simple_rows(), settings=None)
    with pytest.raises(TraceFormatError) as info:
        load_trace(path)
    message = str(info.value)
    assert "no scene_setting.csv found" in message and "--scene-settings" in message
    for candidate in scene_settings_candidates(path):
        assert str(candidate) in message


def test_unknown_scene(tmp_path):
    path = _one(tmp_path, simple_rows(), "nowhere/user1")
    with pytest.raises(
        TraceFormatError,
        match=r"user1_nowhere\.csv: unknown scene: neither the folder name 'nowhere' nor the file name's suffix "
        r"'nowhere' is a Scene_Name in .*scene_setting\.csv \(known: berlin, level, tilted\)",
    ):
        load_trace(path)


def test_folder_and_file_name_disagree(tmp_path):
    root = write_dataset(tmp_path / "ds", {"level/user1": simple_rows()})
    (root / "level" / "user1_level.csv").rename(root / "level" / "user1_tilted.csv")
    with pytest.raises(TraceFormatError, match=r"the folder says scene 'level' but the file name says 'tilted'"):
        load_trace(root / "level" / "user1_tilted.csv")


ROWS = simple_rows(4)  # 8 rows: lines 2-9 of the file
BAD = {
    "unpaired: right eye row missing": (
        ROWS[:3] + ROWS[4:],
        4,
        r"unpaired eye rows: this left eye row \(ViewIndex 0\) ",
    ),
    "unpaired: left eye row missing": (
        ROWS[:2] + ROWS[3:],
        4,
        r"unpaired eye rows: this right eye row \(ViewIndex 1\)",
    ),
    "starts with a right eye row": (ROWS[1:7], 2, r"right eye row .* it is the first row"),
    "bad number": ([*ROWS[:4], ROWS[4].replace(",1.6,", ",1.6x,", 1), *ROWS[5:]], 6, r"column 'PositionY': expected a"),
    "not finite": ([*ROWS[:4], ROWS[4].replace(",1.6,", ",nan,", 1), *ROWS[5:]], 6, r"found 'nan'"),
    "bad ViewIndex": ([*ROWS[:2], "2" + ROWS[2][1:], *ROWS[3:]], 4, r"column 'ViewIndex': expected 0 or 1, found '2'"),
    "time goes back": (
        [*ROWS[:4], re.sub(r",\d+$", ",5", ROWS[4]), *ROWS[5:]],
        6,
        r"Timestamp 5 ms is before the previous row's 18 ms",
    ),
    "the eyes disagree": (
        [*ROWS[:3], re.sub(r"^1,((?:[^,]*,){10})[^,]*,", r"1,\g<1>0.5,", ROWS[3]), *ROWS[4:]],
        5,
        r"this right eye row's head quaternion differs from its left eye row's \(line 4\)",
    ),
    "quaternion norm": (
        [re.sub(r"^(\d,(?:[^,]*,){10})[^,]*,", r"\g<1>0.9,", r) for r in ROWS[:2]] + ROWS[2:],
        2,
        r"quaternion \(QuaternionX\.\.W\) has norm 0\.9",
    ),
    "one frame": (ROWS[:2], None, r"expected at least 2 frames"),
    "short middle line": ([*ROWS[:3], "1,0.1,0.2", *ROWS[4:]], 5, r"expected 20 columns, found 3"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_files_name_file_and_line(tmp_path, case):
    rows, line, pattern = BAD[case]
    path = _one(tmp_path, rows)
    with pytest.raises(TraceFormatError) as info:
        load_trace(path)
    assert info.value.path == path
    assert info.value.line == line, str(info.value)
    assert re.search(pattern, str(info.value)), str(info.value)
    assert str(info.value).startswith(f"{path}:{line}: " if line else f"{path}: ")


def test_missing_column(tmp_path):
    path = _one(tmp_path, [])
    path.write_text(HEADER.replace("Timestamp", "Time") + "\n" + "\n".join(r for r in ROWS) + "\n")
    with pytest.raises(TraceFormatError, match=r":1: expected a header line"):
        load_trace(path)  # no Timestamp: not recognised as EyeNavGS
    with pytest.raises(TraceFormatError, match=r":1: missing column 'Timestamp' in the eyenavgs header"):
        read_eyenavgs_frames(path)


def test_tolerated_oddities_are_dropped_with_a_warning(tmp_path):
    # a last frame with only its left eye (two of the real recordings end so)
    path = _one(tmp_path, ROWS + [simple_rows(5)[8]])
    with pytest.warns(TraceWarning, match=r":10: dropped the last frame: it has only its left eye row"):
        assert len(load_trace(path)) == 4
    # a frame with the previous frame's time
    t = [0, 14, 14, 28]
    rows = eye_rows(t, np.tile([0.0, 1.6, 0.0], (4, 1)), np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)), right_delay_ms=0)
    path = _one(tmp_path, rows, "level/user2")
    with pytest.warns(TraceWarning, match=r":6: dropped 1 frame with the previous frame's Timestamp"):
        assert load_trace(path).t_s.tolist() == [0.0, 0.014, 0.028]
    # a short last line
    path = _one(tmp_path, ROWS + ["0,-0.942,0.698"], "level/user3")
    with pytest.warns(TraceWarning, match=r":10: dropped a short last line"):
        assert len(load_trace(path)) == 4


@pytest.mark.parametrize(
    "line, message",
    [
        ('level,"0, 0, 1",1,"0,0,0"', r":2: column 'Quaternion': expected 4 numbers"),
        ('level,"0, 0, 0, 1",-1,"0,0,0"', r":2: column 'Scale': expected a finite number > 0, found '-1'"),
        ('level,"0, 0, 0, 2",1,"0,0,0"', r":2: scene 'level': quaternion has norm 2"),
        ('level,"0, 0, 0, 1",1', r":2: expected 4 columns, found 3"),
    ],
)
def test_bad_scene_settings(tmp_path, line, message):
    settings = tmp_path / "scene_setting.csv"
    settings.write_text("Scene_Name,Quaternion,Scale,Initial_Position\n" + line + "\n")
    with pytest.raises(TraceFormatError, match=message):
        read_scene_settings(settings)


def test_a_directory_of_scene_folders_is_one_set_with_unique_names(tmp_path):
    root = write_dataset(
        tmp_path / "ds",
        {"level/user1": simple_rows(), "tilted/user1": simple_rows(), "level/user10": simple_rows()},
    )
    paths = collect_trace_paths([root])
    assert [p.relative_to(root).as_posix() for p in paths] == [
        "level/user1_level.csv",
        "level/user10_level.csv",
        "tilted/user1_tilted.csv",
    ]
    assert list(load_traces([root])) == ["level/user1", "level/user10", "tilted/user1"]
    assert list(load_traces([root / "tilted"])) == ["tilted/user1"]


# ---------------------------------------------------------------------------------------------- the real files
@pytest.fixture(scope="module")
def real(eyenavgs_dir):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traces = load_traces([eyenavgs_dir])
    return traces, [str(w.message) for w in caught]


def test_real_recordings_load_as_one_set(real, eyenavgs_dir):
    traces, caught = real
    assert len(traces) == 33
    assert {n.split("/")[0] for n in traces} == {"berlin", "room", "truck"}
    assert all(re.fullmatch(r"(berlin|room|truck)/user1(0[1-9]|1[01])", n) for n in traces)
    # the only oddity in the 33 files: two recordings end with a frame's left eye row alone
    assert len(caught) == 2 and all("dropped the last frame: it has only its left eye row" in m for m in caught)
    assert {m.split(":")[0].rsplit("/", 1)[-1] for m in caught} == {"user104_truck.csv", "user105_truck.csv"}
    for trace in traces.values():
        steps = np.diff(trace.t_s)
        assert trace.t_s[0] == 0.0 and steps.min() > 0.0
        # 72 Hz (14 ms) or, in 5 of the berlin recordings, mostly 36 Hz (28 ms)
        assert round(float(np.median(steps)), 3) in (0.014, 0.027, 0.028)
        np.testing.assert_allclose(np.linalg.norm(trace.orientation_xyzw, axis=1), 1.0, atol=1e-12)


def test_real_recordings_are_gravity_aligned(real):
    traces, _ = real
    for scene in ("berlin", "room", "truck"):
        ups = np.vstack([rotate(t.orientation_xyzw, UP) for n, t in traces.items() if n.startswith(scene)])
        mean_up = ups.mean(axis=0) / np.linalg.norm(ups.mean(axis=0))
        assert np.degrees(np.arccos(mean_up @ UP)) < 5.0, scene  # 1.8, 4.6, 0.4 deg measured
        ears = np.concatenate(
            [rotate(t.orientation_xyzw, RIGHT)[:, 1] for n, t in traces.items() if n.startswith(scene)]
        )
        assert abs(np.degrees(np.arcsin(ears.mean()))) < 2.0, scene  # the ear-to-ear axis is level on average


def test_real_room_scene_is_tilted_without_its_quaternion(eyenavgs_dir):
    path = eyenavgs_dir / "room" / "user103_room.csv"
    raw_up = rotate(read_eyenavgs_frames(path).quaternion_xyzw, UP).mean(axis=0)
    assert np.degrees(np.arccos(raw_up[1] / np.linalg.norm(raw_up))) > 20.0  # 27 deg: the scene's 27 deg tilt


def test_real_recordings_look_down_plus_z_and_scale_gives_a_human_ipd(real, eyenavgs_dir):
    """People walk the way they look: the head's +z in vvcast's frame (the recordings' -z); and the eyes are
    about 63 mm apart in every scene once divided by its Scale (0.8, 2, 0.76)."""
    traces, _ = real
    scales = read_scene_settings(eyenavgs_dir / "scene_setting.csv")
    for name, trace in traces.items():
        t, p = trace.t_s, trace.position_m
        k = np.searchsorted(t, t + 0.25)
        i = np.flatnonzero(k < len(t))
        v = (p[k[i]] - p[i]) / (t[k[i]] - t[i])[:, None]
        v[:, 1] = 0.0
        speed = np.linalg.norm(v, axis=1)
        walking = speed > 0.3
        forward = rotate(trace.orientation_xyzw[i], FORWARD)
        forward[:, 1] = 0.0
        forward /= np.linalg.norm(forward, axis=1, keepdims=True)
        cos = np.sum(v[walking] * forward[walking], axis=1) / speed[walking]
        assert np.median(cos) > 0.2, name  # 0.27-0.93 measured; -0.27..-0.93 with the file's +z
        scene = name.split("/")[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the two recordings that end with a lone left eye row
            frames = read_eyenavgs_frames(trace.source)
        ipd = np.median(np.linalg.norm(frames.right - frames.left, axis=1)) / scales[scene].scale
        assert 0.055 < ipd < 0.072, name  # 62.3 mm in all three scenes


# ---------------------------------------------------------------------------------------------- vvcast eval
def _eval(args, out):
    from server.cli import main

    return main(
        [
            "eval",
            *args,
            "--predictor",
            "cv",
            "--lat-ms",
            "20",
            "--protocol",
            "online",
            "--out",
            str(out),
            "--no-figures",
            "--quiet",
        ]
    )


def test_vvcast_eval_reads_a_dataset_of_scene_folders(tmp_path, capsys):
    root = write_dataset(tmp_path / "ds", {"level/user1": simple_rows(20), "tilted/user1": simple_rows(20)})
    assert _eval([str(root)], tmp_path / "out") == 0
    rows = (tmp_path / "out" / "results.csv").read_text().splitlines()[1:]
    assert [r.split(",")[1] for r in rows] == ["level/user1", "tilted/user1"]
    # the settings elsewhere, given with --scene-settings; --format eyenavgs
    moved = tmp_path / "settings.csv"
    (root / "scene_setting.csv").rename(moved)
    assert _eval([str(root), "--scene-settings", str(moved), "--format", "eyenavgs"], tmp_path / "out2") == 0
    # without it: one line, exit status 2
    capsys.readouterr()
    assert _eval([str(root)], tmp_path / "out3") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vvcast eval: error: ") and "no scene_setting.csv found" in err[0]
    assert _eval([str(root), "--scene-settings", str(moved), "--format", "hololens"], tmp_path / "out4") == 2
    assert "expected a hololens header line (--format hololens)" in capsys.readouterr().err


def test_trace_options_for_other_commands(tmp_path):
    import argparse

    from predictor.traces import formats
    from predictor.traces.options import TRACE_FORMATS, add_trace_format_arguments, load_trace_from_args

    assert TRACE_FORMATS == formats.TRACE_FORMATS == ("auto", "hololens", "vvcast", "eyenavgs")
    root = write_dataset(tmp_path / "ds", {"level/user1": simple_rows()})
    moved = tmp_path / "settings.csv"
    (root / "scene_setting.csv").rename(moved)
    parser = argparse.ArgumentParser()
    parser.add_argument("trace")
    add_trace_format_arguments(parser)
    args = parser.parse_args([str(root / "level" / "user1_level.csv"), "--scene-settings", str(moved)])
    assert args.trace_format == "auto"
    assert load_trace_from_args(args.trace, args).name == "level/user1"
    args = parser.parse_args([args.trace, "--format", "vvcast"])
    with pytest.raises(TraceFormatError, match="expected a vvcast header line"):
        load_trace_from_args(args.trace, args)
