"""The client's shader unpacks a foveated frame (docs/foveation.md) in real Chromium WebGL 2: a frame packed by the
server's reference packer, with a frame tag at each eye's centre and one near its edge, comes out of
XRVideoRenderer.drawEye with both tags where they were in the eye, and equal to the reference unpacking."""

from __future__ import annotations

import base64

import numpy as np
import pytest

from server.protocol import foveation, frametag
from server.protocol.foveation import FoveationLayout, FoveationSettings

from .harness import PageLog

pytestmark = [pytest.mark.browser]

EYE_W, EYE_H, TAG_H = 640, 480, 96
EDGE_ROW = EYE_H - 8 - TAG_H  # the top-left corner holds the packed frame's own tag strip, which the client masks

DRAW_JS = """
async ([packedB64, pw, ph, eyeW, eyeH, layout]) => {
  const { XRVideoRenderer } = await import('/js/xr_renderer.js');
  const bytes = Uint8ClampedArray.from(atob(packedB64), (c) => c.charCodeAt(0));
  const src = document.createElement('canvas');
  src.width = pw; src.height = ph;
  src.getContext('2d').putImageData(new ImageData(bytes, pw, ph), 0, 0);
  const canvas = document.createElement('canvas');
  canvas.width = 2 * eyeW; canvas.height = eyeH;
  const gl = canvas.getContext('webgl2', { antialias: false, preserveDrawingBuffer: true });
  const r = new XRVideoRenderer(gl);
  r.upload(src);
  r.begin(null, canvas.width, canvas.height, 'opaque');
  const identity = new Float32Array([1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]);
  for (let k = 0; k < 2; k++) {
    r.drawEye({ x: k * eyeW, y: 0, width: eyeW, height: eyeH }, k, 2, identity, 'opaque', layout);
  }
  const px = new Uint8Array(canvas.width * canvas.height * 4);
  gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, px);
  let s = '';
  for (let i = 0; i < px.length; i += 0x8000) s += String.fromCharCode.apply(null, px.subarray(i, i + 0x8000));
  return btoa(s);
}
"""


def _pattern() -> np.ndarray:
    y, x = np.mgrid[0:EYE_H, 0:EYE_W]
    return np.stack([x * 255 // (EYE_W - 1), y * 255 // (EYE_H - 1), (x // 3 + y // 5) % 256], axis=-1).astype(np.uint8)


def test_the_shader_unpacks_a_foveated_frame(vv_server, browser_ctx):
    layout = FoveationLayout.for_frame(2 * EYE_W, EYE_H, 2, FoveationSettings())
    assert layout is not None
    frame = np.zeros((EYE_H, 2 * EYE_W, 3), np.uint8)
    for k in range(2):
        eye = frame[:, k * EYE_W : (k + 1) * EYE_W]
        eye[:] = _pattern()
        frametag.stamp(eye[EYE_H // 2 - TAG_H // 2 : EYE_H // 2 + TAG_H // 2, EYE_W // 2 - 128 :], 100 + k)
        frametag.stamp(eye[EDGE_ROW : EDGE_ROW + TAG_H, 8:], 200 + k)  # near the bottom-left edge: periphery
    packed = foveation.pack(frame, layout)
    ph, pw = packed.shape[:2]
    rgba = np.concatenate([packed, np.full((ph, pw, 1), 255, np.uint8)], axis=-1)
    page = browser_ctx.new_page()
    log = PageLog(page)
    page.goto(vv_server.url + "/")
    out_b64 = page.evaluate(
        DRAW_JS, [base64.b64encode(rgba.tobytes()).decode(), pw, ph, EYE_W, EYE_H, layout.to_json()]
    )
    drawn = np.frombuffer(base64.b64decode(out_b64), np.uint8).reshape(EYE_H, 2 * EYE_W, 4)[::-1, :, :3]
    assert not [line for line in log.lines if line.startswith("pageerror")], str(log)
    reference = foveation.unpack(packed, layout)
    # the client masks the packed frame's tag strip (its top-left corner, docs/frametag.md): leave it out here
    b = frametag.block_side_px(ph)
    mask_w = int(np.ceil(layout.x.eye_from_packed((frametag.N_BLOCKS + 1) * b)))
    mask_h = int(np.ceil(layout.y.eye_from_packed(2 * b)))
    for k in range(2):
        eye = drawn[:, k * EYE_W : (k + 1) * EYE_W]
        assert frametag.decode(eye[EYE_H // 2 - TAG_H // 2 : EYE_H // 2 + TAG_H // 2, EYE_W // 2 - 128 :]) == 100 + k
        rows, cols = foveation.centre_box(layout)
        src = frame[:, k * EYE_W : (k + 1) * EYE_W]
        assert np.array_equal(eye[rows, cols], src[rows, cols]), "the centre, pixel for pixel"
        ref = reference[:, k * EYE_W : (k + 1) * EYE_W].astype(int)
        diff = np.abs(eye.astype(int) - ref)
        assert frametag.decode(eye[EDGE_ROW : EDGE_ROW + TAG_H, 8:]) == 200 + k, "the tag near the edge, unpacked"
        if k == 0:  # the masked strip is black
            assert eye[: mask_h - 2, : mask_w - 2].max() == 0
            diff[: mask_h + 2, : mask_w + 2] = 0
        assert diff.max() <= 3 and diff.mean() < 0.5, (diff.max(), diff.mean())
