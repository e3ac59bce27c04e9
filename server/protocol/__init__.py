"""The vvcast wire protocol (docs/protocol.md): every message in both directions as a typed value with parse and
serialise, the protocol's constants, its pose conventions and the frame tag stamped in each picture. The server's
session, the fake headset (headset) and the tests all speak it through this package."""

from server.protocol.client_messages import (
    ClientMessage,
    Hello,
    Offer,
    Ping,
    Pong,
    PoseMessage,
    SetLookahead,
    SetPredictor,
    Shown,
    ViewSpec,
    parse_client_message,
)
from server.protocol.constants import (
    CODECS,
    CONVENTIONS,
    DEFAULT_HEAD_ORIENTATION_XYZW,
    DEFAULT_HEAD_POSITION_M,
    EYE_HEIGHT_M,
    POSE_CHANNEL_LABEL,
    PROTOCOL_VERSION,
)
from server.protocol.convention import UNITY, WEBXR, Convention, convention
from server.protocol.errors import ProtocolError
from server.protocol.fields import MessageLimits
from server.protocol.foveation import FoveationLayout, FoveationSettings
from server.protocol.ice_server import IceServer
from server.protocol.server_messages import (
    Answer,
    ErrorMessage,
    FrameMessage,
    ServerMessage,
    ServerPing,
    ServerPong,
    Stats,
    Welcome,
    parse_server_message,
)

__all__ = [
    "CODECS",
    "CONVENTIONS",
    "DEFAULT_HEAD_ORIENTATION_XYZW",
    "DEFAULT_HEAD_POSITION_M",
    "EYE_HEIGHT_M",
    "POSE_CHANNEL_LABEL",
    "PROTOCOL_VERSION",
    "UNITY",
    "WEBXR",
    "Answer",
    "ClientMessage",
    "Convention",
    "ErrorMessage",
    "FoveationLayout",
    "FoveationSettings",
    "FrameMessage",
    "Hello",
    "IceServer",
    "MessageLimits",
    "Offer",
    "Ping",
    "PoseMessage",
    "Pong",
    "ProtocolError",
    "ServerMessage",
    "ServerPing",
    "ServerPong",
    "SetLookahead",
    "SetPredictor",
    "Shown",
    "Stats",
    "ViewSpec",
    "Welcome",
    "convention",
    "parse_client_message",
    "parse_server_message",
]
