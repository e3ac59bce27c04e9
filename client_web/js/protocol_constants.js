// The wire protocol's constants (docs/protocol.md), written once for the web client; they mirror
// server/protocol/constants.py, and tests/browser/test_client_units.py checks that the two agree.

/** The protocol version this client speaks (`hello.version`). */
export const PROTOCOL_VERSION = 1;
/** The data channel the poses go on (docs/protocol.md, "Poses over a data channel"): unordered, no retransmits. */
export const POSE_CHANNEL_LABEL = "vvcast-poses";
/** Video codecs a client may ask for in `hello.codec`. */
export const CODECS = Object.freeze(["vp8", "h264"]);
/** Standing eye height (m) the demo content is placed for: a head at (0, EYE_HEIGHT_M, 0) sees the figure centred. */
export const EYE_HEIGHT_M = 1.6;
