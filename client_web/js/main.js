// The vvcast page: wires the connection, the desktop and XR head poses, the displayed-frame reports, the stats
// overlay, trace recording and replay. Everything a script or test may read or drive is on window.vvcast
// (see docs/client.md). Clock: performance.now() ms for every t_ms sent (clock.js).

import { SpatialAudio } from "./audio.js";
import { wireAudioControls } from "./audio_controls.js";
import { clientToUnixMs, nowMs } from "./clock.js";
import { Connection, socketUrl } from "./connection.js";
import { DesktopControl } from "./desktop_control.js";
import { DesktopViewport } from "./desktop_viewport.js";
import { FrameWatcher } from "./frame_watcher.js";
import { blockSidePx, N_BLOCKS } from "./frametag.js";
import { GraphData } from "./graph_data.js";
import { XRHud } from "./hud.js";
import { FrameMetaStore, PoseHistory } from "./pose_history.js";
import { angleBetweenDeg, distance3 } from "./quat.js";
import { RollingWindow } from "./rolling.js";
import { createOverlay } from "./stats_overlay.js";
import { EYE_HEIGHT_M } from "./protocol_constants.js";
import { parseTrace, TracePlayer, TraceRecorder } from "./trace.js";
import { decodeDepth } from "./viewport.js";
import { supportedModes, XRMode } from "./xr_session.js";

const params = new URLSearchParams(location.search);
// The token stays in `params` for the session socket, but leaves the address bar and the history at once (with
// the server's Referrer-Policy: no-referrer, it is never sent on either).
if (params.has("token")) {
  const shown = new URLSearchParams(location.search);
  shown.delete("token");
  const query = shown.toString();
  history.replaceState(history.state, "", `${location.pathname}${query ? `?${query}` : ""}${location.hash}`);
}
const SHOWN_LOG_LIMIT = 5000;

function numParam(name, fallback) {
  const v = params.get(name);
  if (v === null || v === "") return fallback;
  const n = Number(v);
  if (!Number.isFinite(n)) throw new Error(`URL parameter ${name}=${v} is not a number`);
  return n;
}

/** The client's reprojection methods: `?reprojection=` and the stats overlay. */
export const REPROJECTION_METHODS = ["none", "rotation", "depth"];

function reprojectionParam() {
  const v = params.get("reprojection") ?? "rotation";
  if (!REPROJECTION_METHODS.includes(v)) {
    throw new Error(`URL parameter reprojection=${v} is not one of ${REPROJECTION_METHODS.join(", ")}`);
  }
  return v;
}

function even(x) {
  return 2 * Math.round(x / 2);
}

