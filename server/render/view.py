"""What a frame shows: its size and one or two eye views (projection + eye offset); docs/conventions.md."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEAR_M = 0.05
FAR_M = 100.0


def perspective(vfov_deg: float, aspect: float, near_m: float = NEAR_M, far_m: float = FAR_M) -> np.ndarray:
    """(4, 4) OpenGL perspective projection (the camera looks down its -z; clip = P @ [x, y, z, 1])."""
    if not 0.0 < vfov_deg < 180.0:
        raise ValueError(f"vertical field of view {vfov_deg} deg must be in (0, 180)")
    if aspect <= 0 or not 0 < near_m < far_m:
        raise ValueError(f"need aspect > 0 and 0 < near < far, got {aspect}, {near_m}, {far_m}")
    f = 1.0 / np.tan(np.radians(vfov_deg) / 2)
    return np.array(
        [
            [f / aspect, 0, 0, 0],
            [0, f, 0, 0],
            [0, 0, (far_m + near_m) / (near_m - far_m), 2 * far_m * near_m / (near_m - far_m)],
            [0, 0, -1, 0],
        ]
    )


def projection_from_webxr(column_major16: list[float] | np.ndarray) -> np.ndarray:
    """The (4, 4) matrix from WebXR's XRView.projectionMatrix (16 floats, column-major)."""
    arr = np.asarray(column_major16, dtype=float)
    if arr.shape != (16,):
        raise ValueError(f"a WebXR projection matrix has 16 numbers, got shape {arr.shape}")
    return arr.reshape(4, 4).T.copy()


@dataclass(frozen=True)
class EyeView:
    """One eye.

    Attributes:
        projection: (4, 4) OpenGL clip matrix as in math notation (clip = projection @ [x, y, z, 1]), the same
            matrix as WebXR's XRView.projectionMatrix (which is sent column-major: see projection_from_webxr).
        eye_offset_m: (3,) eye position relative to the head, head frame, Unity convention (left eye: -x).
    """

    projection: np.ndarray
    eye_offset_m: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.projection, dtype=float)
        o = np.asarray(self.eye_offset_m, dtype=float)
        if p.shape != (4, 4) or not np.isfinite(p).all():
            raise ValueError(f"EyeView.projection must be a finite (4, 4) matrix, got shape {p.shape}")
        if o.shape != (3,) or not np.isfinite(o).all():
            raise ValueError(f"EyeView.eye_offset_m must be a finite (3,) vector, got shape {o.shape}")
        object.__setattr__(self, "projection", p)
        object.__setattr__(self, "eye_offset_m", o)


@dataclass(frozen=True)
class View:
    """A whole frame: ``width`` x ``height`` pixels; with 2 eyes each gets half the width, left eye first."""

    width: int
    height: int
    eyes: tuple[EyeView, ...]

    def __post_init__(self) -> None:
        if not (isinstance(self.width, int) and isinstance(self.height, int)) or self.width < 2 or self.height < 2:
            raise ValueError(f"View size must be integers >= 2, got {self.width}x{self.height}")
        if len(self.eyes) not in (1, 2):
            raise ValueError(f"a View has 1 or 2 eyes, got {len(self.eyes)}")
        if len(self.eyes) == 2 and self.width % 2:
            raise ValueError(f"a stereo View needs an even width, got {self.width}")

    @classmethod
    def mono(cls, width: int, height: int, vfov_deg: float = 60.0) -> View:
        return cls(width, height, (EyeView(perspective(vfov_deg, width / height), np.zeros(3)),))

    @classmethod
    def stereo(cls, width: int, height: int, vfov_deg: float = 60.0, ipd_m: float = 0.064) -> View:
        proj = perspective(vfov_deg, (width / 2) / height)
        half = ipd_m / 2
        return cls(
            width,
            height,
            (EyeView(proj, np.array([-half, 0.0, 0.0])), EyeView(proj, np.array([half, 0.0, 0.0]))),
        )

    def viewports(self) -> list[tuple[int, int, int, int]]:
        """(x, y, w, h) pixel rectangle of each eye in the frame (x from the left)."""
        if len(self.eyes) == 1:
            return [(0, 0, self.width, self.height)]
        half = self.width // 2
        return [(0, 0, half, self.height), (half, 0, half, self.height)]
