// One vvcast session over the wire protocol v1 (docs/protocol.md): a WebSocket for JSON messages and an
// RTCPeerConnection that receives the video. Reconnects by itself, with backoff, after the socket closes, the
// peer connection fails, or the server goes silent (it sends `ping` and `stats` about once a second).

import { nowMs } from "./clock.js";
import { POSE_CHANNEL_LABEL, PROTOCOL_VERSION } from "./protocol_constants.js";

const SILENCE_LIMIT_MS = 4000; // no message for this long while connected: the network dropped
const ICE_GATHER_LIMIT_MS = 5000;
/**
 * The reconnect schedule, the fake headset's too (headset/reconnect.py; tests/browser/test_client_units.py checks
 * that the two agree): waits from firstMs doubling up to capMs, each times a factor uniform in [1 - jitter,
 * 1 + jitter], so that the clients of a restarted server come back spread out. While the server is down each
 * attempt is refused at once, so the page keeps trying at the cap's pace and sees the server back soon.
 */
export const RECONNECT = Object.freeze({ firstMs: 250, factor: 2, capMs: 500, jitter: 0.5 });

/** The wait (ms) before reconnect attempt `attempt` (0: the first after the loss); `u` uniform in [0, 1). */
export function reconnectWaitMs(attempt, u) {
  const base = Math.min(RECONNECT.firstMs * RECONNECT.factor ** Math.max(attempt, 0), RECONNECT.capMs);
  return Math.round(base * (1 - RECONNECT.jitter + 2 * RECONNECT.jitter * u));
}

/** ws:// or wss:// URL of the session socket on the server that served the page, with the token if any. */
export function socketUrl(loc, token) {
  const scheme = loc.protocol === "https:" ? "wss:" : "ws:";
  const q = token ? `?token=${encodeURIComponent(token)}` : "";
  return `${scheme}//${loc.host}/ws${q}`;
}

export class Connection {
  /**
   * @param {object} opts
   * @param {string} opts.url            WebSocket URL (socketUrl())
   * @param {() => object} opts.hello    builds the `hello` message (called at every (re)connect)
   * @param {object} opts.on             callbacks: state(state, detail), welcome(msg), frame(msg), stats(msg),
   *                                     error(msg), track(MediaStream), audio(MediaStream), rtt(ms, offsetMs)
   */
  constructor({ url, hello, on }) {
    this.url = url;
    this.helloBuilder = hello;
    this.on = on;
    this.state = "idle"; // idle | connecting | connected | reconnecting | closed
    this._lostReason = ""; // why the last session was lost (the detail of "reconnecting")
    this.welcome = null;
    this.ws = null;
    this.pc = null;
    this.poseChannel = null; // the poses' data channel (docs/protocol.md, "Poses over a data channel")
    this.posesVia = { datachannel: 0, websocket: 0 };
    this.reconnects = 0;
    this._attempt = 0;
    this._closed = false;
    this._timer = null;
    this._watchdog = null;
    this._statsTimer = null;
    this._lastMessageMs = 0;
    this._generation = 0;
    this._pingId = 0;
    this._pings = new Map();
    this._bytes = null; // [tMs, bytesReceived] of the last getStats
    this.bitrateKbps = null;
    this.pcState = "new";
    this.videoFlowing = false;
  }

  get ready() {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN && this.welcome !== null;
  }

  get connected() {
    return this.ready && this.pcState === "connected";
  }

  /** How long (ms) since the WebSocket last brought a message. */
  silentMs() {
    return nowMs() - this._lastMessageMs;
  }

  start() {
    this._closed = false;
    this._open();
  }

  /** Drop the current session and start a new one (e.g. a new `hello` after entering or leaving XR). */
  restart() {
    this._teardown();
    this._attempt = 0;
    this._open();
  }

  close() {
    this._closed = true;
    this._teardown();
    this._setState("closed");
  }

