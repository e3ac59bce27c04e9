// The content's sound, placed at the figure (docs/client.md, "Sound"): the session's audio track through Web Audio,
// a PannerNode with the HRTF panning model at the sound's position (welcome.audio.position_m: WebXR frame, metres),
// and the listener moved every frame to the viewer's own pose (XR: the viewer pose; desktop: the camera), so the
// sound's direction follows the head with no network latency. Browsers run an AudioContext only after a user
// gesture: resume() is called from Enter XR and from the first click or key; until then `state` is "blocked".
// A level meter per ear (an AnalyserNode after the panner's left and right outputs) feeds the overlay and tests.

const FORWARD = [0, 0, -1]; // WebXR: the viewer looks along -z, +y up
const UP = [0, 1, 0];

/** `v` rotated by the unit quaternion `q` (x, y, z, w: scalar last). */
export function rotate(q, v) {
  const [x, y, z, w] = q;
  const [vx, vy, vz] = v;
  // t = 2 q_vec x v; v' = v + w t + q_vec x t
  const tx = 2 * (y * vz - z * vy);
  const ty = 2 * (z * vx - x * vz);
  const tz = 2 * (x * vy - y * vx);
  return [vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)];
}

function setParam(param, value, ctx) {
  if (param.setTargetAtTime) param.setTargetAtTime(value, ctx.currentTime, 0.01);
  else param.value = value;
}

export class SpatialAudio {
  constructor() {
    this.ctx = null;
    this.stream = null;
    this.element = null; // Chromium plays a remote WebRTC stream into Web Audio only while a media element has it
    this.source = null;
    this.panner = null;
    this.gain = null;
    this.meters = null; // [left, right] AnalyserNodes
    this.position = [0, 1.6, -2]; // where the sound comes from (WebXR frame, m)
    this.volume = 1;
    this.muted = false;
    this.available = false; // the session sends sound (welcome.audio)
    this.blockedReason = null;
  }

  /** "none" (no sound in this session), "waiting" (no track yet), "blocked" (the browser waits for a click or key),
   * "muted" or "playing". */
  get state() {
    if (!this.available) return "none";
    if (!this.stream) return "waiting";
    if (!this.ctx || this.ctx.state !== "running") return "blocked";
    return this.muted ? "muted" : "playing";
  }

  /** A new session's welcome: whether it sends sound, and from where. */
  onWelcome(welcome) {
    this.available = Boolean(welcome.audio);
    if (welcome.audio?.position_m) this.position = welcome.audio.position_m.slice(0, 3);
    if (this.panner) this._placeSource();
  }

  /** The session's audio track (a MediaStream). */
  attach(stream) {
    this.stream = stream;
    if (!this.element) {
      this.element = new Audio();
      this.element.muted = true; // heard through Web Audio only
    }
    this.element.srcObject = stream;
    this.element.play().catch(() => {}); // muted: allowed without a gesture
    if (this.ctx) this._connectStream();
  }

  /** Start (or resume) the AudioContext: call from a user gesture. Resolves to the state. */
  async resume() {
    try {
      if (!this.ctx) this._build();
      if (this.ctx.state !== "running") await this.ctx.resume();
      this.blockedReason = null;
    } catch (e) {
      this.blockedReason = e.message;
    }
    return this.state;
  }

  setMuted(on) {
    this.muted = Boolean(on);
    this._applyGain();
  }

  setVolume(v) {
    this.volume = Math.min(1, Math.max(0, Number(v)));
    this._applyGain();
  }

  /** The listener at the viewer's pose: position (m) and orientation (x, y, z, w) in the WebXR frame. */
  setListener(position, orientation) {
    if (!this.ctx) return;
    const l = this.ctx.listener;
    const f = rotate(orientation, FORWARD);
    const u = rotate(orientation, UP);
    if (l.positionX) {
      setParam(l.positionX, position[0], this.ctx);
      setParam(l.positionY, position[1], this.ctx);
      setParam(l.positionZ, position[2], this.ctx);
      setParam(l.forwardX, f[0], this.ctx);
      setParam(l.forwardY, f[1], this.ctx);
      setParam(l.forwardZ, f[2], this.ctx);
      setParam(l.upX, u[0], this.ctx);
      setParam(l.upY, u[1], this.ctx);
      setParam(l.upZ, u[2], this.ctx);
    } else {
      l.setPosition(...position);
      l.setOrientation(...f, ...u);
    }
  }

  /** RMS level (0..1) of the panner's left and right outputs now: [left, right]; nulls before the context runs. */
  levels() {
    if (!this.meters || this.ctx.state !== "running") return [null, null];
    return this.meters.map((m) => {
      const data = new Float32Array(m.fftSize);
      m.getFloatTimeDomainData(data);
      let sum = 0;
      for (const v of data) sum += v * v;
      return Math.sqrt(sum / data.length);
    });
  }

  _build() {
    const ctx = (this.ctx = new AudioContext({ latencyHint: "interactive" }));
    this.panner = new PannerNode(ctx, {
      panningModel: "HRTF",
      distanceModel: "inverse",
      refDistance: 1,
      rolloffFactor: 1,
    });
    this.gain = ctx.createGain();
    const split = ctx.createChannelSplitter(2);
    this.meters = [ctx.createAnalyser(), ctx.createAnalyser()];
    this.panner.connect(this.gain).connect(ctx.destination);
    this.panner.connect(split);
    split.connect(this.meters[0], 0);
    split.connect(this.meters[1], 1);
    this._placeSource();
    this._applyGain();
    if (this.stream) this._connectStream();
  }

  _placeSource() {
    const [x, y, z] = this.position;
    if (this.panner.positionX) {
      this.panner.positionX.value = x;
      this.panner.positionY.value = y;
      this.panner.positionZ.value = z;
    } else {
      this.panner.setPosition(x, y, z);
    }
  }

  _applyGain() {
    if (this.gain) setParam(this.gain.gain, this.muted ? 0 : this.volume, this.ctx);
  }

  _connectStream() {
    if (this.source) this.source.disconnect();
    this.source = this.ctx.createMediaStreamSource(this.stream);
    this.source.connect(this.panner);
  }
}