class App {
  constructor() {
    this.video = document.getElementById("stream");
    this.stats = {
      connected: false,
      connectionState: "idle",
      connectionDetail: "",
      session: null,
      sessions: 0,
      reconnectAttempts: 0,
      mode: "desktop",
      framesShown: 0,
      framesPresented: 0,
      videoCallbacks: 0,
      tagErrors: 0,
      framesOutOfOrder: 0,
      tagsStale: 0,
      lastFrame: null,
      fps: null,
      m2pMs: null,
      m2pServerMs: null,
      m2pLocalMs: null,
      lookAheadMs: null,
      registrationErrorDeg: null,
      registrationErrorM: null,
      bitrateKbps: null,
      predictor: null,
      predictors: [],
      serverFps: null,
      rttMs: null,
      clockOffsetMs: null,
      posesSent: 0,
      posesVia: { datachannel: 0, websocket: 0 }, // how the poses went (the data channel once it is open)
      pose: null,
      reprojection: true,
      reprojectionMethod: "rotation",
      framesRefused: 0, // frames whose content boxes or depth grid could not be used: not drawn
      lastRefusal: null,
      viewport: false, // the frame shown has a content viewport
      hud: params.get("hud") === "1",
      blendMode: null,
      recording: false,
      recordedPoses: 0,
      trace: null,
      lastError: null,
      errors: 0,
    };
    this.shownLog = [];
    this.metaStore = new FrameMetaStore();
    this.history = new PoseHistory();
    this.recorder = new TraceRecorder();
    this.player = null;
    this.playerStartMs = 0;
    this.reprojectionMethod = reprojectionParam();
    this.reprojection = this.reprojectionMethod !== "none";
    this.stats.reprojectionMethod = this.reprojectionMethod;
    this.stats.reprojection = this.reprojection;
    this.eyeSizePx = null; // one eye's size as hello asked it: the content viewport's eye pixels
    this.streamEyes = 1; // the eyes of the session asked for last (its hello): its frame messages' eye count
    // Which session the <video>'s stream belongs to: the generation is bumped for every new session (its hello, or
    // a restart about to send one) and the track takes it when it comes; until then the element still shows the
    // last session's frozen frames, rendered for other eyes and numbered from another count (videoIsCurrent).
    this.streamGeneration = 0;
    this.trackGeneration = -1;
    this.helloDepth = false;
    this.freezeVideo = false;
    this.seq = 0;
    this.predictorChoice = params.get("predictor");
    this.lastShownFrame = null;
    this.xrStartInfo = null;
    this.windows = {
      presented: new RollingWindow(1000),
      m2p: new RollingWindow(1000),
      regDeg: new RollingWindow(1000),
      regM: new RollingWindow(1000),
    };
    this._lastPresented = 0;
    this.graphs = new GraphData(); // the live plots' series (overlay and XR HUD)
    this.lastPresentedFrame = null; // {frame, presentationMs} of the newest video frame the page got
    this.desktopSize = [numParam("w", 640), numParam("h", 480)];
    this.eyeHeight = numParam("eye_h", 480);
    this.control = new DesktopControl(this.video, {
      position: [numParam("x", 0), numParam("y", EYE_HEIGHT_M), numParam("z", 0)],
      yawDeg: numParam("yaw", 0),
      pitchDeg: numParam("pitch", 0),
    });
    this.xr = new XRMode(this);
    this.hud = new XRHud(this);
    this.hud.set(this.stats.hud);
    this.xr.hud = this.hud;
    this.watcher = new FrameWatcher(this.video, (info) => this.onVideoFrame(info));
    this.audio = new SpatialAudio(); // the content's sound at the figure (audio.js)
    this.connection = new Connection({
      url: socketUrl(location, params.get("token")),
      hello: () => {
        this.newStreamGeneration(); // a hello goes out: a new session, whose track is yet to come
        return this.buildHello();
      },
      on: {
        state: (state, detail) => this.onState(state, detail),
        welcome: (msg) => this.onWelcome(msg),
        frame: (msg) => this.onFrameMeta(msg),
        stats: (msg) => this.onServerStats(msg),
        error: (msg) => this.onError(msg),
        track: (stream) => this.onTrack(stream),
        audio: (stream) => this.audio.attach(stream),
        rtt: (rtt, offset) => {
          this.stats.rttMs = rtt;
          this.stats.clockOffsetMs = offset;
        },
      },
    });
    this.overlay = createOverlay(this, params.get("stats") === "1");
    this.desktopViewport = new DesktopViewport(this.video);
    this.refreshSound = wireAudioControls(this.audio);
  }

  /** A frame message: kept for its video frame, with the eye count of the session that sent it. */
  onFrameMeta(msg) {
    msg.eyes = this.streamEyes;
    this.metaStore.add(msg);
    this.lastMetaHasViewport = Array.isArray(msg.viewport);
  }

  /** Decode a frame's depth grid once, when the frame is about to be drawn by depth (most frame messages are never
   * drawn): synchronous, so the grids are there for this XR frame (`msg.depthGrids`), or `msg.depthError`. */
  decodeDepthOf(msg) {
    if (!msg?.depth || msg.depthGrids || msg.depthError) return;
    try {
      msg.depthGrids = decodeDepth(msg.depth, msg.eyes ?? this.streamEyes);
    } catch (e) {
      msg.depthError = e.message;
    }
  }

  /** A new session is about to be asked for: the <video> shows the last one's frames until its track comes. */
  newStreamGeneration() {
    this.streamGeneration++;
  }

  /** Whether the <video>'s frames are the current session's (its track came after its hello). */
  videoIsCurrent() {
    return this.trackGeneration === this.streamGeneration;
  }

  /** Frame `n` was not drawn: its content boxes or depth grid could not be used (`reason`, one line). */
  onFrameRefused(n, reason) {
    this.stats.framesRefused++;
    this.stats.lastRefusal = `frame ${n}: ${reason}`;
    console.warn(`vvcast: frame ${n} refused: ${reason}`);
  }