  send(msg) {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) {
      this.ws.send(JSON.stringify(msg));
      return true;
    }
    return false;
  }

  /**
   * Send one `pose`: on the poses' data channel once it is open (unordered, no retransmissions: a lost packet
   * costs that one pose, where on the WebSocket's TCP it would hold back every pose after it), on the WebSocket
   * before that. False when neither is open.
   */
  sendPose(msg) {
    const channel = this.poseChannel;
    if (channel && channel.readyState === "open") {
      try {
        channel.send(JSON.stringify(msg));
        this.posesVia.datachannel++;
        return true;
      } catch {
        /* closing: the WebSocket takes it */
      }
    }
    if (this.send(msg)) {
      this.posesVia.websocket++;
      return true;
    }
    return false;
  }

  _setState(state, detail = "") {
    this.state = state;
    this.on.state?.(state, detail);
  }

  _open() {
    const gen = ++this._generation;
    // while reconnecting, the state keeps saying why the last session was lost until the new one is up
    const again = this.reconnects > 0 || this._attempt > 0;
    this._setState(again ? "reconnecting" : "connecting", again ? this._lostReason : "");
    let ws;
    try {
      ws = new WebSocket(this.url);
    } catch (e) {
      this._scheduleReconnect(`cannot open ${this.url}: ${e.message}`);
      return;
    }
    this.ws = ws;
    this._lastMessageMs = nowMs();
    let opened = false;
    ws.onopen = () => {
      if (gen !== this._generation) return;
      opened = true;
      this.send(Object.assign({ type: "hello", version: PROTOCOL_VERSION }, this.helloBuilder()));
    };
    ws.onmessage = (ev) => {
      if (gen !== this._generation) return;
      this._lastMessageMs = nowMs();
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch (e) {
        this.on.error?.({ type: "error", code: "client_not_json", reason: `server sent non-JSON: ${e.message}` });
        return;
      }
      this._handle(msg, gen).catch((e) => {
        this.on.error?.({ type: "error", code: "client", reason: `handling ${msg.type}: ${e.message}` });
      });
    };
    ws.onclose = (ev) => {
      if (gen !== this._generation) return;
      let why = ev.code === 1006 ? "connection lost" : `closed (${ev.code}${ev.reason ? ": " + ev.reason : ""})`;
      if (!opened) why = "refused (is the server up? a token missing or wrong in ?token=?)";
      this._scheduleReconnect(`WebSocket ${why}`);
    };
    ws.onerror = () => {}; // onclose follows and reports it
    clearInterval(this._watchdog);
    this._watchdog = setInterval(() => {
      if (gen !== this._generation) return;
      if (nowMs() - this._lastMessageMs > SILENCE_LIMIT_MS) {
        this._scheduleReconnect(`no message from the server for ${SILENCE_LIMIT_MS / 1000} s`);
      }
    }, 500);
  }

  async _handle(msg, gen) {
    switch (msg.type) {
      case "welcome":
        this.welcome = msg;
        this.on.welcome?.(msg);
        await this._negotiate(msg, gen);
        break;
      case "answer":
        if (this.pc) await this.pc.setRemoteDescription({ type: "answer", sdp: msg.sdp });
        break;
      case "frame":
        this.on.frame?.(msg);
        break;
      case "stats":
        this.on.stats?.(msg);
        break;
      case "ping":
        this.send({ type: "pong", id: msg.id, server_ms: msg.server_ms, client_ms: nowMs() });
        break;
      case "pong": {
        const sent = this._pings.get(msg.id);
        if (sent !== undefined) {
          this._pings.delete(msg.id);
          const t = nowMs();
          const rtt = t - sent;
          // server clock minus client clock, assuming the server stamped it half way
          this.on.rtt?.(rtt, msg.server_ms - (sent + rtt / 2));
        }
        break;
      }
      case "error":
        this.on.error?.(msg);
        break;
      default:
        break; // newer servers may send more; v1 says nothing about refusing them
    }
  }

  /** Our own clock probe: the answer's round trip goes to on.rtt. */
  ping() {
    const id = ++this._pingId;
    const t = nowMs();
    if (this.send({ type: "ping", id, client_ms: t })) this._pings.set(id, t);
    if (this._pings.size > 20) this._pings.delete(this._pings.keys().next().value);
  }

  async _negotiate(welcome, gen) {
    // max-bundle: the video and the poses' channel on one transport from the start (one TURN allocation, not two)
    const pc = new RTCPeerConnection({ iceServers: welcome.ice_servers ?? [], bundlePolicy: "max-bundle" });
    this.pc = pc;
    this.pcState = pc.connectionState;
    const transceiver = pc.addTransceiver("video", { direction: "recvonly" });
    preferCodec(transceiver, welcome.codec);
    this.poseChannel = pc.createDataChannel(POSE_CHANNEL_LABEL, { ordered: false, maxRetransmits: 0 });
    if (welcome.audio) pc.addTransceiver("audio", { direction: "recvonly" }); // the content's sound (audio.js)
    pc.ontrack = (ev) => {
      if (gen !== this._generation) return;
      const stream = ev.streams[0] ?? new MediaStream([ev.track]);
      if (ev.track.kind === "audio") this.on.audio?.(new MediaStream([ev.track]));
      else this.on.track?.(stream);
    };
    pc.onconnectionstatechange = () => {
      if (gen !== this._generation) return;
      this.pcState = pc.connectionState;
      if (pc.connectionState === "connected") {
        this._attempt = 0;
        this._setState("connected");
      } else if (pc.connectionState === "failed") {
        this._scheduleReconnect("the video connection failed");
      } else {
        this.on.state?.(this.state, `video ${pc.connectionState}`);
      }
    };
    const offer = await pc.createOffer();
    await pc.setLocalDescription(offer);
    await waitIceGathering(pc, ICE_GATHER_LIMIT_MS);
    if (gen !== this._generation) return;
    this.send({ type: "offer", sdp: pc.localDescription.sdp });
    clearInterval(this._statsTimer);
    this._statsTimer = setInterval(() => this._pollBitrate(pc, gen), 1000);
  }

  async _pollBitrate(pc, gen) {
    if (gen !== this._generation) return;
    const report = await pc.getStats();
    report.forEach((s) => {
      if (s.type === "inbound-rtp" && s.kind === "video") {
        const t = s.timestamp;
        if (this._bytes && t > this._bytes[0]) {
          this.bitrateKbps = ((s.bytesReceived - this._bytes[1]) * 8) / (t - this._bytes[0]);
        }
        this._bytes = [t, s.bytesReceived];
      }
    });
  }

  _teardown() {
    this._generation++;
    clearTimeout(this._timer);
    clearInterval(this._watchdog);
    clearInterval(this._statsTimer);
    this._timer = null;
    if (this.ws) {
      this.ws.onopen = this.ws.onmessage = this.ws.onclose = this.ws.onerror = null;
      try {
        this.ws.close();
      } catch {
        /* already closed */
      }
    }
    if (this.pc) this.pc.close();
    this.ws = null;
    this.pc = null;
    this.poseChannel = null;
    this.welcome = null;
    this.pcState = "closed";
    this._bytes = null;
    this.bitrateKbps = null;
    this._pings.clear();
  }

  _scheduleReconnect(reason) {
    if (this._closed) return;
    this._teardown();
    // jittered, so that the clients of a restarted server do not all come back in the same instant
    const delay = reconnectWaitMs(this._attempt, Math.random());
    this._attempt++;
    this.reconnects++;
    this._lostReason = reason;
    this._setState("reconnecting", `${reason}; retrying in ${delay} ms`);
    this._timer = setTimeout(() => this._open(), delay);
  }
}

