// Conversions between the WebXR frame (right-handed, +y up, -z forward) and the HoloLens/Unity frame
// (left-handed, +y up, +z forward), per docs/conventions.md: mirror z, p_u = (x, y, -z),
// q_u = (-qx, -qy, qz, qw) (quaternions scalar last). The mapping is its own inverse.

/** WebXR position (m) and orientation [x, y, z, w] -> Unity. */
export function webxrToUnity(position, orientation) {
  return {
    position: [position[0], position[1], -position[2]],
    orientation: [-orientation[0], -orientation[1], orientation[2], orientation[3]],
  };
}

/** Unity position (m) and orientation [x, y, z, w] -> WebXR (the same mirror). */
export function unityToWebxr(position, orientation) {
  return webxrToUnity(position, orientation);
}
