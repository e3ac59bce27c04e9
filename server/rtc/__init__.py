"""The one seam between vvcast and aiortc's (and aioice's) internals.

Every access to a private aiortc name and every monkey-patch of aiortc lives in this package, one module per
patched object: :mod:`~server.rtc.dtls` (the DTLS context), :mod:`~server.rtc.ice` (aioice's host addresses),
:mod:`~server.rtc.encoders` (the one encoder factory behind the sender's ``get_encoder``, the bitrate range),
:mod:`~server.rtc.sender` (a sender's encoder, history, key-frame and retransmission handlers),
:mod:`~server.rtc.receiver` (a receiver's jitter buffer and NACKs, for the fake headset). :mod:`~server.rtc.names`
lists the private names each protection needs and checks them at start-up; :func:`~server.rtc.install.install`
installs the server's part in a fixed order. The policies (bitrate control, key-frame throttle, retransmission
limit, encoder tuning, hardware choice) are server/stream's and headset/'s plain classes and functions, which the
seam is handed.

Imports only aiortc, aioice, av and the standard library, so that the fake headset (headset/) uses it without the
server's session or web code."""
