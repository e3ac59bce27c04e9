// The page's controls and stats overlay (toggle with the Stats button or the ` key). The same figures are in
// window.vvcast.stats; this module only shows them and forwards the controls to the app (main.js).

import { blockSidePx, N_BLOCKS } from "./frametag.js";
import { drawGraphs } from "./plots.js";

function fmt(v, digits = 1, unit = "") {
  return v === null || v === undefined || !Number.isFinite(v) ? "–" : `${v.toFixed(digits)}${unit}`;
}

export function createOverlay(app, visible) {
  const $ = (id) => document.getElementById(id);
  const panel = $("stats");
  const status = $("status");
  const select = $("s-predictor");
  const reproject = $("s-reproject");
  const hudBox = $("s-hud");
  const graphs = $("s-graphs");
  const recordBtn = $("record");
  const downloadBtn = $("download");
  panel.hidden = !visible;
  const tagMask = $("tag-mask");
  const video = app.video;

  /** Cover the frame tag strip (docs/frametag.md) where the letterboxed video shows it. */
  const placeTagMask = () => {
    const vw = video.videoWidth;
    const vh = video.videoHeight;
    if (!vw || !vh) {
      tagMask.hidden = true;
      return;
    }
    const r = video.getBoundingClientRect();
    const scale = Math.min(r.width / vw, r.height / vh);
    const b = blockSidePx(vh);
    tagMask.style.left = `${r.left + (r.width - vw * scale) / 2}px`;
    tagMask.style.top = `${r.top + (r.height - vh * scale) / 2}px`;
    tagMask.style.width = `${Math.min(vw, (N_BLOCKS + 1) * b) * scale}px`;
    tagMask.style.height = `${2 * b * scale}px`;
    tagMask.hidden = false;
  };
  window.addEventListener("resize", placeTagMask);

  const toggle = () => {
    panel.hidden = !panel.hidden;
  };
  $("toggle-stats").addEventListener("click", toggle);
  window.addEventListener("keydown", (e) => {
    if (e.key === "`") toggle();
    if (e.key === "Escape" && app.player) app.stopTrace(); // back to mouse and keys, from where the trace ended
  });
  select.addEventListener("change", () => app.setPredictor(select.value));
  reproject.addEventListener("change", () => app.setReprojection(reproject.value));
  hudBox.addEventListener("change", () => app.setHud(hudBox.checked));

  /** The rolling plots (plots.js) on the overlay's canvas, at the screen's pixel density. */
  const drawPlots = () => {
    const r = graphs.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.round(r.width * dpr);
    const h = Math.round(r.height * dpr);
    if (!w || !h) return;
    if (graphs.width !== w || graphs.height !== h) {
      graphs.width = w;
      graphs.height = h;
    }
    const ctx = graphs.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, r.width, r.height);
    drawGraphs(ctx, { x: 0, y: 0, w: r.width, h: r.height }, app.graphs, app.graphsNowMs(), { font: 10 });
  };
  recordBtn.addEventListener("click", () => {
    if (app.stats.recording) app.stopRecording();
    else app.startRecording();
  });
  downloadBtn.addEventListener("click", () => app.downloadTrace());
  $("trace-file").addEventListener("change", async (e) => {
    const file = e.target.files[0];
    if (!file) return;
    try {
      app.loadTrace(await file.text(), file.name);
    } catch (err) {
      app.onError({ code: "bad_trace", reason: err.message });
    }
    e.target.value = "";
  });
  const enter = async (mode) => {
    try {
      await app.enterXR(mode);
    } catch (err) {
      app.onError({ code: "xr", reason: `cannot start ${mode}: ${err.message}` });
    }
  };
  $("enter-vr").addEventListener("click", () => enter("immersive-vr"));
  $("enter-ar").addEventListener("click", () => enter("immersive-ar"));

  return {
    placeTagMask,
    xrButtons(modes) {
      $("enter-vr").hidden = !modes.includes("immersive-vr");
      $("enter-ar").hidden = !modes.includes("immersive-ar");
    },
    predictors() {
      const s = app.stats;
      select.replaceChildren(
        ...s.predictors.map((name) => {
          const o = document.createElement("option");
          o.value = o.textContent = name;
          return o;
        }),
      );
      if (s.predictor) select.value = s.predictor;
    },
    status() {
      const s = app.stats;
      let text = s.connectionState;
      if (s.connectionState === "connected") text = `connected · session ${s.session}`;
      if (s.connectionDetail && s.connectionState !== "connected") text += `: ${s.connectionDetail}`;
      if (s.lastError) text += ` · last error ${s.lastError}`;
      status.textContent = text;
      status.classList.toggle("bad", s.connectionState !== "connected" || Boolean(s.lastError));
    },
    update() {
      const s = app.stats;
      recordBtn.textContent = s.recording ? `Stop (${s.recordedPoses})` : "Record";
      recordBtn.classList.toggle("on", s.recording);
      downloadBtn.disabled = s.recording || app.recorder.length === 0;
      if (panel.hidden) return;
      $("s-connection").textContent = `${s.connectionState}${s.mode !== "desktop" ? ` · ${s.mode} (${s.blendMode})` : ""}`;
      $("s-fps").textContent = `${fmt(s.fps)} shown / ${fmt(s.serverFps)} rendered`;
      $("s-m2p").textContent = `${fmt(s.m2pMs, 1, " ms")} (server ${fmt(s.m2pServerMs, 1)}, local ${fmt(s.m2pLocalMs, 1)})`;
      $("s-lookahead").textContent = fmt(s.lookAheadMs, 1, " ms");
      $("s-reg").textContent = `${fmt(s.registrationErrorDeg, 2, "°")} · ${fmt(s.registrationErrorM === null ? null : s.registrationErrorM * 1000, 1, " mm")}`;
      $("s-bitrate").textContent = fmt(s.bitrateKbps, 0, " kbit/s");
      const q = s.server?.quality; // the quality controller's state and its last reason
      const packed = q?.foveated && q.encoded ? ` (foveated: ${q.encoded[0]}x${q.encoded[1]} encoded)` : "";
      $("s-stream").textContent = q
        ? `${q.width}x${q.height}${packed} @ ${q.fps} Hz · ${q.bitrate_kbps} kbit/s · ${q.reason}`
        : "–";
      $("s-frames").textContent = `${s.framesShown} (tag errors ${s.tagErrors}, out of order ${s.framesOutOfOrder}, `
        + `refused ${s.framesRefused}${s.viewport ? ", content boxes" : ""})`;
      $("s-rtt").textContent = fmt(s.rttMs, 1, " ms");
      if (s.predictor && select.value !== s.predictor && document.activeElement !== select) select.value = s.predictor;
      if (document.activeElement !== reproject) reproject.value = s.reprojectionMethod;
      hudBox.checked = s.hud;
      drawPlots();
      const p = s.pose;
      $("s-pose").textContent = p
        ? `${p.position.map((v) => v.toFixed(2)).join(", ")} m · ${s.trace ? `trace ${fmt(s.trace.elapsedMs / 1000, 1)}/${fmt(s.trace.durationMs / 1000, 1)} s` : "manual"}`
        : "–";
      $("s-poses").textContent = `${s.posesVia.datachannel} data channel · ${s.posesVia.websocket} WebSocket`;
    },
  };
}