  start() {
    this.watcher.start();
    this.connection.start();
    setInterval(() => this.connection.ready && this.connection.ping(), 2000);
    setInterval(() => this.refreshStats(), 250);
    const loop = () => {
      requestAnimationFrame(loop);
      if (!this.xr.session) this.desktopFrame();
    };
    requestAnimationFrame(loop);
  }

  /** The hello the next session sends (pure: pages and tests may call it to look; the connection's hello
   * callback is what starts a new stream generation). */
  buildHello() {
    const hello = { client: "browser", convention: "webxr", codec: params.get("codec") ?? "vp8" };
    if (this.predictorChoice) hello.predictor = this.predictorChoice;
    const xr = this.xrStartInfo;
    if (xr) {
      // the eyes at the XR viewport's full resolution (`?scale=` asks for less; `?eye_h=` a fixed
      // height, as before), the display's frame rate, adaptation on unless `?adapt=0`
      const eyeH = params.has("eye_h") ? this.eyeHeight : even(xr.viewportHeight);
      const minW = N_BLOCKS * blockSidePx(eyeH);
      const eyeW = Math.max(minW, even((eyeH * xr.viewportWidth) / xr.viewportHeight));
      hello.client = "webxr";
      hello.width = eyeW * Math.min(2, xr.views.length);
      hello.height = eyeH;
      hello.views = xr.views.slice(0, 2);
      const scale = numParam("scale", 1);
      if (scale > 0 && scale < 1) hello.scale = scale;
      if (xr.frameRate) hello.fps = xr.frameRate;
      // foveated encoding (docs/foveation.md), as ALVR and CloudXR clients do; `?foveation=0` asks for whole frames
      if (params.get("foveation") !== "0") hello.foveation = true;
      this.eyeSizePx = [eyeW, eyeH];
      this.streamEyes = Math.min(2, xr.views.length);
    } else {
      [hello.width, hello.height] = this.desktopSize;
      this.eyeSizePx = this.desktopSize.slice();
      this.streamEyes = 1;
    }
    // `?viewport=1`: only the content's box of each eye (docs/client.md; whole eyes until the seen-picture score
    // says boxes serve the viewer better), with its depth when reprojecting by it
    if (params.get("viewport") === "1") hello.content_viewport = true;
    this.helloDepth = this.reprojectionMethod === "depth";
    if (this.helloDepth) hello.depth = true;
    if (params.get("adapt") === "0") hello.adapt = false; // the asked size and rate, whatever the box can do
    // `?prefer=resolution`: when the box cannot keep up, the frame rate gives way first (down to 0.55 of it;
    // the XR compositor re-shows frames at the display's rate), docs/protocol.md hello.prefer
    if (params.get("prefer") === "resolution") hello.prefer = "resolution";
    return hello;
  }

  // ---- connection events
  onState(state, detail) {
    this.stats.connectionState = state;
    this.stats.connectionDetail = detail;
    this.stats.reconnectAttempts = this.connection.reconnects;
    this.stats.connected = this.connection.connected;
    this.overlay.status();
  }

  onWelcome(msg) {
    this.audio.onWelcome(msg);
    this.stats.session = msg.session;
    this.stats.sessions++;
    this.stats.predictor = msg.predictor ?? null;
    this.stats.predictors = msg.predictors ?? [];
    this.stats.serverFps = msg.fps ?? null;
    this.stats.m2pServerMs = null;
    this.lastShownFrame = null;
    this.xr.currentFrame = null; // frame numbers start again in a new session
    this.metaStore.clear();
    this.graphs.onWelcome(msg, nowMs());
    this.overlay.predictors();
  }

  onServerStats(msg) {
    this.stats.serverFps = msg.fps ?? this.stats.serverFps;
    if (msg.m2p_ms && msg.m2p_ms.n > 0 && Number.isFinite(msg.m2p_ms.p50)) this.stats.m2pServerMs = msg.m2p_ms.p50;
    if (Number.isFinite(msg.lookahead_ms)) this.stats.serverLookAheadMs = msg.lookahead_ms;
    if (msg.predictor) this.stats.predictor = msg.predictor;
    this.stats.server = msg;
    this.graphs.onStats(msg, nowMs());
  }

  onError(msg) {
    this.stats.errors++;
    this.stats.lastError = `${msg.code}: ${msg.reason ?? ""}${msg.ref ? ` (${msg.ref})` : ""}`;
    console.warn("vvcast:", this.stats.lastError);
    this.overlay.status();
  }

