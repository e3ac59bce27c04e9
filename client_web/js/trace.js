// Head-pose traces in the HoloLens raw format that `vvcast replay` and `vvcast eval` read:
//   timestamp,x,y,z,qx,qy,qz,qw
//   637231069485244909, 0.00102079846, 0.0841746, ...
// timestamp: .NET ticks (100 ns since 0001-01-01 UTC); position in metres and quaternion scalar last, both in the
// HoloLens/Unity frame (left-handed, +z forward). The page works in WebXR's frame; conversion per
// docs/conventions.md (convention.js).

import { unityToWebxr, webxrToUnity } from "./convention.js";
import { lerp3, normalize, slerp } from "./quat.js";

export const TRACE_HEADER = "timestamp,x,y,z,qx,qy,qz,qw";
/** .NET ticks at the Unix epoch (1970-01-01T00:00:00Z). */
export const DOTNET_TICKS_AT_UNIX_EPOCH = 621355968000000000n;
const TICKS_PER_MS = 10000n;

/** Unix time in ms (may be fractional) -> .NET ticks (BigInt; a Number cannot hold 6.4e17 exactly). */
export function unixMsToTicks(unixMs) {
  const whole = Math.floor(unixMs);
  const frac = Math.round((unixMs - whole) * 10000);
  return DOTNET_TICKS_AT_UNIX_EPOCH + BigInt(whole) * TICKS_PER_MS + BigInt(frac);
}

/** .NET ticks (BigInt or decimal string) -> Unix time in ms (Number, 0.1 us resolution kept near today). */
export function ticksToUnixMs(ticks) {
  const t = BigInt(ticks) - DOTNET_TICKS_AT_UNIX_EPOCH;
  return Number(t / TICKS_PER_MS) + Number(t % TICKS_PER_MS) / 10000;
}

/** Records head poses given in the WebXR frame and writes them as a HoloLens raw trace. */
export class TraceRecorder {
  constructor() {
    this.rows = [];
    this._lastTicks = -1n;
  }

  get length() {
    return this.rows.length;
  }

  /** Add one pose measured at Unix time `unixMs` (ms); position (m) and orientation [x, y, z, w] in WebXR. */
  add(unixMs, positionWebxr, orientationWebxr) {
    const ticks = unixMsToTicks(unixMs);
    if (ticks <= this._lastTicks) return false; // the format needs strictly increasing timestamps
    this._lastTicks = ticks;
    const u = webxrToUnity(positionWebxr, normalize(orientationWebxr));
    this.rows.push([ticks, u.position, u.orientation]);
    return true;
  }

  clear() {
    this.rows = [];
    this._lastTicks = -1n;
  }

  /** The trace as CSV text (header, then one line per pose, "\n" line ends as in the recorded HoloLens files). */
  toCSV() {
    const lines = [TRACE_HEADER];
    for (const [ticks, p, q] of this.rows) {
      lines.push([ticks.toString(), ...p, ...q].map(String).join(", "));
    }
    return lines.join("\n") + "\n";
  }
}

/** A trace that cannot be read: says which line and what was wrong. */
export class TraceFormatError extends Error {
  constructor(source, line, message) {
    super(`${source}: line ${line}: ${message}`);
    this.name = "TraceFormatError";
    this.source = source;
    this.line = line;
  }
}

/**
 * Parse a HoloLens raw trace. Returns samples in the WebXR frame, times relative to the first sample:
 * [{tMs, position: [x, y, z], orientation: [x, y, z, w]}]. Throws TraceFormatError naming the line on bad input.
 */
export function parseTrace(text, source = "trace") {
  const lines = text.split(/\r?\n/);
  const header = (lines[0] ?? "").replace(/^\uFEFF/, "").replace(/\s+/g, "");
  if (header !== TRACE_HEADER) {
    throw new TraceFormatError(source, 1, `expected the header "${TRACE_HEADER}", got "${lines[0] ?? ""}"`);
  }
  const samples = [];
  let t0 = null;
  let lastTicks = null;
  let lastLine = 1;
  for (let i = 1; i < lines.length; i++) {
    const line = lines[i].trim();
    if (line === "") continue;
    const fields = line.split(",").map((f) => f.trim());
    if (fields.length !== 8) {
      throw new TraceFormatError(source, i + 1, `expected 8 comma-separated fields, got ${fields.length}`);
    }
    if (!/^\d+$/.test(fields[0])) {
      throw new TraceFormatError(source, i + 1, `timestamp "${fields[0]}" is not an integer count of .NET ticks`);
    }
    const ticks = BigInt(fields[0]);
    if (lastTicks !== null && ticks <= lastTicks) {
      throw new TraceFormatError(source, i + 1, `timestamp ${ticks} is not after the previous one (${lastTicks})`);
    }
    lastTicks = ticks;
    lastLine = i + 1;
    const nums = fields.slice(1).map(Number);
    const bad = nums.findIndex((v) => !Number.isFinite(v));
    if (bad >= 0) {
      const name = TRACE_HEADER.split(",")[bad + 1];
      throw new TraceFormatError(source, i + 1, `${name} = "${fields[bad + 1]}" is not a finite number`);
    }
    const qn = Math.hypot(nums[3], nums[4], nums[5], nums[6]);
    if (Math.abs(qn - 1) > 1e-2) {
      throw new TraceFormatError(source, i + 1, `quaternion norm ${qn.toFixed(4)} is not 1`);
    }
    if (t0 === null) t0 = ticks;
    const w = unityToWebxr(nums.slice(0, 3), normalize(nums.slice(3, 7)));
    samples.push({ tMs: Number(ticks - t0) / 10000, position: w.position, orientation: w.orientation });
  }
  if (samples.length < 2) throw new TraceFormatError(source, lastLine, "a trace needs at least 2 poses");
  return samples;
}

/** Plays parsed samples back at their own timing: `sample(elapsedMs)` interpolates (lerp + slerp). */
export class TracePlayer {
  constructor(samples) {
    this.samples = samples;
    this.durationMs = samples[samples.length - 1].tMs;
    this._i = 0;
  }

  /** The pose at `elapsedMs` after the trace's first sample; the last pose (and done = true) after its end. */
  sample(elapsedMs) {
    const s = this.samples;
    if (elapsedMs <= 0) return { position: s[0].position, orientation: s[0].orientation, done: false };
    if (elapsedMs >= this.durationMs) {
      const last = s[s.length - 1];
      return { position: last.position, orientation: last.orientation, done: true };
    }
    if (s[this._i].tMs > elapsedMs) this._i = 0;
    while (s[this._i + 1].tMs <= elapsedMs) this._i++;
    const a = s[this._i];
    const b = s[this._i + 1];
    const u = (elapsedMs - a.tMs) / (b.tMs - a.tMs);
    return { position: lerp3(a.position, b.position, u), orientation: slerp(a.orientation, b.orientation, u), done: false };
  }
}
