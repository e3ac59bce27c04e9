"""The two pose conventions a client may declare in ``hello`` and the one conversion between them
(docs/conventions.md, written once here).

- ``unity``: HoloLens/Unity, left-handed, +y up, +z forward. The server works in it: the predictor, the pose
  history and the renderer see Unity poses only.
- ``webxr``: right-handed, +y up, -z forward (WebXR reference spaces).

WebXR -> Unity mirrors the z axis: ``p = (x, y, -z)`` and ``q = (-qx, -qy, qz, qw)`` (scalar last); the map is its
own inverse. Positions in metres."""

from __future__ import annotations

from dataclasses import dataclass

from predictor import quaternion_floats
from server.protocol.constants import CONVENTIONS

Vec3 = tuple[float, float, float]
QuatXYZW = tuple[float, float, float, float]


@dataclass(frozen=True)
class Convention:
    """A client's convention and its conversions to and from the server's (Unity) frame."""

    name: str
    mirror_z: bool

    def vector_to_unity(self, v: Vec3) -> Vec3:
        """A position or offset (m) in this convention, in the Unity frame."""
        return (v[0], v[1], -v[2]) if self.mirror_z else (v[0], v[1], v[2])

    vector_from_unity = vector_to_unity  # the mirror is its own inverse

    def orientation_to_unity(self, q_xyzw: QuatXYZW) -> QuatXYZW:
        """An orientation (scalar last) in this convention, in the Unity frame."""
        return quaternion_floats.mirror_z(q_xyzw) if self.mirror_z else q_xyzw

    orientation_from_unity = orientation_to_unity

    def pose_to_unity(self, position_m: Vec3, orientation_xyzw: QuatXYZW) -> tuple[Vec3, QuatXYZW]:
        return self.vector_to_unity(position_m), self.orientation_to_unity(orientation_xyzw)

    pose_from_unity = pose_to_unity


UNITY = Convention("unity", mirror_z=False)
WEBXR = Convention("webxr", mirror_z=True)
_BY_NAME = {c.name: c for c in (UNITY, WEBXR)}
assert tuple(_BY_NAME) == CONVENTIONS


def convention(name: str) -> Convention:
    """The convention called ``name`` (one of CONVENTIONS); KeyError otherwise."""
    return _BY_NAME[name]
