"""`vvcast serve --processes`: the placement rule, the number of workers and their shares of --max-sessions, the
option's bad values (one line each, from the command line and the environment), the workers' command line, and
the box's /metrics summed from real registries."""

from __future__ import annotations

import subprocess
import sys

import pytest
from prometheus_client.parser import text_string_to_metric_families

from server.config import ConfigError, load
from server.session.metrics import ServerMetrics
from server.web.box.metrics_sum import box_exposition, sum_expositions
from server.web.box.placement import WorkerLoad, choose, wait_for_restart
from server.web.box.pool import Worker, worker_argv
from server.web.box.sizing import WORKER_BYTES, BoxResources, resolve_processes, session_shares

GIB = 1024**3


def _w(index: int, sessions: int, cpu: float = 0.0, *, up: bool = True, room: int = 4, draining: bool = False):
    return WorkerLoad(index, up, sessions, room, cpu, draining)


def test_the_worker_with_fewest_sessions_takes_the_next():
    assert choose([_w(0, 2), _w(1, 1), _w(2, 3)]) == 1


def test_equal_sessions_go_to_the_worker_using_less_cpu_then_to_the_lower_number():
    assert choose([_w(0, 1, 0.9), _w(1, 1, 0.4), _w(2, 2, 0.0)]) == 1
    assert choose([_w(0, 1, 0.5), _w(1, 1, 0.5)]) == 0
    assert choose([_w(1, 1, 0.5), _w(0, 1, 0.5)]) == 0  # the same loads give the same choice, whatever the order


def test_full_draining_and_down_workers_take_none():
    assert choose([_w(0, 4), _w(1, 0, up=False), _w(2, 0, draining=True), _w(3, 3)]) == 3
    assert choose([_w(0, 4), _w(1, 0, up=False), _w(2, 0, draining=True)]) is None
    assert choose([]) is None


def test_placing_sessions_one_after_another_spreads_them_evenly():
    sessions = [0, 0, 0]
    for _ in range(7):
        i = choose([_w(n, s) for n, s in enumerate(sessions)])
        sessions[i] += 1
    assert sorted(sessions) == [2, 2, 3]


def test_a_session_waits_for_a_worker_coming_back_only_while_the_others_each_have_one():
    back = WorkerLoad(0, False, 0, 4, coming_back=True)
    assert wait_for_restart([back, _w(1, 2)])  # the dead worker's headsets reconnect: not all onto worker 1
    assert wait_for_restart([back, _w(1, 4)])  # none has room: wait for it rather than say full
    assert not wait_for_restart([back, _w(1, 1), _w(2, 0)])  # worker 2 is idle: no reason to wait
    assert not wait_for_restart([_w(0, 0, up=False), _w(1, 2)])  # down, not coming back (failed to start)
    assert not wait_for_restart([_w(0, 3), _w(1, 2)])


def test_only_a_worker_that_died_while_serving_is_coming_back():
    w = Worker(0, 4)
    assert not w.coming_back  # its first start
    w.state, w.error = "exited", "exited (killed by SIGKILL) after serving 12.0 s"
    assert w.coming_back
    w.state = "starting"  # started again: the error stays until it is up
    assert w.coming_back
    w.state, w.error = "failed", "did not start (exit code 1): no GL"
    assert not w.coming_back
    w.state = "starting"
    assert not w.coming_back  # one that keeps failing is not waited for
    w.state, w.error = "up", None
    assert not w.coming_back


@pytest.mark.parametrize(
    ("cores", "mem_gib", "max_sessions", "expected"),
    [
        (32, 256, 64, 16),  # one per two cores
        (16, 256, 8, 8),  # no more than --max-sessions
        (2, 64, 8, 1),  # this box: one
        (3, 64, 8, 1),
        (1, 64, 8, 1),  # never 0
        (32, 2, 64, 4),  # memory: 2 GiB holds four of WORKER_BYTES
        (32, 0.1, 64, 1),  # short of memory for even one more: today's single process
    ],
)
def test_auto_is_one_worker_per_two_cores_within_memory_and_sessions(cores, mem_gib, max_sessions, expected):
    box = BoxResources(cores, int(mem_gib * GIB))
    assert resolve_processes(None, box, max_sessions) == expected


def test_auto_on_a_box_whose_memory_is_unknown_counts_the_cores():
    assert resolve_processes(None, BoxResources(8, None), 8) == 4


def test_more_processes_than_the_memory_holds_is_one_line_naming_the_option():
    box = BoxResources(64, 3 * WORKER_BYTES)
    assert resolve_processes(3, box, 8) == 3
    with pytest.raises(ConfigError) as err:
        resolve_processes(4, box, 8, "VVCAST_PROCESSES")
    message = str(err.value)
    assert message.startswith("VVCAST_PROCESSES 4: ") and "room for 3 worker(s)" in message and "\n" not in message


def test_one_process_is_never_refused_for_memory():
    assert resolve_processes(1, BoxResources(1, 0), 8) == 1


