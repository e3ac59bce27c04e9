// Watches a <video> playing the server's stream: for every video frame the compositor presents
// (requestVideoFrameCallback), reads the in-band tag (docs/frametag.md) from a small canvas copy of the strip and
// reports it with the frame's display time from the callback metadata (expectedDisplayTime, on the
// performance.now() clock; the callback's `now` argument is not the display time). Frames that were presented
// without a callback (two in one display refresh) are counted through metadata.presentedFrames.

import { decodeTag, stripSizePx } from "./frametag.js";

export class FrameWatcher {
  /** @param {HTMLVideoElement} video  @param {(info: object) => void} onFrame */
  constructor(video, onFrame) {
    this.video = video;
    this.onFrame = onFrame;
    this.canvas = document.createElement("canvas");
    this.ctx = this.canvas.getContext("2d", { willReadFrequently: true });
    this.callbacks = 0;
    this.presentedFrames = 0; // presented since this watcher started (from metadata.presentedFrames)
    this.tagErrors = 0;
    this._basePresented = null;
    this._lastDisplayMs = -Infinity;
    this._handle = null;
    this._running = false;
  }

  start() {
    if (this._running) return;
    if (!("requestVideoFrameCallback" in HTMLVideoElement.prototype)) {
      throw new Error("this browser has no requestVideoFrameCallback: cannot tell which frame is displayed");
    }
    this._running = true;
    this._handle = this.video.requestVideoFrameCallback((now, md) => this._onVideoFrame(now, md));
  }

  stop() {
    this._running = false;
    if (this._handle !== null) this.video.cancelVideoFrameCallback(this._handle);
    this._handle = null;
  }

  /** A new stream was attached: presentedFrames starts again from 0. */
  resetCounters() {
    this._basePresented = null;
    this._lastDisplayMs = -Infinity;
  }

  _onVideoFrame(_now, md) {
    if (!this._running) return;
    this._handle = this.video.requestVideoFrameCallback((n, m) => this._onVideoFrame(n, m));
    this.callbacks++;
    if (this._basePresented === null || md.presentedFrames < this._basePresented) {
      this._basePresentedTotal = this.presentedFrames;
      this._basePresented = md.presentedFrames - 1;
    }
    this.presentedFrames = this._basePresentedTotal + (md.presentedFrames - this._basePresented);
    const w = md.width || this.video.videoWidth;
    const h = md.height || this.video.videoHeight;
    const strip = stripSizePx(h);
    let frame = null;
    if (w >= strip.width && h >= strip.height) {
      if (this.canvas.width !== strip.width || this.canvas.height !== strip.height) {
        this.canvas.width = strip.width;
        this.canvas.height = strip.height;
      }
      this.ctx.drawImage(this.video, 0, 0, strip.width, strip.height, 0, 0, strip.width, strip.height);
      const px = this.ctx.getImageData(0, 0, strip.width, strip.height).data;
      frame = decodeTag(px, strip.width, strip.height, h, w);
    }
    if (frame === null) this.tagErrors++;
    // expectedDisplayTime is Chromium's estimate of the next refresh; on a busy machine a late callback's
    // estimate can fall before the previous frame's. A frame presented after another is not displayed before
    // it, so the display time never goes back (seen once in a headless test on a loaded 2-core box).
    const displayMs = Math.max(md.expectedDisplayTime ?? md.presentationTime, this._lastDisplayMs);
    this._lastDisplayMs = displayMs;
    this.onFrame({
      frame,
      displayMs,
      presentationMs: md.presentationTime,
      presentedFrames: this.presentedFrames,
      width: w,
      height: h,
    });
  }
}
