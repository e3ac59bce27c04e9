// WebXR mode: an immersive session whose every XR frame sends the viewer pose (WebXR convention), reads which
// video frame is current (its tag), reports it as `shown` at the XR frame's predicted display time, and draws
// each eye's half of the side-by-side stereo video, reprojected from the rendered-for pose to the current one
// (app.reprojectionMethod: "none", "rotation" or "depth"). A frame with a content viewport draws each
// eye's box at its place and nothing elsewhere; a frame whose boxes or depth grid cannot be used is refused:
// dropped (the previous frame stays), counted in stats.framesRefused and logged. Only the current session's video
// frames are drawn: after a restart (entering XR is one) the <video> shows the last session's frozen frames until the
// new track comes, and they were rendered for other eyes (a desktop session's one eye, its depth grid one grid).

import * as mat4 from "../node_modules/gl-matrix/esm/mat4.js";
import * as vec3 from "../node_modules/gl-matrix/esm/vec3.js";
import { decodeTag, stripSizePx } from "./frametag.js";
import { EYE_HEIGHT_M } from "./protocol_constants.js"; // assumed where the device has no floor-level space
import { filledDepth, meshVertices } from "./depth_mesh.js";
import { identityMatrix, projectedCorners, reprojectionMatrix } from "./reprojection.js";
import { checkDepthShape, parseViewport } from "./viewport.js";

/** A video frame that could be shown only this long (ms) after the time it was rendered for (`target_t_ms`: its
 * pose's time + the look-ahead) is dropped: in MR a late frame is a wrong image (the previous one stays,
 * reprojected). A backlog (after a freeze) is dropped; the steady delay the look-ahead follows is not. */
export const LATE_DROP_MS = 150;
/** Nor is one rendered from a pose older than this (ms) when shown: after an uplink stall (TCP's retransmission
 * backoff after a blackout) a frame can be on time for its target yet predicted far beyond any horizon. */
export const MAX_POSE_AGE_MS = 500;
/** At most this many video frames are kept aside waiting for their metadata (content boxes need it to be placed). */
const STASHED = 3;

/** The display rate to run at: `wanted` (`?fps=`) if the device offers it, else the highest it offers (at most
 * 120 Hz); null when the device does not say (the session runs at its default). */
export function pickFrameRate(supported, wanted) {
  const rates = Array.from(supported ?? []).filter((r) => Number.isFinite(r) && r > 0);
  if (!rates.length) return null;
  if (wanted && rates.includes(wanted)) return wanted;
  const capped = rates.filter((r) => r <= 120);
  return Math.max(...(capped.length ? capped : rates));
}

/** After this long (ms) without a requestVideoFrameCallback, the XR loop reads the tag on every XR frame. */
const RVFC_SILENT_MS = 250;

/** Which immersive modes this browser offers: a subset of ["immersive-vr", "immersive-ar"]. */
export async function supportedModes() {
  if (!navigator.xr) return [];
  const out = [];
  for (const mode of ["immersive-vr", "immersive-ar"]) {
    try {
      if (await navigator.xr.isSessionSupported(mode)) out.push(mode);
    } catch {
      /* not supported */
    }
  }
  return out;
}

/** The eye views for `hello`: projection (column-major) and the eye's offset from the head, in head axes (m). */
export function helloViews(viewerPose) {
  const headInv = mat4.invert(mat4.create(), viewerPose.transform.matrix);
  return viewerPose.views.map((view) => {
    const p = view.transform.position;
    const local = vec3.transformMat4(vec3.create(), vec3.fromValues(p.x, p.y, p.z), headInv);
    return {
      projection: Array.from(view.projectionMatrix),
      eye_offset_m: Array.from(local, (v) => Math.round(v * 1e6) / 1e6),
    };
  });
}

/** local-floor when the device has it, else local moved down by an eye height, so the figure is at eye level. */
async function floorSpace(session) {
  try {
    return await session.requestReferenceSpace("local-floor");
  } catch {
    const local = await session.requestReferenceSpace("local");
    return local.getOffsetReferenceSpace(new XRRigidTransform({ x: 0, y: -EYE_HEIGHT_M, z: 0 }));
  }
}

function xyzw(o) {
  return [o.x, o.y, o.z, o.w];
}