/**
 * Put the session's codec (`welcome.codec`: "vp8" or "h264") first in our offer, so that the answer picks it
 * (aiortc takes the first codec of the offer it also has). Browsers without setCodecPreferences keep their order.
 */
export function preferCodec(transceiver, codec) {
  if (!codec || typeof transceiver.setCodecPreferences !== "function" || !RTCRtpReceiver.getCapabilities) return;
  const caps = RTCRtpReceiver.getCapabilities("video");
  if (!caps) return;
  const want = `video/${codec}`.toLowerCase();
  const first = caps.codecs.filter((c) => c.mimeType.toLowerCase() === want);
  if (first.length === 0) return;
  const rest = caps.codecs.filter((c) => c.mimeType.toLowerCase() !== want);
  transceiver.setCodecPreferences([...first, ...rest]);
}

/** Resolve once ICE gathering is complete (aiortc does no trickle ICE) or after `limitMs`. */
function waitIceGathering(pc, limitMs) {
  if (pc.iceGatheringState === "complete") return Promise.resolve();
  return new Promise((resolve) => {
    const timer = setTimeout(done, limitMs);
    function done() {
      clearTimeout(timer);
      pc.removeEventListener("icegatheringstatechange", check);
      resolve();
    }
    function check() {
      if (pc.iceGatheringState === "complete") done();
    }
    pc.addEventListener("icegatheringstatechange", check);
  });
}
