"""Synthetic EyeNavGS raw recordings for the tests: the real files' columns, one left and one right eye row per
frame, written in the recordings' own convention (scene units, the scene's tilted frame, right-handed: the viewer
looks down -z, the right eye at +x)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

HEADER = (
    "ViewIndex,FOV1,FOV2,FOV3,FOV4,PositionX,PositionY,PositionZ,QuaternionX,QuaternionY,QuaternionZ,QuaternionW,"
    "GazePosX,GazePosY,GazePosZ,GazeQX,GazeQY,GazeQZ,GazeQW,Timestamp"
)
SETTINGS = (
    "\ufeffScene_Name,Quaternion,Scale,Initial_Position\n"
    'level,"0, 0, 0, 1",1,"0,0,0"\n'
    'tilted,"-0.1736482, 0.0000, 0.0000, 0.9848078",2,"0,1.15,0"\n'  # 20 deg about x, as the real room scene
    'berlin,"0.0299, 0.0000, -0.0599, 0.9978",0.8,"-1,1.8,-1.3"\n'
)
FOV = {0: "-0.942,0.698,-0.942,0.733", 1: "-0.698,0.942,-0.942,0.733"}
IPD_M = 0.063


def eye_rows(
    t_ms: list[int],
    head: np.ndarray,
    quat_xyzw: np.ndarray,
    scale: float = 1.0,
    right_delay_ms: int = 4,
    decimals: int | None = 3,
) -> list[str]:
    """The rows of frames at ``t_ms`` with the head at ``head`` (N, 3, scene units) and orientation ``quat_xyzw``
    (N, 4): a left eye row (ViewIndex 0) at ``t``, then a right eye row (ViewIndex 1) at ``t + right_delay_ms``."""
    rows = []
    half = Rotation.from_quat(quat_xyzw).apply([IPD_M / 2 * scale, 0.0, 0.0])

    def fmt(v: float) -> str:
        return repr(round(float(v), decimals)) if decimals is not None else repr(float(v))

    for k, t in enumerate(t_ms):
        q = ",".join(fmt(c) for c in quat_xyzw[k])
        for view, eye in ((0, head[k] - half[k]), (1, head[k] + half[k])):
            pos = ",".join(fmt(c) for c in eye)
            time = t + (right_delay_ms if view else 0)
            rows.append(f"{view},{FOV[view]},{pos},{q},0.0,0.0,0.0,0.0,0.0,0.0,1.0,{time}")
    return rows


def simple_rows(n: int = 4, step_ms: int = 14) -> list[str]:
    """``n`` frames of a head walking along -x at 1 m/s in the level scene, slowly turning about y."""
    t = [k * step_ms for k in range(n)]
    head = np.array([[-k * step_ms / 1000.0, 1.6, 0.5] for k in range(n)])
    quat = Rotation.from_euler("y", [[2.0 * k] for k in range(n)], degrees=True).as_quat()
    return eye_rows(t, head, quat)


def write_dataset(root: Path, recordings: dict[str, list[str]], settings: str | None = SETTINGS) -> Path:
    """``root/scene_setting.csv`` and ``root/SCENE/USER_SCENE.csv`` for ``recordings[f"{SCENE}/{USER}"] = rows``
    (the header is added)."""
    root.mkdir(parents=True, exist_ok=True)
    if settings is not None:
        (root / "scene_setting.csv").write_text(settings, encoding="utf-8")
    for name, rows in recordings.items():
        scene, user = name.split("/")
        (root / scene).mkdir(exist_ok=True)
        (root / scene / f"{user}_{scene}.csv").write_text("\n".join([HEADER, *rows]) + "\n", encoding="utf-8")
    return root
