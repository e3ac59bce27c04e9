// Small quaternion and vector helpers. Quaternions are arrays [x, y, z, w] (scalar last), as on the wire
// (docs/protocol.md). Plain doubles, so recorded traces keep full precision (gl-matrix uses Float32Array).

export function normalize(q) {
  const n = Math.hypot(q[0], q[1], q[2], q[3]);
  if (!(n > 0) || !Number.isFinite(n)) throw new Error(`quaternion [${q}] has no direction (norm ${n})`);
  return [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
}

export function conjugate(q) {
  return [-q[0], -q[1], -q[2], q[3]];
}

/** Hamilton product a * b (apply b first, then a). */
export function multiply(a, b) {
  const [ax, ay, az, aw] = a;
  const [bx, by, bz, bw] = b;
  return [
    aw * bx + ax * bw + ay * bz - az * by,
    aw * by - ax * bz + ay * bw + az * bx,
    aw * bz + ax * by - ay * bx + az * bw,
    aw * bw - ax * bx - ay * by - az * bz,
  ];
}

/** Quaternion for a rotation of `angleRad` radians about the unit `axis`. */
export function fromAxisAngle(axis, angleRad) {
  const s = Math.sin(angleRad / 2);
  return [axis[0] * s, axis[1] * s, axis[2] * s, Math.cos(angleRad / 2)];
}

/** Rotate vector v by unit quaternion q. */
export function rotate(q, v) {
  const p = multiply(multiply(q, [v[0], v[1], v[2], 0]), conjugate(q));
  return [p[0], p[1], p[2]];
}

/** Geodesic angle in degrees between two orientations (q and -q are the same rotation: 0 deg). */
export function angleBetweenDeg(a, b) {
  const d = Math.abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]);
  return (2 * Math.acos(Math.min(1, d)) * 180) / Math.PI;
}

/** Spherical linear interpolation from a (u = 0) to b (u = 1), along the shorter arc. */
export function slerp(a, b, u) {
  let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  let bb = b;
  if (d < 0) {
    d = -d;
    bb = [-b[0], -b[1], -b[2], -b[3]];
  }
  if (d > 0.9995) {
    return normalize(a.map((x, i) => x + (bb[i] - x) * u));
  }
  const th = Math.acos(d);
  const s = Math.sin(th);
  const wa = Math.sin((1 - u) * th) / s;
  const wb = Math.sin(u * th) / s;
  return a.map((x, i) => wa * x + wb * bb[i]);
}

export function lerp3(a, b, u) {
  return [a[0] + (b[0] - a[0]) * u, a[1] + (b[1] - a[1]) * u, a[2] + (b[2] - a[2]) * u];
}

export function distance3(a, b) {
  return Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

/** 4x4 column-major rotation matrix (as a plain array of 16) for unit quaternion q. */
export function toMat4(q) {
  const [x, y, z, w] = q;
  return [
    1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
    2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
    2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
    0, 0, 0, 1,
  ];
}