  onTrack(stream) {
    this.trackGeneration = this.streamGeneration;
    this.video.srcObject = stream;
    this.video.onresize = () => this.overlay.placeTagMask();
    this.watcher.resetCounters();
    this.video.play().catch((e) => this.onError({ code: "client_video", reason: e.message }));
  }

  // ---- poses
  sendPose(tMs, position, orientation) {
    this.audio.setListener(position, orientation); // the sound follows the head at once (audio.js)
    this.history.add(tMs, position, orientation);
    this.stats.pose = { position, orientation };
    if (this.stats.recording && this.recorder.add(clientToUnixMs(tMs), position, orientation)) {
      this.stats.recordedPoses = this.recorder.length;
    }
    if (!this.connection.ready) return;
    this.connection.sendPose({ type: "pose", seq: ++this.seq, t_ms: tMs, position, orientation });
    this.stats.posesSent++;
  }

  desktopFrame() {
    const t = nowMs();
    let pose;
    if (this.player) {
      const s = this.player.sample(t - this.playerStartMs);
      this.stats.trace.elapsedMs = Math.min(t - this.playerStartMs, this.player.durationMs);
      this.stats.trace.done = s.done;
      const o = this.playerOffset;
      pose = { position: [s.position[0] + o[0], s.position[1] + o[1], s.position[2] + o[2]], orientation: s.orientation };
    } else {
      pose = this.control.update(t);
    }
    this.sendPose(t, pose.position, pose.orientation);
  }

  // ---- displayed frames
  onVideoFrame(info) {
    this.stats.videoCallbacks++;
    const d = info.presentedFrames - this._lastPresented;
    if (d > 0 && !this.xr.session) this.windows.presented.push(nowMs(), d);
    this._lastPresented = info.presentedFrames;
    this.stats.framesPresented = info.presentedFrames;
    if (info.frame === null) {
      this.stats.tagErrors++;
      return;
    }
    this.lastPresentedFrame = { frame: info.frame, presentationMs: info.presentationMs };
    if (this.xr.session) return; // in XR, the XR frame loop reports what it draws
    if (this.lastShownFrame !== null && info.frame <= this.lastShownFrame) {
      // a decoder shows frames in order: a number not above the last one is a stale tag, never a new frame
      this.stats.tagsStale++;
      return;
    }
    const meta = this.metaStore.get(info.frame);
    try {
      // a frame whose metadata is late in a session of boxes keeps the last one drawn, never the packed video
      if (meta || !this.lastMetaHasViewport) this.desktopViewport.show(meta, ...this.eyeSizePx ?? this.desktopSize);
      else this.desktopViewport.canvas.hidden = false;
    } catch (e) {
      this.desktopViewport.canvas.hidden = false; // the previous frame stays
      this.onFrameRefused(info.frame, e.message);
      return;
    }
    this.stats.viewport = this.desktopViewport.active;
    this.reportShown(info.frame, info.displayMs, null);
  }

  /** Frame `frame` reached the display at client time `tMs`; `truePose` is the head pose then, if known. */
  reportShown(frame, tMs, truePose) {
    this.connection.send({ type: "shown", frame, t_ms: tMs });
    if (this.lastShownFrame !== null && frame <= this.lastShownFrame) this.stats.framesOutOfOrder++;
    this.lastShownFrame = frame;
    this.stats.framesShown++;
    if (this.xr.session) this.windows.presented.push(nowMs(), 1); // XR: frames drawn into the layer
    this.stats.lastFrame = frame;
    this.shownLog.push({ frame, tMs, session: this.stats.session });
    if (this.shownLog.length > SHOWN_LOG_LIMIT) this.shownLog.splice(0, this.shownLog.length - SHOWN_LOG_LIMIT);
    const meta = this.metaStore.get(frame);
    const presented = this.lastPresentedFrame?.frame === frame ? this.lastPresentedFrame.presentationMs : null;
    if (!meta) {
      this.graphs.onShown({ shownMs: tMs, meta: null });
      return;
    }
    const now = nowMs();
    this.windows.m2p.push(now, tMs - meta.pose_t_ms);
    if (Number.isFinite(meta.lookahead_ms)) this.stats.lookAheadMs = meta.lookahead_ms;
    const actual = truePose ?? this.history.at(tMs);
    let reg = null;
    if (actual && meta.orientation && meta.position) {
      reg = { deg: angleBetweenDeg(meta.orientation, actual.orientation), m: distance3(meta.position, actual.position) };
      this.windows.regDeg.push(now, reg.deg);
      this.windows.regM.push(now, reg.m);
    }
    this.graphs.onShown({ shownMs: tMs, meta, presentedMs: presented, clockOffsetMs: this.clientMinusServerMs(), reg });
  }

