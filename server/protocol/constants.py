"""The protocol's constants (docs/protocol.md), written once: the version, the codecs and conventions a client may
ask for, the quaternion norm tolerance, and the default head pose of the content's space."""

from __future__ import annotations

#: the protocol version this server and the fake headset speak; a ``hello`` with another one is refused
PROTOCOL_VERSION = 1
#: video codecs a client may ask for in ``hello.codec`` (lower case, as in the SDP's MIME subtype)
CODECS = ("vp8", "h264")
#: pose conventions a client may declare in ``hello.convention`` (docs/conventions.md)
CONVENTIONS = ("unity", "webxr")
#: how far a quaternion's norm may be from 1 before a pose is refused (it is re-normalised otherwise)
QUATERNION_NORM_TOLERANCE = 1e-3
#: the standing eye height (m) the demo content is placed for: a head at (0, EYE_HEIGHT_M, 0) looking along Unity
#: +z sees the demo figure centred (docs/assets.md). A HoloLens trace's origin (its start pose) goes here.
EYE_HEIGHT_M = 1.6
#: where a head is before the first pose (Unity frame, m) and its orientation (scalar last x, y, z, w)
DEFAULT_HEAD_POSITION_M: tuple[float, float, float] = (0.0, EYE_HEIGHT_M, 0.0)
DEFAULT_HEAD_ORIENTATION_XYZW: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
#: the label of the data channel a client may send its ``pose`` messages on instead of the WebSocket (docs/protocol.md,
#: "Poses over a data channel"): opened unordered and without retransmissions (``ordered: false, maxRetransmits: 0``)
POSE_CHANNEL_LABEL = "vvcast-poses"
