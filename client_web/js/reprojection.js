// Late-stage rotational reprojection of a video quad (pure maths, no GL).
//
// A frame was rendered for head orientation qRendered with projection P (the eye's projection, sent in `hello`);
// it is drawn when the head is at qCurrent. A pixel at NDC (x, y) of the rendered image is the eye ray
// d = P^-1 (x, y, 1, 1); in world axes that is R(qRendered) d; in the current eye's axes R(qCurrent)^-1 R(qRendered) d.
// So the quad's corners go to clip space through M = P_current * R(conj(qCurrent) * qRendered) * P^-1. Rotation only:
// right for distant content and for the rotational part of the prediction error, which dominates head motion.
// Matrices are column-major Float32Array(16) (gl-matrix, WebGL, WebXR); quaternions [x, y, z, w] (scalar last).

import * as mat4 from "../node_modules/gl-matrix/esm/mat4.js";
import { conjugate, multiply, normalize, toMat4 } from "./quat.js";

const IDENTITY = mat4.create();

/** The 4x4 matrix taking the rendered image's NDC (x, y, 1, 1) to the current eye's clip space. */
export function reprojectionMatrix(projRendered, qRendered, projCurrent, qCurrent) {
  const inv = mat4.create();
  if (!mat4.invert(inv, projRendered)) throw new Error("reprojection: the rendered projection is singular");
  const delta = toMat4(normalize(multiply(conjugate(normalize(qCurrent)), normalize(qRendered))));
  const out = mat4.create();
  mat4.multiply(out, mat4.fromValues(...delta), inv);
  mat4.multiply(out, projCurrent, out);
  return out;
}

/** The identity: what the quad uses with reprojection switched off (it fills the eye's viewport). */
export function identityMatrix() {
  return mat4.clone(IDENTITY);
}

/** Where the quad's corners land in the current eye's NDC: [[x, y] for (-1,-1), (1,-1), (-1,1), (1,1)]. */
export function projectedCorners(m) {
  const corners = [[-1, -1], [1, -1], [-1, 1], [1, 1]];
  return corners.map(([x, y]) => {
    const c = [0, 0, 0, 0];
    for (let r = 0; r < 4; r++) c[r] = m[r] * x + m[4 + r] * y + m[8 + r] + m[12 + r];
    return [c[0] / c[3], c[1] / c[3]];
  });
}
