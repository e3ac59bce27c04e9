"""The scene settings of an EyeNavGS dataset (``scene_setting.csv``): each scene's gravity rotation and scale, and
which scene a recording belongs to (its folder's name or its file name's ``_SCENE`` suffix).

The file quotes its vectors (``"x, y, z, w"``) and starts with a byte-order mark; ``Quaternion`` takes the scene
frame to a gravity-aligned one (+y up), ``Scale`` is scene units per metre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from predictor.traces.csv_rows import read_text, require_columns
from predictor.traces.types import TraceFormatError

SCENE_SETTINGS_NAME = "scene_setting.csv"
SCENE_SETTINGS_COLUMNS = ("Scene_Name", "Quaternion", "Scale")
#: how far a quaternion's norm may be from 1 (3-decimal components put it up to 1e-3 off)
QUAT_NORM_TOLERANCE = 5e-3


@dataclass(frozen=True)
class SceneSetting:
    """One row of ``scene_setting.csv``.

    Attributes:
        name: ``Scene_Name`` (the scene folder's name).
        quaternion_xyzw: rotation (scalar last, unit) that takes the scene frame to a gravity-aligned one (+y up).
        scale: scene units per metre.
        source: the settings file.
    """

    name: str
    quaternion_xyzw: tuple[float, float, float, float]
    scale: float
    source: Path | None = None


def _split_quoted(line: str) -> list[str]:
    """Split one CSV line on commas outside double quotes (scene_setting.csv quotes its vectors)."""
    out, cur, quoted = [], [], False
    for ch in line:
        if ch == '"':
            quoted = not quoted
        elif ch == "," and not quoted:
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return out


def read_scene_settings(path: Path | str) -> dict[str, SceneSetting]:
    """The scenes of an EyeNavGS ``scene_setting.csv`` (columns ``Scene_Name,Quaternion,Scale[,...]``) by name."""
    path = Path(path)
    lines = read_text(path, "utf-8-sig").splitlines()  # the file starts with a byte-order mark
    numbered = [(i + 1, s) for i, s in enumerate(lines) if s.strip()]
    if not numbered:
        raise TraceFormatError(path, None, "the scene settings file is empty: expected a header line and scenes")
    header_line, header_text = numbered[0]
    header = _split_quoted(header_text)
    require_columns(
        path,
        header_line,
        header,
        SCENE_SETTINGS_COLUMNS,
        f"scene settings header (expected {','.join(SCENE_SETTINGS_COLUMNS)},...), found {header_text.strip()!r}",
    )
    i_name, i_quat, i_scale = (header.index(c) for c in SCENE_SETTINGS_COLUMNS)
    scenes: dict[str, SceneSetting] = {}
    for number, text in numbered[1:]:
        cells = _split_quoted(text)
        if len(cells) != len(header):
            raise TraceFormatError(path, number, f"expected {len(header)} columns, found {len(cells)}")
        name = cells[i_name]
        try:
            quat = tuple(float(c) for c in cells[i_quat].split(","))
        except ValueError:
            quat = ()
        if len(quat) != 4 or not all(math.isfinite(c) for c in quat):
            raise TraceFormatError(
                path, number, f"column 'Quaternion': expected 4 numbers 'x, y, z, w', found {cells[i_quat]!r}"
            )
        norm = math.sqrt(sum(c * c for c in quat))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            raise TraceFormatError(
                path,
                number,
                f"scene {name!r}: quaternion has norm {norm:.6g}; expected 1 within {QUAT_NORM_TOLERANCE:g}",
            )
        try:
            scale = float(cells[i_scale])
        except ValueError:
            scale = math.nan
        if not (math.isfinite(scale) and scale > 0):
            raise TraceFormatError(
                path, number, f"column 'Scale': expected a finite number > 0, found {cells[i_scale]!r}"
            )
        if name in scenes:
            raise TraceFormatError(path, number, f"scene {name!r} is listed twice")
        scenes[name] = SceneSetting(name, tuple(c / norm for c in quat), scale, path)  # type: ignore[arg-type]
    return scenes


def scene_settings_candidates(path: Path | str) -> list[Path]:
    """Where :func:`find_scene_settings` looks for ``scene_setting.csv``, in order: beside the recording, beside
    its scene folder, and beside that folder's parent (the dataset's own layout: ``scene_setting.csv`` next to
    ``dataset/SCENE/``)."""
    folder = Path(path).resolve().parent
    return [d / SCENE_SETTINGS_NAME for d in (folder, folder.parent, folder.parent.parent)]


def find_scene_settings(path: Path | str) -> Path:
    """The ``scene_setting.csv`` for the recording at ``path`` (see :func:`scene_settings_candidates`)."""
    candidates = scene_settings_candidates(path)
    for c in candidates:
        if c.is_file():
            return c
    raise TraceFormatError(
        path,
        None,
        f"no {SCENE_SETTINGS_NAME} found for this EyeNavGS recording (looked for "
        f"{', '.join(str(c) for c in candidates)}); give it with --scene-settings PATH",
    )


def scene_of(path: Path | str, scenes: dict[str, SceneSetting], settings_path: Path | str | None = None) -> str:
    """The scene of a recording: its folder's name or its file name's ``_SCENE`` suffix, whichever is a scene of
    ``scenes`` (both, they must agree)."""
    path = Path(path)
    folder = path.resolve().parent.name
    suffix = path.stem.rsplit("_", 1)[-1] if "_" in path.stem else None
    found = [s for s in dict.fromkeys([folder, suffix]) if s is not None and s in scenes]
    if len(found) == 1:
        return found[0]
    where = f" in {settings_path}" if settings_path is not None else ""
    if len(found) > 1:
        raise TraceFormatError(
            path,
            None,
            f"the folder says scene {folder!r} but the file name says {suffix!r}: rename the file or move it "
            f"into its scene's folder",
        )
    told = f"neither the folder name {folder!r}" + (f" nor the file name's suffix {suffix!r}" if suffix else "")
    raise TraceFormatError(
        path,
        None,
        f"unknown scene: {told} is a Scene_Name{where} (known: {', '.join(sorted(scenes))})",
    )