  /** Client clock minus server clock (ms): the server's estimate from its stats, else the page's own ping. */
  clientMinusServerMs() {
    const server = this.stats.server?.clock_offset_ms;
    if (Number.isFinite(server)) return server;
    return Number.isFinite(this.stats.clockOffsetMs) ? -this.stats.clockOffsetMs : null;
  }

  /** The live plots' clock (performance.now(), as every t_ms). */
  graphsNowMs() {
    return nowMs();
  }

  refreshStats() {
    const now = nowMs();
    const s = this.stats;
    s.connected = this.connection.connected;
    s.fps = this.connection.connected ? this.windows.presented.ratePerS(now) : 0;
    s.m2pLocalMs = this.windows.m2p.median(now);
    s.m2pMs = s.m2pServerMs ?? s.m2pLocalMs;
    if (s.lookAheadMs === null && Number.isFinite(s.serverLookAheadMs)) s.lookAheadMs = s.serverLookAheadMs;
    s.registrationErrorDeg = this.windows.regDeg.median(now);
    s.registrationErrorM = this.windows.regM.median(now);
    s.bitrateKbps = this.connection.bitrateKbps;
    s.posesVia = { ...this.connection.posesVia };
    s.sound = this.audio.state; // "none", "waiting", "blocked", "muted" or "playing" (audio.js)
    s.reprojection = this.reprojection;
    s.reprojectionMethod = this.reprojectionMethod;
    s.viewport = this.xr.session ? Boolean(this.xr.currentPlacement) : this.desktopViewport.active;
    s.mode = this.xr.session ? this.xr.mode : "desktop";
    s.blendMode = this.xr.session ? this.xr.blendMode : null;
    this.graphs.onTick(now, { fps: s.fps, bitrateKbps: s.bitrateKbps, connected: s.connected });
    this.overlay.update();
  }

  // ---- actions (buttons, overlay and window.vvcast)
  setPredictor(name) {
    this.predictorChoice = name;
    this.connection.send({ type: "set_predictor", name });
  }

  /** Reprojection: a method name ("none" | "rotation" | "depth"), or true (rotation) / false (none). Depth needs
   * the server's depth grids: a new session is started to ask for them. */
  setReprojection(on) {
    const method = typeof on === "string" ? on : on ? "rotation" : "none";
    if (!REPROJECTION_METHODS.includes(method)) throw new Error(`reprojection ${method} is not one of ${REPROJECTION_METHODS.join(", ")}`);
    this.reprojectionMethod = method;
    this.reprojection = method !== "none";
    this.stats.reprojection = this.reprojection;
    this.stats.reprojectionMethod = method;
    if ((method === "depth") !== this.helloDepth && this.connection.ready) {
      this.newStreamGeneration();
      this.connection.restart();
    }
    this.overlay.update();
  }

  /** The stats HUD inside the headset (hud.js): on or off; the controller's B/Y button toggles it too. */
  setHud(on) {
    this.hud.set(on);
    this.stats.hud = this.hud.enabled;
    this.overlay.update();
  }

  onHudToggled(on) {
    this.stats.hud = on;
  }

  startRecording() {
    this.recorder.clear();
    this.stats.recording = true;
    this.stats.recordedPoses = 0;
    this.overlay.update();
  }

  stopRecording() {
    this.stats.recording = false;
    this.overlay.update();
    return this.recorder.length;
  }

  traceCSV() {
    return this.recorder.toCSV();
  }

  /** Save the recorded trace as a file (the browser's download). */
  downloadTrace() {
    const blob = new Blob([this.recorder.toCSV()], { type: "text/csv" });
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    const stamp = new Date().toISOString().replace(/[:.]/g, "-").slice(0, 19);
    a.download = `vvcast-trace-${stamp}.csv`;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    return a.download;
  }