export class XRMode {
  /**
   * @param {object} app  the page: video, metaStore, stats, reprojection (bool), freezeVideo (bool),
   *   onXRStart({views, eyeWidth, eyeHeight, blendMode}), onXREnd(), sendPose(tMs, p, q), reportShown(frame, tMs, meta, pose)
   */
  constructor(app) {
    this.app = app;
    this.session = null;
    this.mode = null;
    this.blendMode = null;
    this.gl = null;
    this.renderer = null;
    this.refSpace = null;
    this.renderedViews = null; // the views sent in hello (their projections are what the server rendered with)
    this.currentFrame = null; // tag number of the frame in the texture
    this.xrFrames = 0;
    this.lastCorners = null;
    this.lastReproject = null;
    this._readbacks = [];
    this._lastCallbacks = -1;
    this._lastCallbackMs = -Infinity;
    this._tagCanvas = document.createElement("canvas");
    this._tagCtx = this._tagCanvas.getContext("2d", { willReadFrequently: true });
  }

  async enter(mode, canvas) {
    const session = await navigator.xr.requestSession(mode, { optionalFeatures: ["local-floor"] });
    const { XRVideoRenderer } = await import("./xr_renderer.js");
    const gl = canvas.getContext("webgl2", { xrCompatible: true, alpha: true, antialias: false });
    if (!gl) throw new Error("WebGL2 is not available: the XR mode needs it to draw the video");
    await gl.makeXRCompatible();
    session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl, { alpha: true, antialias: false }) });
    this.refSpace = await floorSpace(session);
    // the display's own frame rate: the highest offered, asked for where the browser lets us
    const wanted = Number(new URLSearchParams(location.search).get("fps")) || null;
    const rate = pickFrameRate(session.supportedFrameRates, wanted);
    if (rate !== null && session.updateTargetFrameRate && rate !== session.frameRate) {
      try {
        await session.updateTargetFrameRate(rate);
      } catch {
        /* the device keeps its default */
      }
    }
    this.frameRate = session.frameRate ?? rate ?? null;
    this.framesDroppedLate = 0;
    this.framesRefused = 0;
    this.session = session;
    this.mode = mode;
    this.blendMode = session.environmentBlendMode ?? (mode === "immersive-ar" ? "alpha-blend" : "opaque");
    this.gl = gl;
    this.renderer = this.renderer && this.renderer.gl === gl ? this.renderer : new XRVideoRenderer(gl);
    this.renderedViews = null;
    this.currentFrame = null;
    this.currentPlacement = null;
    this._stashed = []; // video frames waiting for their metadata: {n, texture, width, height, eyeCount}
    this._spares = this._spares ?? []; // textures to stash into
    this.xrFrames = 0;
    session.addEventListener("end", () => {
      this.session = null;
      this._readbacks.splice(0).forEach((r) => r.reject(new Error("the XR session ended")));
      this.app.onXREnd();
    });
    session.requestAnimationFrame((t, f) => this._onFrame(t, f));
  }

  async exit() {
    if (this.session) await this.session.end();
  }

  /**
   * The foveation layout (docs/foveation.md) of the frame in the texture: its metadata's, or, when that has not
   * arrived yet (the video can overtake the WebSocket), the last one seen if it describes a frame of the texture's
   * size; null for a whole frame.
   */
  _layoutFor(meta) {
    if (meta) this._lastLayout = meta.foveation ?? null;
    const layout = this._lastLayout ?? null;
    const r = this.renderer;
    if (!layout || layout.packed[0] * layout.views !== r.videoW || layout.packed[1] !== r.videoH) return null;
    return layout;
  }

  /** Resolve with what the next XR frame drew in each eye (readPixels must run inside the XR frame callback). */
  readBack() {
    return new Promise((resolve, reject) => this._readbacks.push({ resolve, reject }));
  }

  /**
   * The placements of a new video frame's boxes (Map eye -> {box, video, eyeW, eyeH}), null for whole eyes; throws
   * (one line) when the frame's viewport or depth grid cannot be used with the eyes asked for and this video size.
   */
  _placementFor(meta, video, eyeCount) {
    if (!meta) return null;
    if (meta.depth) checkDepthShape(meta.depth, eyeCount);
    if (this.app.reprojectionMethod === "depth") this.app.decodeDepthOf(meta); // synchronous: refused before drawn
    if (meta.depthError) throw new Error(meta.depthError);
    const eye = this.app.eyeSizePx;
    const boxes = parseViewport(meta.viewport, eyeCount, eye?.[0] ?? 0, eye?.[1] ?? 0, video.videoWidth, video.videoHeight,
      meta.foveation);
    if (!boxes) return null;
    for (const p of boxes.values()) Object.assign(p, { eyeW: eye[0], eyeH: eye[1] });
    return boxes;
  }

  /**
   * A new video frame came before its metadata in a session of content boxes (the video can overtake the
   * WebSocket): it is copied aside (at most STASHED of them) and shown when its metadata comes, placed by it (or
   * refused); older ones are dropped then. Frames of a session without boxes are shown at once, as before.
   */
  _showStashed(timeMs, poseNow) {
    const app = this.app;
    for (let k = this._stashed.length - 1; k >= 0; k--) {
      const s = this._stashed[k];
      const meta = app.metaStore.get(s.n);
      if (!meta) continue;
      const dropped = this._stashed.splice(0, k + 1);
      this._spares.push(...dropped.slice(0, -1));
      if (this.currentFrame !== null && s.n <= this.currentFrame) return;
      try {
        const placement = this._placementFor(meta, { videoWidth: s.width, videoHeight: s.height }, s.eyeCount);
        this._spares.push(this.renderer.adopt(s));
        this.currentFrame = s.n;
        this.currentPlacement = placement;
        app.reportShown(s.n, timeMs, poseNow);
      } catch (e) {
        this._spares.push(s);
        this._refuse(s.n, e.message);
      }
      return;
    }
  }

  _refuse(n, reason) {
    if (n === this._lastRefused) return;
    this._lastRefused = n;
    this.framesRefused++;
    this.app.onFrameRefused(n, reason);
  }

  _readTag(video) {
    const w = video.videoWidth;
    const h = video.videoHeight;
    if (!w || !h) return null;
    const s = stripSizePx(h);
    if (w < s.width) return null;
    if (this._tagCanvas.width !== s.width || this._tagCanvas.height !== s.height) {
      this._tagCanvas.width = s.width;
      this._tagCanvas.height = s.height;
    }
    this._tagCtx.drawImage(video, 0, 0, s.width, s.height, 0, 0, s.width, s.height);
    return decodeTag(this._tagCtx.getImageData(0, 0, s.width, s.height).data, s.width, s.height, h, w);
  }

  _onFrame(timeMs, frame) {
    const session = frame.session;
    if (session !== this.session) return;
    session.requestAnimationFrame((t, f) => this._onFrame(t, f));
    this.xrFrames++;
    const pose = frame.getViewerPose(this.refSpace);
    const layer = session.renderState.baseLayer;
    if (!pose) return;
    const app = this.app;
    const position = [pose.transform.position.x, pose.transform.position.y, pose.transform.position.z];
    const orientation = xyzw(pose.transform.orientation);
    if (this.renderedViews === null) {
      this.renderedViews = helloViews(pose);
      const vp = layer.getViewport(pose.views[0]);
      app.onXRStart({ views: this.renderedViews, viewportWidth: vp.width, viewportHeight: vp.height,
        blendMode: this.blendMode, frameRate: session.frameRate ?? this.frameRate });
    }
    app.sendPose(timeMs, position, orientation);

    // Which video frame is current: decode its tag; upload it when it changed. While requestVideoFrameCallback
    // reports new frames, read only after one (the XR loop runs at 60-90 Hz, the video at 30); where it goes
    // silent in immersive mode (some browsers pause it), read on every XR frame.
    const video = app.video;
    const callbacks = app.watcher.callbacks;
    let newVideoFrame = callbacks !== this._lastCallbacks;
    if (newVideoFrame) {
      this._lastCallbacks = callbacks;
      this._lastCallbackMs = timeMs;
    } else if (!(timeMs - this._lastCallbackMs < RVFC_SILENT_MS)) {
      newVideoFrame = true;
    }
    if (newVideoFrame && !app.freezeVideo && video.readyState >= 2 && app.videoIsCurrent()) {
      const n = this._readTag(video);
      const late = n === null ? null : app.metaStore.get(n);
      // no metadata while the WebSocket has been silent this long: after an outage the video (UDP) is back before
      // TCP's backed-off retransmissions, and such frames were rendered from poses older than the outage
      const unverifiable = n !== null && !late && app.connection.silentMs() > MAX_POSE_AGE_MS;
      if (unverifiable || (late && ((Number.isFinite(late.target_t_ms) && timeMs - late.target_t_ms > LATE_DROP_MS)
          || (Number.isFinite(late.pose_t_ms) && timeMs - late.pose_t_ms > MAX_POSE_AGE_MS)))) {
        if (n !== this._lastLate) this.framesDroppedLate++; // not shown: the previous frame stays
        this._lastLate = n;
      } else if (n !== null && (this.currentFrame === null || n > this.currentFrame)) {
        let placement = null;
        let refused = null;
        try {
          placement = this._placementFor(late, video, Math.min(2, pose.views.length));
        } catch (e) {
          refused = e.message;
        }
        if (refused !== null) {
          this._refuse(n, refused); // never drawn wrongly: the previous frame stays
        } else if (!late && app.lastMetaHasViewport) {
          if (!this._stashed.some((s) => s.n === n)) { // placed when its metadata comes (_showStashed)
            if (this._stashed.length >= STASHED) this._spares.push(this._stashed.shift());
            const stashed = this.renderer.stash(video, this._spares.pop());
            this._stashed.push({ ...stashed, n, eyeCount: Math.min(2, pose.views.length) });
          }
        } else {
          this.renderer.upload(video);
          this.currentFrame = n;
          this.currentPlacement = placement;
          this._stashed.splice(0).forEach((s) => this._spares.push(s));
          app.reportShown(n, timeMs, { position, orientation });
        }
      }
    }
    if (this._stashed.length) this._showStashed(timeMs, { position, orientation });
    const meta = this.currentFrame === null ? null : app.metaStore.get(this.currentFrame);
    const layout = this._layoutFor(meta);
    if (app.reprojectionMethod === "depth" && meta) app.decodeDepthOf(meta); // (a frame shown before its method was)
    if (meta?.depthError) this._refuse(this.currentFrame, meta.depthError); // then drawn by rotation
    this.renderer.begin(layer.framebuffer, layer.framebufferWidth, layer.framebufferHeight, this.blendMode);
    const viewports = [];
    let meshEyes = 0; // the eyes drawn by depth's mesh this XR frame (the others by the quad)
    const eyeCount = Math.min(2, pose.views.length);
    pose.views.forEach((view, i) => {
      const vp = layer.getViewport(view);
      if (!vp || vp.width === 0) return;
      viewports.push({ x: vp.x, y: vp.y, width: vp.width, height: vp.height });
      let m = identityMatrix();
      const rendered = this.renderedViews[i];
      const method = app.reprojectionMethod;
      if (method !== "none" && meta && rendered) {
        m = reprojectionMatrix(new Float32Array(rendered.projection), meta.orientation, view.projectionMatrix,
          orientation);
      }
      if (i === 0) {
        this.lastReproject = Array.from(m);
        this.lastCorners = projectedCorners(m);
      }
      const eye = Math.min(i, eyeCount - 1);
      const boxes = this.currentPlacement;
      const placement = boxes ? boxes.get(eye) : null;
      if (boxes && !placement) return; // nothing to draw in this eye this frame
      let mesh = null;
      const grid = meta?.depthGrids?.eyes[eye];
      if (method === "depth" && grid && rendered && meta.position) {
        const size = app.eyeSizePx ?? [vp.width, vp.height];
        const box = placement ? placement.box : [0, 0, size[0], size[1]];
        const offset = rendered.eye_offset_m ?? [0, 0, 0];
        const g = meta.depthGrids;
        g.filled ??= [];
        g.filled[eye] ??= filledDepth(grid, g.rows, g.cols); // once per frame, not per XR frame
        mesh = meshVertices(box, size[0], size[1], { rows: g.rows, cols: g.cols, grid, filled: g.filled[eye] },
          rendered.projection, { position: meta.position, orientation: meta.orientation, offset },
          view.projectionMatrix, { position, orientation, offset });
        meshEyes++;
      }
      this.renderer.drawEye(vp, eye, eyeCount, m, this.blendMode, placement ? null : layout, placement ?? null, mesh);
    });
    this.hud?.draw(this.gl, frame, pose, layer); // the stats HUD (hud.js), when on: drawn over the video
    if (this._readbacks.length) {
      const result = { frame: this.currentFrame, eyes: this.renderer.readBack(viewports),
        corners: this.lastCorners, reprojection: app.reprojection, method: app.reprojectionMethod, meshEyes,
        placement: this.currentPlacement ? Object.fromEntries(this.currentPlacement) : null };
      this._readbacks.splice(0).forEach((r) => r.resolve(result));
    }
  }
}
