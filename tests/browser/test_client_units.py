"""The web client's pure JavaScript parts: node's own unit tests, and cross-checks against the Python side.

The JS frame-tag decoder must agree with server/protocol/frametag.py on frames the server's stamp wrote; the JS trace
reader and writer must agree with predictor/traces/ on the real HoloLens traces (read in place); the JS quaternion
helpers (quat.js, and convention.js's mirror) must agree with the Python quaternion toolkit (predictor.quaternion,
predictor.quaternion_floats) on random quaternions.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from predictor import quaternion as qa
from predictor import quaternion_floats as qf
from predictor.traces.loader import load_trace
from server.protocol import frametag

from .harness import REPO_ROOT

JS_DIR = REPO_ROOT / "tests" / "browser" / "js"


def _node(node_bin: str, *args: str, timeout_s: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [node_bin, *args], cwd=REPO_ROOT / "client_web", capture_output=True, text=True, timeout=timeout_s
    )


def test_node_unit_tests(node_bin):
    files = sorted(str(p) for p in JS_DIR.glob("*.test.mjs"))
    assert files, f"no *.test.mjs in {JS_DIR}"
    r = _node(node_bin, "--test", *files)
    assert r.returncode == 0, f"node --test failed:\n{r.stdout[-6000:]}\n{r.stderr[-3000:]}"
    assert "# fail 0" in r.stdout


@pytest.mark.parametrize("width,height", [(640, 480), (1280, 720), (852, 480)])
def test_js_decoder_agrees_with_server_stamp(node_bin, tmp_path, width, height):
    rng = np.random.default_rng(height)
    numbers = [1, 2, 3, 1000, 4095, 65536, 0x123456, 2**24 - 1, *rng.integers(1, 2**24, 12).tolist()]
    frames = []
    for i, n in enumerate(numbers):
        rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)  # busy picture under the strip
        frametag.stamp(rgb, int(n))
        if i % 2:  # coding-like noise on every pixel
            noise = rng.normal(0, 25, rgb.shape)
            rgb = np.clip(rgb.astype(float) + noise, 0, 255).astype(np.uint8)
        assert frametag.decode(rgb) == n
        frames.append(np.concatenate([rgb, np.full((height, width, 1), 255, np.uint8)], axis=2))
    corrupt = frames[0].copy()
    b = frametag.block_side_px(height)
    corrupt[:b, 3 * b : 4 * b, :3] = 255  # flip block 3 of frame number 1: the CRC must catch it
    frames.append(corrupt)
    raw = tmp_path / "frames.rgba"
    raw.write_bytes(np.stack(frames).tobytes())
    r = _node(node_bin, str(JS_DIR / "decode_frames.mjs"), str(raw), str(width), str(height), str(len(frames)))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == [int(n) for n in numbers] + [None]


def test_js_trace_reader_matches_python_on_real_traces(node_bin, hololens_dir):
    for path in sorted(hololens_dir.glob("*.csv"))[:3]:
        r = _node(node_bin, str(JS_DIR / "trace_tool.mjs"), "parse", str(path))
        assert r.returncode == 0, r.stderr
        js = json.loads(r.stdout)
        py = load_trace(path)
        assert len(js) == len(py)
        t_ms = np.array([s["tMs"] for s in js])
        np.testing.assert_allclose(t_ms, (py.t_s - py.t_s[0]) * 1000, atol=1e-6)
        # WebXR <- Unity: mirror z (docs/conventions.md)
        pos = np.array([s["position"] for s in js])
        np.testing.assert_allclose(pos, py.position_m * [1, 1, -1], atol=1e-12)
        q = np.array([s["orientation"] for s in js])
        q_py = py.orientation_xyzw / np.linalg.norm(py.orientation_xyzw, axis=1, keepdims=True)
        np.testing.assert_allclose(q, q_py * [-1, -1, 1, 1], atol=1e-12)
        # and the rotation is S R S with S = diag(1, 1, -1)
        s = np.diag([1.0, 1.0, -1.0])
        np.testing.assert_allclose(
            Rotation.from_quat(q[:50]).as_matrix(),
            s @ Rotation.from_quat(q_py[:50]).as_matrix() @ s,
            atol=1e-9,
        )


def test_js_trace_writer_is_read_by_predictor_trace(node_bin, tmp_path):
    t0_unix_ms = 1_765_526_400_000.0  # 2025-12-12T08:00:00Z
    rot = Rotation.from_euler("yx", [[0.3 * i, -0.1 * i] for i in range(40)], degrees=True)
    poses = [[t0_unix_ms + 11.1 * i, [0.01 * i, 1.6, -0.02 * i], rot[i].as_quat().tolist()] for i in range(40)]
    src = tmp_path / "poses.json"
    src.write_text(json.dumps(poses))
    r = _node(node_bin, str(JS_DIR / "trace_tool.mjs"), "record", str(src))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "recorded.csv"
    out.write_text(r.stdout)
    tr = load_trace(out)
    assert len(tr) == 40
    np.testing.assert_allclose(tr.t_s - tr.t_s[0], 0.0111 * np.arange(40), atol=1e-6)
    np.testing.assert_allclose(tr.position_m, np.array([p[1] for p in poses]) * [1, 1, -1], atol=1e-12)
    unity = Rotation.from_quat(tr.orientation_xyzw)
    s = np.diag([1.0, 1.0, -1.0])
    np.testing.assert_allclose(unity.as_matrix(), s @ rot.as_matrix() @ s, atol=1e-9)
    assert tr.start_ticks == 621355968000000000 + int(t0_unix_ms) * 10000


def test_js_protocol_constants_agree_with_the_servers(node_bin):
    from server.protocol import constants

    script = (
        "import('./js/protocol_constants.js').then(c => console.log(JSON.stringify("
        "{version: c.PROTOCOL_VERSION, codecs: c.CODECS, eye: c.EYE_HEIGHT_M, poses: c.POSE_CHANNEL_LABEL})))"
    )
    r = _node(node_bin, "--input-type=module", "-e", script)
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js == {
        "version": constants.PROTOCOL_VERSION,
        "codecs": list(constants.CODECS),
        "eye": constants.EYE_HEIGHT_M,
        "poses": constants.POSE_CHANNEL_LABEL,
    }


def test_js_reconnect_schedule_is_the_fake_headsets(node_bin):
    """connection.js's RECONNECT and its waits equal headset/reconnect.py's, at every attempt and jitter draw."""
    from headset.reconnect import RECONNECT

    attempts = list(range(8))
    draws = [0.0, 0.25, 0.5, 0.75, 0.999]
    script = (
        "import('./js/connection.js').then(c => console.log(JSON.stringify({schedule: c.RECONNECT, "
        f"waits: {attempts}.map(a => {draws}.map(u => c.reconnectWaitMs(a, u)))}})))"
    )
    r = _node(node_bin, "--input-type=module", "-e", script)
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js["schedule"] == {
        "firstMs": RECONNECT.first_s * 1000.0,
        "factor": RECONNECT.factor,
        "capMs": RECONNECT.cap_s * 1000.0,
        "jitter": RECONNECT.jitter,
    }
    python_ms = np.array([[RECONNECT.wait_s(a, u) * 1000.0 for u in draws] for a in attempts])
    np.testing.assert_allclose(js["waits"], python_ms, atol=0.5)  # connection.js rounds to whole ms for setTimeout
    # the waits grow and then stay at the cap: a client that keeps failing (refused at once) never waits longer
    assert js["waits"][-1] == js["waits"][-2] and np.max(js["waits"]) <= RECONNECT.longest_wait_s * 1000.0


def test_js_quaternions_agree_with_the_python_toolkit(node_bin, tmp_path):
    """quat.js on random quaternions (scalar last, as on the wire) against predictor.quaternion(_floats)."""
    rng = np.random.default_rng(7)
    n = 400
    a = qa.normalise(rng.normal(size=(n, 4)))
    b = qa.normalise(rng.normal(size=(n, 4)))
    # a quarter of the pairs close together (slerp.js's linear branch, dot > 0.9995), some of them sign-flipped
    close = slice(0, n // 4)
    b[close] = qa.multiply(qa.exp_rotvec(rng.normal(0, 0.01, (n // 4, 3))), a[close]) * rng.choice([-1, 1], (n // 4, 1))
    v = rng.normal(size=(n, 3))
    u = rng.uniform(0, 1, n)
    raw = rng.normal(size=(n, 4)) * 10.0 ** rng.uniform(-3, 3, (n, 1))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, n)
    data = {"a": a, "b": b, "v": v, "u": u, "raw": raw, "axis": axis, "angle": angle}
    src = tmp_path / "quats.json"
    src.write_text(json.dumps({k: x.tolist() for k, x in data.items()}))
    r = _node(node_bin, str(JS_DIR / "quat_tool.mjs"), str(src))
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    rows = [(tuple(x), tuple(y)) for x, y in zip(a.tolist(), b.tolist(), strict=True)]

    # the same expressions in the same order: the same doubles
    np.testing.assert_array_equal(js["multiply"], [qf.multiply(x, y) for x, y in rows])
    np.testing.assert_array_equal(js["multiply"], qa.multiply(a, b))
    np.testing.assert_array_equal(js["conjugate"], qa.conjugate(a))
    np.testing.assert_array_equal(js["webxrToUnity"], qa.mirror_z(a))  # convention.js: WebXR <-> Unity

    np.testing.assert_allclose(js["normalize"], [qf.normalise(q) for q in raw.tolist()], rtol=0, atol=1e-15)
    assert "no direction" in js["normalizeZero"]  # the JS throws where normalise() returns the identity
    np.testing.assert_allclose(js["rotate"], qa.rotate(a, v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(js["fromAxisAngle"], qa.exp_rotvec(axis * angle[:, None]), rtol=0, atol=1e-15)
    mat4 = np.array(js["toMat4"]).reshape(n, 4, 4).transpose(0, 2, 1)  # column-major, as WebGL takes it
    np.testing.assert_allclose(mat4[:, :3, :3], qa.to_matrix(a), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mat4[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))
    np.testing.assert_array_equal(mat4[:, :3, 3], 0.0)
    # an arccos of the same dot product (the JS does not normalise: unit inputs here)
    np.testing.assert_allclose(js["angleBetweenDeg"], [qf.geodesic_angle_deg(x, y) for x, y in rows], rtol=0, atol=1e-9)
    far = np.abs(np.sum(a * b, axis=1)) < 0.999  # away from arccos's ill-conditioned end
    np.testing.assert_allclose(
        np.array(js["angleBetweenDeg"])[far], qa.geodesic_angle_deg(a, b)[far], rtol=0, atol=1e-12
    )

    # slerp: the same great-circle interpolation, except that quat.js interpolates linearly (and normalises) when
    # the two are within acos(0.9995) = 1.8 deg of each other
    py_slerp = np.array([qf.slerp(x, y, w) for (x, y), w in zip(rows, u, strict=True)])
    linear = np.abs(np.sum(a * b, axis=1)) > 0.9995
    assert 50 < np.count_nonzero(linear) < n - 50
    np.testing.assert_allclose(np.array(js["slerp"])[~linear], py_slerp[~linear], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(js["slerp"])[linear], py_slerp[linear], rtol=0, atol=1e-6)  # measured 3e-8

    np.testing.assert_allclose(js["lerp3"], v + (np.roll(v, -1, axis=0) - v) * u[:, None], rtol=0, atol=1e-15)
    np.testing.assert_allclose(js["distance3"], np.linalg.norm(v - np.roll(v, -1, axis=0), axis=1), rtol=0, atol=1e-15)
