"""Reading a saved run's scoring data (``RUN.json`` and ``RUN.score/frames.jsonl``, headset.score.capture) for
``vvcast score``, with one clear error for each way it can be wrong: the run missing, no scoring data, a truncated or
damaged frames file, a missing picture, or a run of other content than the asset given."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from headset.score.capture import FORMAT_VERSION, FRAMES_FILE, score_folder

#: the reprojection methods the score can rebuild (the web client's own: client_web/js/reprojection.js)
METHODS = ("none", "rotation", "depth")


class ScoreInputError(Exception):
    """A run that cannot be scored; ``str()`` names the file and what is wrong."""

    def __init__(self, path: Path, what: str) -> None:
        super().__init__(f"{path}: {what}")
        self.path = path


@dataclass(frozen=True)
class ScoreData:
    """A run's scoring data: the frames file's header and samples, and where the pictures are."""

    run_path: Path
    folder: Path
    header: dict[str, Any]
    samples: list[dict[str, Any]]

    @property
    def eyes(self) -> list[dict[str, Any]]:
        return list(self.header["eyes"])


def load_run_json(path: Path) -> dict[str, Any]:
    """The run's JSON (``vvcast replay --json``); ScoreInputError when it is missing or not a run."""
    if not path.is_file():
        raise ScoreInputError(path, "no such run (expected the JSON that vvcast replay --json wrote)")
    try:
        run = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScoreInputError(path, f"not a readable run JSON ({exc})") from None
    if not isinstance(run, dict) or not isinstance(run.get("summary"), dict):
        raise ScoreInputError(path, "not a vvcast replay run (no 'summary')")
    return run


def _header(path: Path, line: str) -> dict[str, Any]:
    try:
        header = json.loads(line)
    except json.JSONDecodeError as exc:
        raise ScoreInputError(path, f"line 1: not JSON ({exc.msg})") from None
    if not isinstance(header, dict) or header.get("type") != "vvcast-score":
        raise ScoreInputError(path, "line 1 is not a vvcast-score header")
    if header.get("version") != FORMAT_VERSION:
        raise ScoreInputError(path, f"format version {header.get('version')!r}, this vvcast reads {FORMAT_VERSION}")
    for key, kind in (("eyes", list), ("asset", dict), ("samples", int), ("display_hz", int | float)):
        if not isinstance(header.get(key), kind):
            raise ScoreInputError(path, f"header: '{key}' missing or of the wrong type")
    if len(header["eyes"]) not in (1, 2):
        raise ScoreInputError(path, f"header: {len(header['eyes'])} eyes (need 1 or 2)")
    return header


def load_score_data(run_path: Path) -> ScoreData:
    """The scoring data beside ``run_path``; ScoreInputError when there is none, or it is truncated or damaged."""
    folder = score_folder(run_path)
    frames = folder / FRAMES_FILE
    if not frames.is_file():
        raise ScoreInputError(frames, "no scoring data (the run was not made with vvcast replay --score)")
    try:
        text = frames.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScoreInputError(frames, f"cannot read the frames file ({exc})") from None
    if not text.endswith("\n"):
        raise ScoreInputError(frames, "truncated: the last line is incomplete")
    lines = text.splitlines()
    if not lines:
        raise ScoreInputError(frames, "empty frames file")
    header = _header(frames, lines[0])
    samples: list[dict[str, Any]] = []
    for n, line in enumerate(lines[1:], start=2):
        try:
            sample = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ScoreInputError(frames, f"line {n}: not JSON ({exc.msg}): truncated or damaged") from None
        if not isinstance(sample, dict) or not isinstance(sample.get("picture"), str):
            raise ScoreInputError(frames, f"line {n}: not a sample (no 'picture')")
        if not isinstance(sample.get("display_ms"), int | float):
            raise ScoreInputError(frames, f"line {n}: no 'display_ms'")
        picture = folder / sample["picture"]
        if Path(sample["picture"]).name != sample["picture"] or not picture.is_file():
            raise ScoreInputError(picture, f"the picture of line {n} is missing")
        samples.append(sample)
    if len(samples) != header["samples"]:
        raise ScoreInputError(frames, f"truncated: {len(samples)} samples, the header says {header['samples']}")
    return ScoreData(run_path, folder, header, samples)


def check_asset(data: ScoreData, asset_path: Path | None) -> Path:
    """The asset to draw the references with (``asset_path``, else the one the run recorded), checked to be the
    content the run showed; ScoreInputError otherwise."""
    from headset.score.reference import AssetIdentity
    from server.asset import AssetError

    recorded = data.header["asset"]
    path = asset_path if asset_path is not None else Path(str(recorded.get("path", "")))
    try:
        identity = AssetIdentity.of(path)
    except (AssetError, OSError) as exc:
        raise ScoreInputError(path, f"cannot load the run's content to draw the references ({exc})") from None
    differs = identity.differs(recorded)
    if differs:
        raise ScoreInputError(path, f"a run of other content ({differs}): give the asset the run showed with --asset")
    return path
