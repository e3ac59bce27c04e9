"""A procedural textured humanoid: rigid body parts built as lathe surfaces, posed by a small joint chain.

Coordinates: the asset's own Unity-style frame (left-handed, +x right, +y up, +z forward, metres), feet on
y = 0, centred on x = z = 0, the figure FACING -z (a viewer on the -z side looking along +z sees its front).
UVs: (u, v) in [0, 1], v = 0 at the BOTTOM row of the atlas image (OpenGL / OBJ convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

HEIGHT_M = 1.7


@dataclass(frozen=True)
class Part:
    """One rigid body part: a lathe surface along its local -y axis from its joint."""

    name: str
    length_m: float
    radius_m: tuple[float, float]  # (across x, across z) at the widest point
    profile: str  # "capsule" | "sphere" | "box"
    rings: int
    segments: int
    atlas_px: tuple[int, int, int, int]  # x0, y0, x1, y1 in atlas pixels (y from the top)


@dataclass(frozen=True)
class MeshData:
    """Triangle mesh with per-vertex UVs: positions (N,3) float64 m, uv (N,2) float64, faces (M,3) uint32."""

    positions_m: np.ndarray
    uv: np.ndarray
    faces: np.ndarray


ATLAS_PX = 512

# name, length, radii, profile, rings, segments, atlas rect (x0, y0, x1, y1), y from the top of the atlas.
# Row 0..15 of the atlas is left free for the per-frame code (see assets/demo.py).
PARTS: dict[str, Part] = {
    p.name: p
    for p in (
        Part("head", 0.24, (0.095, 0.105), "sphere", 40, 56, (0, 16, 256, 208)),
        Part("neck", 0.08, (0.045, 0.045), "box", 6, 32, (256, 16, 320, 64)),
        Part("torso", 0.52, (0.18, 0.11), "capsule", 32, 60, (0, 208, 256, 400)),
        Part("pelvis", 0.16, (0.165, 0.105), "capsule", 12, 60, (256, 208, 512, 256)),
        Part("upper_arm_l", 0.29, (0.05, 0.05), "capsule", 18, 30, (320, 16, 384, 112)),
        Part("upper_arm_r", 0.29, (0.05, 0.05), "capsule", 18, 30, (384, 16, 448, 112)),
        Part("forearm_l", 0.30, (0.042, 0.042), "capsule", 16, 28, (320, 112, 384, 208)),
        Part("forearm_r", 0.30, (0.042, 0.042), "capsule", 16, 28, (384, 112, 448, 208)),
        Part("hand_l", 0.20, (0.045, 0.025), "capsule", 12, 24, (448, 16, 480, 112)),
        Part("hand_r", 0.20, (0.045, 0.025), "capsule", 12, 24, (480, 16, 512, 112)),
        Part("thigh_l", 0.43, (0.08, 0.08), "capsule", 24, 36, (256, 256, 320, 400)),
        Part("thigh_r", 0.43, (0.08, 0.08), "capsule", 24, 36, (320, 256, 384, 400)),
        Part("shin_l", 0.47, (0.058, 0.058), "capsule", 24, 32, (384, 256, 448, 400)),
        Part("shin_r", 0.47, (0.058, 0.058), "capsule", 24, 32, (448, 256, 512, 400)),
        Part("foot_l", 0.25, (0.05, 0.045), "capsule", 12, 28, (0, 400, 128, 512)),
        Part("foot_r", 0.25, (0.05, 0.045), "capsule", 12, 28, (128, 400, 256, 512)),
    )
}


def _profile(kind: str, t: np.ndarray) -> np.ndarray:
    """Radius scale in [0, 1] along the part, t in [0, 1] from the joint."""
    if kind == "sphere":
        return np.sin(np.pi * t)
    if kind == "box":
        r = np.ones_like(t)
        r[0] = r[-1] = 0.0
        return r
    # capsule: rounded ends over the first and last 15 %
    end = 0.15
    r = np.ones_like(t)
    a = t < end
    b = t > 1 - end
    r[a] = np.sqrt(np.clip(1 - ((end - t[a]) / end) ** 2, 0.0, 1.0))
    r[b] = np.sqrt(np.clip(1 - ((t[b] - (1 - end)) / end) ** 2, 0.0, 1.0))
    return r


def lathe(part: Part) -> MeshData:
    """The part in its own frame: from the origin (its joint) down the -y axis, UVs inside its atlas rect.

    Around-angle theta = 0 points to +x, theta = 90 deg to -z (the figure's front), so u = 0.25 of the part's
    rect is its front. The seam column is duplicated so UVs never wrap across a triangle.
    """
    nr, ns = part.rings, part.segments
    t = np.linspace(0.0, 1.0, nr + 1)
    theta = np.linspace(0.0, 2 * np.pi, ns + 1)
    r = _profile(part.profile, t)
    tt, th = np.meshgrid(t, theta, indexing="ij")
    rr = r[:, None] * np.ones_like(th)
    pos = np.stack(
        [rr * part.radius_m[0] * np.cos(th), -tt * part.length_m, -rr * part.radius_m[1] * np.sin(th)],
        axis=-1,
    ).reshape(-1, 3)
    x0, y0, x1, y1 = part.atlas_px
    inset = 1.5  # keep bilinear lookups inside the rect
    u = (x0 + inset + (th / (2 * np.pi)) * (x1 - x0 - 2 * inset)) / ATLAS_PX
    row = y0 + inset + tt * (y1 - y0 - 2 * inset)  # image row from the top
    v = 1.0 - row / ATLAS_PX
    uv = np.stack([u, v], axis=-1).reshape(-1, 2)
    i = np.arange(nr)[:, None] * (ns + 1) + np.arange(ns)[None, :]
    quads = np.stack([i, i + ns + 1, i + 1, i + 1, i + ns + 1, i + ns + 2], axis=-1).reshape(-1, 3)
    return MeshData(pos, uv, quads.astype(np.uint32))


def _rot(axis: str, deg: float) -> np.ndarray:
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


# how far a part reaches back into its parent, m (its PARTS length includes this)
_OVERLAP_M = {"shin": 0.05, "forearm": 0.04, "hand": 0.03}


def _pose(phase: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World (rotation, joint position) for every part at cycle phase in [0, 1) (a wave with the right arm).

    The figure's right is -x (it faces -z). One cycle: the right arm waves twice, the body sways once.
    """
    w = 2 * np.pi * phase
    sway = 3.0 * np.sin(w)  # deg, about the figure's forward axis
    root = _rot("z", sway)
    hip_c = np.array([0.0, 0.93, 0.0])
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def put(name: str, rot: np.ndarray, joint: np.ndarray) -> None:
        # lower limbs start a little inside their parent (their parts are longer by as much), closing the joint
        out[name] = (rot, joint + rot @ np.array([0.0, _OVERLAP_M.get(name.rsplit("_", 1)[0], 0.0), 0.0]))

    # legs stay planted: only the pelvis and above sway (about the hip centre)
    for side, sx in (("l", 1.0), ("r", -1.0)):
        hip = hip_c + np.array([0.095 * sx, -0.04, 0.0])
        put(f"thigh_{side}", np.eye(3), hip)
        knee = hip + np.array([0.0, -0.43, 0.0])
        put(f"shin_{side}", np.eye(3), knee)
        ankle = knee + np.array([0.0, -0.42, 0.0])
        # foot points forward (-z): rotate the part's -y axis onto -z
        put(f"foot_{side}", _rot("x", 90.0), ankle + np.array([0.0, -0.02, 0.07]))
    put("pelvis", root, hip_c + np.array([0.0, 0.08, 0.0]))
    neck_base = hip_c + root @ np.array([0.0, 0.6, 0.0])
    put("torso", root, hip_c + root @ np.array([0.0, 0.58, 0.0]))
    head_rot = root @ _rot("z", 6.0 * np.sin(2 * w))
    put("neck", root, neck_base + root @ np.array([0.0, 0.06, 0.0]))
    put("head", head_rot, neck_base + root @ np.array([0.0, 0.25, 0.0]))
    for side, sx in (("l", 1.0), ("r", -1.0)):
        shoulder = neck_base + root @ np.array([0.225 * sx, -0.03, 0.0])
        if side == "r":
            # arm raised out to the side and up, forearm waving about the elbow
            upper = root @ _rot("z", -140.0)
            fore = upper @ _rot("z", 35.0 + 30.0 * np.sin(2 * w))
        else:
            upper = root @ _rot("z", 8.0 + 2.0 * np.sin(w))
            fore = upper @ _rot("x", -10.0)
        put(f"upper_arm_{side}", upper, shoulder)
        elbow = shoulder + upper @ np.array([0.0, -0.29, 0.0])
        put(f"forearm_{side}", fore, elbow)
        put(f"hand_{side}", fore, elbow + fore @ np.array([0.0, -0.26, 0.0]))
    return out


def rest_parts() -> dict[str, MeshData]:
    """Every part's lathe mesh in its own frame (the same topology at every phase)."""
    return {name: lathe(part) for name, part in PARTS.items()}


def posed_mesh(phase: float, parts: dict[str, MeshData] | None = None) -> MeshData:
    """The whole figure at cycle phase in [0, 1): one mesh, same vertex order and faces at every phase."""
    parts = rest_parts() if parts is None else parts
    pose = _pose(phase)
    positions, uvs, faces = [], [], []
    offset = 0
    for name in PARTS:
        m = parts[name]
        rot, joint = pose[name]
        positions.append(m.positions_m @ rot.T + joint)
        uvs.append(m.uv)
        faces.append(m.faces + offset)
        offset += len(m.positions_m)
    pos = np.concatenate(positions)
    pos[:, 1] = (pos[:, 1] - _FOOT_BOTTOM_M) * _SCALE
    pos[:, [0, 2]] *= _SCALE
    return MeshData(pos, np.concatenate(uvs), np.concatenate(faces).astype(np.uint32))


# the raw joint chain puts the soles at y = -0.025 and the crown at 1.78: scale to HEIGHT_M, soles on y = 0
_FOOT_BOTTOM_M = -0.025
_CROWN_M = 1.78
_SCALE = HEIGHT_M / (_CROWN_M - _FOOT_BOTTOM_M)
