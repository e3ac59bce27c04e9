"""server.stream.malloc_tuning on this machine's glibc: with the threshold fixed, a frame-sized block allocated
after one was freed is still its own mapping (returned to the system on free); with glibc's sliding threshold it
comes from the heap. Each case runs in a fresh interpreter (mallopt settings are process-wide)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]

PROBE = r"""
import ctypes, json, sys
sys.path.insert(0, sys.argv[1])
class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.mallinfo2.restype = MallInfo2
tuned = None
if sys.argv[2] == "tuned":
    from server.stream.malloc_tuning import tune_malloc
    t = tune_malloc()
    tuned = [t.arena_max, t.mmap_threshold]
size = 640 * 480 * 3  # one 640x480 RGB frame
libc.free(libc.malloc(size))  # glibc raises its threshold to this size here unless it is fixed
block = libc.malloc(size)
info = libc.mallinfo2()
print(json.dumps({"tuned": tuned, "mmapped_blocks": info.hblks, "mmapped_bytes": info.hblkhd}))
"""


def _probe(mode: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, str(ROOT), mode], env=env, capture_output=True, text=True, timeout=60, check=True
    )
    return json.loads(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="not Linux: glibc's mallopt")
def test_fixed_threshold_keeps_frames_mapped() -> None:
    untuned, tuned = _probe("default"), _probe("tuned")
    assert tuned["tuned"] == [True, True]
    assert untuned["mmapped_bytes"] < 640 * 480 * 3  # the sliding threshold put the second frame on the heap
    assert tuned["mmapped_bytes"] >= 640 * 480 * 3


def test_environment_setting_wins() -> None:
    env = {**os.environ, "MALLOC_ARENA_MAX": "4", "MALLOC_MMAP_THRESHOLD_": "65536"}
    code = "import sys; sys.path.insert(0, sys.argv[1]); from server.stream.malloc_tuning import tune_malloc; "
    code += "t = tune_malloc(); print(t.arena_max, t.mmap_threshold)"
    out = subprocess.run([sys.executable, "-c", code, str(ROOT)], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["None", "None"]
