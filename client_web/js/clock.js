// The client clock: performance.now() in ms, used for every t_ms the page sends (pose, shown, pong). The
// requestVideoFrameCallback metadata and XR frame times are on the same timeline. Unix time (for recorded
// traces) is performance.timeOrigin + performance.now().

export function nowMs() {
  return performance.now();
}

/** Unix time in ms for a client-clock time `tMs`. */
export function clientToUnixMs(tMs) {
  return performance.timeOrigin + tMs;
}