  /**
   * Replay a HoloLens raw trace (CSV text) as the head motion, at its own timing. Positions are moved so that the
   * trace starts where the desktop head stands now (recorded traces start near the origin, the figure stands at
   * eye height); orientations are played as recorded.
   */
  loadTrace(text, name = "trace") {
    const samples = parseTrace(text, name);
    const here = this.control.position;
    this.playerOffset = [0, 1, 2].map((i) => here[i] - samples[0].position[i]);
    this.player = new TracePlayer(samples);
    this.playerStartMs = nowMs();
    this.stats.trace = { name, poses: samples.length, durationMs: this.player.durationMs, elapsedMs: 0, done: false,
      offsetM: this.playerOffset };
    this.overlay.update();
    return this.stats.trace;
  }

  /** Stop a trace replay; the mouse and keys take over from the trace's last pose. */
  stopTrace() {
    const p = this.stats.pose;
    if (this.player && p) {
      this.control.position = p.position.slice();
      const [x, y, z, w] = p.orientation; // yaw and pitch (YX order) of the last pose
      this.control.yawDeg = (Math.atan2(2 * (w * y + x * z), 1 - 2 * (x * x + y * y)) * 180) / Math.PI;
      this.control.pitchDeg = (Math.asin(Math.max(-1, Math.min(1, 2 * (w * x - y * z)))) * 180) / Math.PI;
    }
    this.player = null;
    this.stats.trace = null;
    this.overlay.update();
  }

  async enterXR(mode) {
    this.audio.resume(); // in the gesture that enters XR: the browser lets the sound start
    let canvas = this.xrCanvas;
    if (!canvas) canvas = this.xrCanvas = document.createElement("canvas");
    await this.xr.enter(mode, canvas);
  }

  async exitXR() {
    await this.xr.exit();
  }

  // ---- XR mode callbacks (xr_session.js)
  onXRStart(info) {
    this.xrStartInfo = info;
    this.desktopViewport.hide(); // the XR layer draws the boxes
    this.newStreamGeneration(); // the desktop session's frames are not drawn in the headset
    this.connection.restart(); // a new session whose hello carries the eye views
  }

  onXREnd() {
    this.xrStartInfo = null;
    this.hud.cancelReadBacks("the XR session ended");
    this.newStreamGeneration();
    this.connection.restart();
    this.overlay.update();
  }
}

async function installEmulator(name) {
  const iwer = await import("../node_modules/iwer/build/iwer.module.js");
  let config = iwer[name];
  if (!config || typeof config !== "object" || !config.supportedSessionModes) {
    throw new Error(`xr_emulator=${name} is not one of iwer's device configs (e.g. metaQuest3)`);
  }
  const blend = params.get("xr_blend");
  if (blend) config = { ...config, environmentBlendModes: { ...config.environmentBlendModes, "immersive-ar": blend } };
  const device = new iwer.XRDevice(config, { stereoEnabled: true });
  device.installRuntime({ forceInstall: true });
  return device;
}

async function boot() {
  const status = document.getElementById("status");
  try {
    const api = { ready: false };
    window.vvcast = api;
    if (params.get("xr_emulator")) api.xrDevice = await installEmulator(params.get("xr_emulator"));
    const app = new App();
    Object.assign(api, {
      app,
      stats: app.stats,
      shownLog: app.shownLog,
      frameMeta: (n) => app.metaStore.get(n),
      setPredictor: (n) => app.setPredictor(n),
      setReprojection: (on) => app.setReprojection(on),
      setHud: (on) => app.setHud(on),
      hudReadBack: () => app.hud.readBack(),
      hud: app.hud,
      graphs: app.graphs,
      setFreezeVideo: (on) => (app.freezeVideo = Boolean(on)),
      startRecording: () => app.startRecording(),
      stopRecording: () => app.stopRecording(),
      traceCSV: () => app.traceCSV(),
      downloadTrace: () => app.downloadTrace(),
      loadTrace: (text, name) => app.loadTrace(text, name),
      stopTrace: () => app.stopTrace(),
      enterXR: (mode) => app.enterXR(mode),
      exitXR: () => app.exitXR(),
      xrReadBack: () => app.xr.readBack(),
      xr: app.xr,
      control: app.control,
      connection: app.connection,
      audio: app.audio,
    });
    app.start();
    app.overlay.xrButtons(await supportedModes());
    api.ready = true;
  } catch (e) {
    status.textContent = `vvcast cannot start: ${e.message}`;
    status.classList.add("bad");
    console.error(e);
  }
}

boot();
