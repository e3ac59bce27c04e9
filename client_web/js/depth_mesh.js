// Depth reprojection's grid mesh (pure maths, no GL): headset/score/depth_mesh.py is the same.
//
// One vertex per depth cell's centre plus the box's border ((rows + 2) x (cols + 2)), each at its cell's depth
// (empty cells take their nearest non-empty cell's, or FAR_M; a border vertex its nearest cell's). A vertex at eye
// pixel (px, py) of the rendered eye is unprojected through the rendered projection to the point at that
// view-space distance (-z, m), moved from the rendered eye to the world (head pose plus the eye's offset in the head
// frame), into the display eye, and projected with the display projection. Each grid square is two triangles, in
// row-major order (drawn without a depth test: a later triangle covers an earlier one).
// WebXR axes; matrices column-major (WebGL, WebXR); quaternions [x, y, z, w], scalar last; metres.

import * as mat4 from "../node_modules/gl-matrix/esm/mat4.js";

/** The depth a vertex takes where no cell of the grid has a surface (m). */
export const FAR_M = 10.0;

/** The grid (rows * cols, row-major, 0 = empty) with each empty cell given its nearest non-empty cell's depth
 * (squared distance in cells, ties to the first in row-major order), or FAR_M everywhere when none has one. */
export function filledDepth(grid, rows, cols) {
  const full = [];
  for (let k = 0; k < rows * cols; k++) if (grid[k] > 0) full.push(k);
  const out = Float64Array.from(grid);
  if (full.length === rows * cols) return out;
  if (!full.length) return out.fill(FAR_M);
  for (let k = 0; k < rows * cols; k++) {
    if (grid[k] > 0) continue;
    const r = Math.floor(k / cols);
    const c = k % cols;
    let best = Infinity;
    let value = FAR_M;
    for (const f of full) {
      const dr = Math.floor(f / cols) - r;
      const dc = (f % cols) - c;
      const d2 = dr * dr + dc * dc;
      if (d2 < best) {
        best = d2;
        value = grid[f];
      }
    }
    out[k] = value;
  }
  return out;
}

function axisStops(n) {
  const out = [0];
  for (let i = 0; i < n; i++) out.push((i + 0.5) / n);
  out.push(1);
  return out;
}

/** The 3x3 rotation of quaternion q ([x, y, z, w], normalised here), row-major. */
function rotationMatrix(q) {
  const n = Math.hypot(q[0], q[1], q[2], q[3]);
  const [x, y, z, w] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
  return [
    1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
    2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
    2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
  ];
}

/**
 * The mesh for one eye.
 * @param {number[]} box  [x, y, w, h] in eye pixels (top-left origin)
 * @param {number} eyeW  @param {number} eyeH  the eye's size in pixels
 * @param {{rows, cols, grid, filled}} depth  the eye's grid (metres, row-major, row 0 at the top; `filled`: its
 *   filledDepth, when already computed)
 * @param {ArrayLike<number>} projRendered  the projection the frame was rendered with (column-major)
 * @param {{position, orientation, offset}} rendered  the head pose of the frame and the eye's offset (head axes)
 * @param {ArrayLike<number>} projDisplay  the display eye's projection
 * @param {{position, orientation, offset}} display  the head pose now and the eye's offset
 * @returns {{clip: Float32Array, quad: Float32Array, indices: Uint16Array}}  clip (x, y, z, w) and quad (u, v up)
 *   per vertex, three indices per triangle
 */
export function meshVertices(box, eyeW, eyeH, depth, projRendered, rendered, projDisplay, display) {
  const { rows, cols } = depth;
  const filled = depth.filled ?? filledDepth(depth.grid, rows, cols);
  const su = axisStops(cols);
  const st = axisStops(rows);
  const inv = mat4.invert(new Float64Array(16), Float64Array.from(projRendered));
  if (!inv) throw new Error("depth reprojection: the rendered projection is singular");
  const R = rotationMatrix(rendered.orientation);
  const D = rotationMatrix(display.orientation); // its transpose takes world axes to the display eye's
  const [ox, oy, oz] = rendered.offset;
  const [dx, dy, dz] = display.offset;
  const tx = rendered.position[0] - display.position[0];
  const ty = rendered.position[1] - display.position[1];
  const tz = rendered.position[2] - display.position[2];
  const n = (rows + 2) * (cols + 2);
  const clip = new Float32Array(4 * n);
  const quad = new Float32Array(2 * n);
  const P = projDisplay;
  let k = 0;
  for (let i = 0; i < rows + 2; i++) {
    const ri = Math.min(Math.max(i - 1, 0), rows - 1);
    const ndcY = 1 - (2 * (box[1] + st[i] * box[3])) / eyeH;
    for (let j = 0; j < cols + 2; j++) {
      const ci = Math.min(Math.max(j - 1, 0), cols - 1);
      const d = filled[ri * cols + ci];
      const ndcX = (2 * (box[0] + su[j] * box[2])) / eyeW - 1;
      // the near-plane point of the pixel's ray, then along the ray to view-space distance d
      const hx = inv[0] * ndcX + inv[4] * ndcY - inv[8] + inv[12];
      const hy = inv[1] * ndcX + inv[5] * ndcY - inv[9] + inv[13];
      const hz = inv[2] * ndcX + inv[6] * ndcY - inv[10] + inv[14];
      const s = d / -hz; // (h / hw) * d / -(hz / hw)
      const px = hx * s + ox;
      const py = hy * s + oy;
      const pz = hz * s + oz;
      // world, relative to the display head: R p + (rendered - display position)
      const wx = R[0] * px + R[1] * py + R[2] * pz + tx;
      const wy = R[3] * px + R[4] * py + R[5] * pz + ty;
      const wz = R[6] * px + R[7] * py + R[8] * pz + tz;
      const lx = D[0] * wx + D[3] * wy + D[6] * wz - dx;
      const ly = D[1] * wx + D[4] * wy + D[7] * wz - dy;
      const lz = D[2] * wx + D[5] * wy + D[8] * wz - dz;
      for (let r = 0; r < 4; r++) clip[4 * k + r] = P[r] * lx + P[4 + r] * ly + P[8 + r] * lz + P[12 + r];
      quad[2 * k] = su[j];
      quad[2 * k + 1] = 1 - st[i];
      k++;
    }
  }
  const indices = new Uint16Array(6 * (rows + 1) * (cols + 1));
  let t = 0;
  const w = cols + 2;
  for (let i = 0; i < rows + 1; i++) {
    for (let j = 0; j < cols + 1; j++) {
      const a = i * w + j;
      indices.set([a, a + 1, a + w, a + 1, a + w + 1, a + w], t);
      t += 6;
    }
  }
  return { clip, quad, indices };
}
