"""benchmarks/proc_cpu.py (benchmarks.processes' CPU accounting) on real processes: a server's share counts its
workers (descendants) and not other processes, and the box's idle share comes from /proc/stat."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from benchmarks.proc_cpu import box_times, tree_cpu_s


def test_a_tree_counts_its_descendants_only(tmp_path) -> None:
    code = (
        "import subprocess, sys, time\n"
        "t = time.process_time()\n"
        "while time.process_time() - t < 0.5: pass\n"
        "if sys.argv[1:] != ['leaf']:\n"
        "    subprocess.Popen([sys.executable, sys.argv[0], 'leaf'])\n"
        "time.sleep(60)\n"
    )
    script = tmp_path / "burn.py"
    script.write_text(code)
    bystander = subprocess.Popen([sys.executable, str(script), "leaf"])  # not in the tree measured
    root = subprocess.Popen([sys.executable, str(script)], start_new_session=True)  # its own group, with the leaf
    try:
        deadline = time.monotonic() + 30.0
        while tree_cpu_s(root.pid) < 0.95 and time.monotonic() < deadline:
            time.sleep(0.1)
        tree = tree_cpu_s(root.pid)
        assert 0.95 <= tree < 1.5, tree  # the child's 0.5 s and the grandchild's, not the bystander's
        assert tree_cpu_s(bystander.pid) < 0.8
        mine = os.times()
        assert tree_cpu_s(os.getpid()) >= mine.user + mine.system + tree - 0.05
    finally:
        os.killpg(root.pid, signal.SIGKILL)
        bystander.kill()
        for p in (root, bystander):
            p.wait()


def test_the_box_times_advance() -> None:
    idle0, total0 = box_times()
    t = time.process_time()
    while time.process_time() - t < 0.2:
        pass
    idle1, total1 = box_times()
    assert 0 <= idle1 - idle0 <= total1 - total0 and total1 > total0