def test_max_sessions_is_split_across_the_workers():
    assert session_shares(8, 2) == [4, 4]
    assert session_shares(8, 3) == [3, 3, 2]
    assert session_shares(5, 5) == [1, 1, 1, 1, 1]
    assert sum(session_shares(17, 4)) == 17


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("0", "--processes: 0 must be >= 1"),
        ("-2", "--processes: -2 must be >= 1"),
        ("two", "--processes: 'two' is not a whole number or auto"),
        ("1.5", "--processes: '1.5' is not a whole number or auto"),
        ("9", "--processes 9 is more than --max-sessions 8: a worker would have no room for a session"),
    ],
)
def test_bad_processes_values_are_one_line(text, problem):
    with pytest.raises(ConfigError) as err:
        load({"processes": text}, {})
    assert str(err.value) == problem


def test_processes_from_the_environment_and_auto():
    assert load({}, {}).config.processes == 1  # the default: today's single process
    assert load({}, {"VVCAST_PROCESSES": "3"}).config.processes == 3
    assert load({}, {"VVCAST_PROCESSES": "auto"}).config.processes is None
    assert load({"processes": "2"}, {"VVCAST_PROCESSES": "auto"}).config.processes == 2  # the command line wins
    with pytest.raises(ConfigError, match=r"^VVCAST_PROCESSES: 0 must be >= 1$"):
        load({}, {"VVCAST_PROCESSES": "0"})


@pytest.mark.parametrize(
    ("args", "problem"),
    [
        (["--processes", "0"], "vvcast serve: error: --processes: 0 must be >= 1"),
        (["--processes", "many"], "vvcast serve: error: --processes: 'many' is not a whole number or auto"),
        (
            ["--processes", "100000", "--max-sessions", "100000"],
            "vvcast serve: error: --processes 100000: this box has ",
        ),
    ],
)
def test_vvcast_serve_says_a_bad_processes_value_in_one_line(args, problem):
    proc = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", *args, "--port", "0", "--log-level", "error"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(problem), proc.stderr


def test_a_workers_command_line_is_the_fronts_with_its_own_address_and_share():
    cli = {"port": "8443", "host": "0.0.0.0", "fps": "15", "ice_servers": ["stun:a:1", "stun:b:2"], "adapt": False}
    argv = worker_argv(cli, {"host": "127.0.0.1", "port": "0", "processes": "1", "max_sessions": "4"})
    assert argv == [
        "--port",
        "0",
        "--host",
        "127.0.0.1",
        "--fps",
        "15",
        "--ice-server",
        "stun:a:1",
        "--ice-server",
        "stun:b:2",
        "--no-adapt",
        "--processes",
        "1",
        "--max-sessions",
        "4",
    ]


def _worker_metrics(open_sessions: int, m2p_s: list[float]) -> str:
    m = ServerMetrics()
    m.sessions.inc(open_sessions)
    m.sessions_total.inc(open_sessions)
    for v in m2p_s:
        m.m2p_seconds.observe(v)
    m.set_hardware({"gpu": "none", "render_backend": "egl"})
    return m.exposition().decode()


def _samples(text: str) -> dict[tuple[str, tuple], float]:
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for f in text_string_to_metric_families(text)
        for s in f.samples
    }


def test_the_boxs_metrics_sum_the_workers_series():
    a, b = _worker_metrics(1, [0.03, 0.07]), _worker_metrics(2, [0.2])
    out = _samples(box_exposition([a, b], ["up", "up", "exited"], restarts=1).decode())
    assert out[("vvcast_sessions_open", ())] == 3
    assert out[("vvcast_sessions_opened_total", ())] == 3
    assert out[("vvcast_m2p_seconds_count", ())] == 3
    assert out[("vvcast_m2p_seconds_sum", ())] == pytest.approx(0.3)
    assert out[("vvcast_m2p_seconds_bucket", (("le", "0.05"),))] == 1
    assert out[("vvcast_m2p_seconds_bucket", (("le", "0.1"),))] == 2
    assert out[("vvcast_m2p_seconds_bucket", (("le", "+Inf"),))] == 3
    # an info series is one box's fact, not a count: the first worker's
    assert out[("vvcast_hardware_info", (("gpu", "none"), ("render_backend", "egl")))] == 1
    assert out[("vvcast_box_workers", (("state", "up"),))] == 2
    assert out[("vvcast_box_workers", (("state", "exited"),))] == 1
    assert out[("vvcast_box_worker_restarts_total", ())] == 1


def test_summing_one_worker_changes_nothing():
    a = _worker_metrics(2, [0.04])
    summed = {f.name: f for f in sum_expositions([a])}
    assert {f.name for f in text_string_to_metric_families(a)} == set(summed)
    assert _samples(a) == {
        (s.name, tuple(sorted(s.labels.items()))): s.value for f in summed.values() for s in f.samples
    }


def test_when_no_worker_starts_vvcast_serve_names_each_and_ends(tmp_path):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"not a glTF file at all")
    proc = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--processes", "2", "--asset", str(bad), "--port", "0"]
        + ["--log-level", "error"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vvcast serve: error: no worker started: worker 0 did not start"), (
        proc.stderr
    )
    assert "; worker 1 did not start (exit code 2): " in lines[0] and "broken.glb" in lines[0], lines[0]
