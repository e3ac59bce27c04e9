"""Reader for EyeNavGS raw recordings (Meta Quest Pro, about 72 Hz; docs/traces.md).

An EyeNavGS file (``{user}_{scene}.csv`` in a folder named after the scene) has one row per rendered eye view:
``ViewIndex`` 0 (left) then 1 (right) for every frame, both with the same head quaternion, ``Timestamp`` in integer
milliseconds from the recording's start, ``PositionX..Z`` the eye's position in the scene's world units (metres x
the scene's ``Scale``), ``QuaternionX..W`` the head orientation (scalar last) in the scene frame, which is tilted
against gravity by the scene's ``Quaternion``; values rounded to 3 decimals. The scene's ``Scale`` and
``Quaternion`` come from the dataset's ``scene_setting.csv`` (:mod:`predictor.traces.eyenavgs_scenes`).

What :func:`load_eyenavgs` makes of it (one :class:`~predictor.traces.types.Trace` sample per frame):

- time: the left eye row's ``Timestamp`` / 1000 (s). The left row is the first use of the frame's pose, and its
  times are the more regular of the two (docs/traces.md);
- position: the mean of the two eyes (the centre eye), divided by ``Scale``, rotated by the scene ``Quaternion``;
- orientation: the scene ``Quaternion`` times the head quaternion, normalised;
- frame: the recordings are right-handed (OpenXR's: +x right, +y up, the viewer looks down -z; checked on the data:
  the right eye is at +x of the head frame and people walk towards the head's -z), so the pose is then mirrored
  into vvcast's left-handed Unity frame (+z forward) with the same reflection as a WebXR pose (docs/conventions.md):
  ``p = (x, y, -z)``, ``q = (-qx, -qy, qz, qw)``.

Problems raise :class:`~predictor.traces.types.TraceFormatError` naming the file and line; tolerated oddities (a
last frame with only its left eye, a frame with the previous frame's time) are dropped with a
:class:`~predictor.traces.types.TraceWarning`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predictor import quaternion
from predictor.traces.csv_rows import read_text, require_columns, split_rows
from predictor.traces.eyenavgs_scenes import (
    QUAT_NORM_TOLERANCE,
    SceneSetting,
    find_scene_settings,
    read_scene_settings,
    scene_of,
)
from predictor.traces.formats import EYENAVGS_COLUMNS
from predictor.traces.types import Trace, TraceFormatError, TraceWarning

#: the two rows of one frame carry the same head quaternion; more than one rounding step apart they are not a pair
PAIR_QUAT_TOLERANCE = 1.5e-3
#: the reflection from the recordings' right-handed frame (-z forward) to vvcast's Unity frame (+z forward)
_MIRROR_POS = np.array([1.0, 1.0, -1.0])
_MIRROR_QUAT = np.array([-1.0, -1.0, 1.0, 1.0])


@dataclass
class EyeNavGSFrames:
    """The paired rows of one EyeNavGS file, as recorded (scene units, scene frame, right-handed).

    Attributes:
        t_ms: (N,) the left eye row's timestamp (ms). right_t_ms: (N,) the right eye row's.
        left, right: (N, 3) the eyes' positions (scene units).
        quaternion_xyzw: (N, 4) the head orientation of the frame (the left row's; scalar last, not normalised).
        line: (N,) the file line of each frame's left row (1-based).
    """

    t_ms: np.ndarray
    right_t_ms: np.ndarray
    left: np.ndarray
    right: np.ndarray
    quaternion_xyzw: np.ndarray
    line: np.ndarray


def is_eyenavgs_header(header: list[str]) -> bool:
    """Whether a header line's column names are an EyeNavGS raw file's."""
    names = {h.strip().lstrip("\ufeff") for h in header}
    return "ViewIndex" in names and "Timestamp" in names


def read_eyenavgs_frames(path: Path | str, text: str | None = None) -> EyeNavGSFrames:
    """The frames of an EyeNavGS raw file: its rows paired (a ``ViewIndex`` 0 row, then its frame's 1 row).

    Raises TraceFormatError for a missing column, a bad number, an unpaired row in the middle, a pair whose
    quaternions differ, time going back, or fewer than 2 frames. Drops, with a TraceWarning: a short last line
    (the recording stopped mid-write), a last frame with only its left eye, and a frame with the same timestamp
    as the one before it.
    """
    path = Path(path)
    if text is None:
        text = read_text(path, "utf-8-sig")
    lines = text.splitlines()
    numbered = [(i + 1, s) for i, s in enumerate(lines) if s.strip()]
    if not numbered:
        raise TraceFormatError(path, None, "the file is empty: expected a header line and at least 2 frames")
    header_line, header_text = numbered[0]
    header = [h.strip().lstrip("\ufeff") for h in header_text.split(",")]
    require_columns(
        path, header_line, header, EYENAVGS_COLUMNS, f"eyenavgs header (expected at least {','.join(EYENAVGS_COLUMNS)})"
    )
    index = [header.index(c) for c in EYENAVGS_COLUMNS]
    n_cols = len(header)
    rows, fields = split_rows(path, numbered[1:], n_cols, stacklevel=3)
    try:
        values = np.array([[float(f[i]) for i in index] for f in fields]).reshape(-1, len(index))
        ok = bool(np.isfinite(values).all())
    except ValueError:
        ok = False
    if not ok:  # the first offending cell, for the message
        for (number, _), f in zip(rows, fields, strict=True):
            for c, i in zip(EYENAVGS_COLUMNS, index, strict=True):
                cell = f[i].strip()
                try:
                    v = float(cell)
                except ValueError:
                    v = math.nan
                if not math.isfinite(v):
                    raise TraceFormatError(path, number, f"column {c!r}: expected a finite number, found {cell!r}")
        raise TraceFormatError(path, None, "unreadable numbers")  # unreachable: the scan above finds the cell
    line_no = np.array([n for n, _ in rows], dtype=np.int64)
    view = values[:, 0]
    bad_view = np.flatnonzero((view != 0) & (view != 1))
    if bad_view.size:
        k = int(bad_view[0])
        raise TraceFormatError(
            path, int(line_no[k]), f"column 'ViewIndex': expected 0 or 1, found {fields[k][index[0]]!r}"
        )
    if len(view) % 2 == 1 and view[-1] == 0 and (len(view) == 1 or view[-2] == 1):
        warnings.warn(
            TraceWarning(
                f"{path}:{line_no[-1]}: dropped the last frame: it has only its left eye row (ViewIndex 0; the "
                "recording stopped between the two eyes)"
            ),
            stacklevel=3,
        )
        values, line_no = values[:-1], line_no[:-1]
        view = values[:, 0]
    # every frame is a 0 row then a 1 row: row 2k must be 0 and row 2k+1 must be 1
    expected = np.arange(len(view)) % 2
    wrong = np.flatnonzero(view != expected)
    if wrong.size:
        k = int(wrong[0])
        if expected[k] == 0:  # a right eye row where a frame should start
            before = f"the row before it (line {line_no[k - 1]}) is a right eye row too" if k else "it is the first row"
            raise TraceFormatError(
                path,
                int(line_no[k]),
                f"unpaired eye rows: this right eye row (ViewIndex 1) has no left eye row (ViewIndex 0) before it: "
                f"{before} (expected ViewIndex 0 then 1 for every frame)",
            )
        raise TraceFormatError(
            path,
            int(line_no[k - 1]),
            f"unpaired eye rows: this left eye row (ViewIndex 0) has no right eye row (ViewIndex 1): the next row "
            f"(line {line_no[k]}) is a left eye row too (expected ViewIndex 0 then 1 for every frame)",
        )
    left, right = values[0::2], values[1::2]
    frames = EyeNavGSFrames(
        t_ms=left[:, 8].copy(),
        right_t_ms=right[:, 8].copy(),
        left=left[:, 1:4].copy(),
        right=right[:, 1:4].copy(),
        quaternion_xyzw=left[:, 4:8].copy(),
        line=line_no[0::2].copy(),
    )
    apart = np.flatnonzero(np.abs(left[:, 4:8] - right[:, 4:8]).max(axis=1) > PAIR_QUAT_TOLERANCE)
    if apart.size:
        k = int(apart[0])
        raise TraceFormatError(
            path,
            int(line_no[2 * k + 1]),
            f"this right eye row's head quaternion differs from its left eye row's (line {line_no[2 * k]}) by "
            f"{np.abs(left[k, 4:8] - right[k, 4:8]).max():.4g}: the two rows of a frame carry the same head "
            "orientation, so these rows are not one frame",
        )
    # time: non-decreasing over all rows; the frames (left rows) strictly increasing
    all_t = values[:, 8]
    back = np.flatnonzero(np.diff(all_t) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise TraceFormatError(
            path,
            int(line_no[k]),
            f"Timestamp {all_t[k]:g} ms is before the previous row's {all_t[k - 1]:g} ms (time must not go back)",
        )
    same = np.flatnonzero(np.diff(frames.t_ms) == 0) + 1
    if same.size:
        warnings.warn(
            TraceWarning(
                f"{path}:{frames.line[same[0]]}: dropped {same.size} frame{'s' if same.size > 1 else ''} with the "
                f"previous frame's Timestamp (first at {frames.t_ms[same[0]]:g} ms)"
            ),
            stacklevel=3,
        )
        keep = np.ones(len(frames.t_ms), dtype=bool)
        keep[same] = False
        frames = EyeNavGSFrames(
            frames.t_ms[keep],
            frames.right_t_ms[keep],
            frames.left[keep],
            frames.right[keep],
            frames.quaternion_xyzw[keep],
            frames.line[keep],
        )
    norms = np.linalg.norm(frames.quaternion_xyzw, axis=1)
    off = np.flatnonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)
    if off.size:
        k = int(off[0])
        raise TraceFormatError(
            path,
            int(frames.line[k]),
            f"quaternion (QuaternionX..W) has norm {norms[k]:.6g}; expected 1 within {QUAT_NORM_TOLERANCE:g}",
        )
    if len(frames.t_ms) < 2:
        raise TraceFormatError(path, None, f"expected at least 2 frames (eye row pairs), found {len(frames.t_ms)}")
    return frames


def frames_to_trace(frames: EyeNavGSFrames, setting: SceneSetting, name: str, source: Path | None = None) -> Trace:
    """A :class:`Trace` in vvcast's frame (metres, gravity-aligned +y up, Unity's +z forward) from the paired rows
    of one recording and its scene's settings (see the module docstring)."""
    g = np.asarray(setting.quaternion_xyzw, dtype=float)
    centre = 0.5 * (frames.left + frames.right) / setting.scale
    q = frames.quaternion_xyzw / np.linalg.norm(frames.quaternion_xyzw, axis=1, keepdims=True)
    # rotate the positions by g: p' = g p g^-1
    x, y, z, w = g
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    position = centre @ rot.T
    orientation = quaternion.multiply(np.asarray(g, dtype=float), q)  # g (4,) broadcast over q (N, 4)
    orientation /= np.linalg.norm(orientation, axis=1, keepdims=True)
    return Trace(name, frames.t_ms / 1e3, position * _MIRROR_POS, orientation * _MIRROR_QUAT, source)


def trace_name(path: Path | str, scene: str) -> str:
    """``SCENE/USER`` for ``.../SCENE/USER_SCENE.csv`` (``SCENE/STEM`` when the stem has no ``_SCENE`` suffix), so
    that one user's recordings in several scenes keep distinct names."""
    stem = Path(path).stem
    user = stem[: -len(scene) - 1] if stem.endswith("_" + scene) and len(stem) > len(scene) + 1 else stem
    return f"{scene}/{user}"


def load_eyenavgs(
    path: Path | str,
    scene_settings: Path | str | dict[str, SceneSetting] | None = None,
    scene: str | None = None,
    text: str | None = None,
) -> Trace:
    """Read an EyeNavGS raw recording into a :class:`Trace` named ``SCENE/USER`` (see the module docstring).

    Args:
        scene_settings: ``scene_setting.csv`` (a path, or its parsed scenes); default: found beside the
            recording, its scene folder or that folder's parent (:func:`find_scene_settings`).
        scene: the scene's name; default: the folder's name or the file name's ``_SCENE`` suffix.
        text: the file's content, if already read.
    """
    path = Path(path)
    frames = read_eyenavgs_frames(path, text)
    if isinstance(scene_settings, dict):
        scenes, settings_path = scene_settings, None
    else:
        settings_path = Path(scene_settings) if scene_settings is not None else find_scene_settings(path)
        if not settings_path.is_file():
            raise TraceFormatError(settings_path, None, "no such scene settings file")
        scenes = read_scene_settings(settings_path)
    if scene is None:
        scene = scene_of(path, scenes, settings_path)
    elif scene not in scenes:
        where = f" in {settings_path}" if settings_path is not None else ""
        raise TraceFormatError(
            path, None, f"unknown scene {scene!r}: not a Scene_Name{where} (known: {', '.join(sorted(scenes))})"
        )
    return frames_to_trace(frames, scenes[scene], trace_name(path, scene), path)
