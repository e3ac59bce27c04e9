// The desktop page's content viewport: a frame whose metadata places a box in the view is drawn on a
// canvas over the <video> (the box's video rect scaled to its place in the view, the background black elsewhere);
// a frame without one shows the <video> as before. A box that cannot be placed is refused by viewport.js: the
// canvas keeps the previous frame. The canvas takes no pointer events: drag-to-look stays on the video.

import { parseViewport } from "./viewport.js";

export class DesktopViewport {
  /** @param {HTMLVideoElement} video */
  constructor(video) {
    this.video = video;
    this.canvas = document.createElement("canvas");
    this.canvas.id = "viewport-canvas";
    this.canvas.hidden = true;
    Object.assign(this.canvas.style, { position: "fixed", inset: "0", width: "100vw", height: "100vh",
      objectFit: "contain", background: "#000", pointerEvents: "none" });
    // over the video and its tag mask, under the toolbar and the stats (later in the page)
    (document.getElementById("tag-mask") ?? video).after(this.canvas);
    this.ctx = this.canvas.getContext("2d");
    this.active = false;
    this.drawn = 0;
  }

  /**
   * Show the video's current frame, `meta` its frame message (or null), in a view of `viewW` x `viewH` pixels (the
   * size asked in hello). Throws (one line) when its viewport cannot be placed: nothing is drawn.
   */
  show(meta, viewW, viewH) {
    const video = this.video;
    const boxes = parseViewport(meta?.viewport, 1, viewW, viewH, video.videoWidth, video.videoHeight, meta?.foveation);
    if (!boxes) {
      this.active = false;
      this.canvas.hidden = true;
      return;
    }
    const c = this.canvas;
    if (c.width !== viewW || c.height !== viewH) {
      c.width = viewW;
      c.height = viewH;
    }
    this.ctx.fillStyle = "#000";
    this.ctx.fillRect(0, 0, viewW, viewH);
    const p = boxes.get(0);
    if (p) {
      const [x, y, w, h] = p.box;
      const [vx, vy, vw, vh] = p.video;
      this.ctx.drawImage(video, vx, vy, vw, vh, x, y, w, h);
    }
    this.active = true;
    this.canvas.hidden = false;
    this.drawn++;
  }

  /** Back to the plain <video> (a new session, or XR mode). */
  hide() {
    this.active = false;
    this.canvas.hidden = true;
  }
}
