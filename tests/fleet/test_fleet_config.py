"""The fleet's files, validated offline: both HAProxy configs (`haproxy -c`), compose.fleet.yaml (docker-compose 1.29
and the compose spec), and the Kubernetes overlays (`kubectl kustomize`, then `kubernetes-validate` against the
schemas of Kubernetes K8S_VERSION, strict: unknown fields fail). No cluster, no Docker engine."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from needs import docker_compose, tool

REPO = Path(__file__).resolve().parents[2]
K8S = REPO / "docker" / "k8s"
K8S_VERSION = "1.30.0"  # the oldest Kubernetes these manifests are checked against (autoscaling/v2, policy/v1)
OVERLAYS = ("cpu", "nvidia-gpu")
CAPACITY = {"cpu": "2", "nvidia-gpu": "8"}


def _tool(name: str) -> str:
    return tool(name)  # missing: skips, and fails under CI (scripts/install.sh installs it)


@pytest.mark.parametrize("cfg", ["docker/haproxy/haproxy.cfg", "docker/k8s/base/haproxy.cfg"])
def test_haproxy_configs_are_valid(cfg: str) -> None:
    out = subprocess.run([_tool("haproxy"), "-c", "-f", str(REPO / cfg)], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stdout + out.stderr
    text = "\n".join(line.split("#")[0] for line in (REPO / cfg).read_text().splitlines())  # settings only
    for needed in (
        "balance leastconn",
        "GET /readyz",
        "timeout tunnel",
        "retry-on",
        "option redispatch",
        "errorfile 503",
    ):
        assert needed in text, needed
    assert "shutdown-sessions" not in text  # a node marked down because it is full keeps its sessions


def test_the_full_answer_is_one_file_in_both_places() -> None:
    a = (REPO / "docker/haproxy/errors/fleet-full.http").read_bytes()
    assert a == (K8S / "base" / "fleet-full.http").read_bytes()
    assert a.startswith(b"HTTP/1.1 503 Full") and b"\r\n\r\n" in a


def test_compose_fleet_validates() -> None:
    compose = docker_compose()  # installed here as root when absent, so not only after the Docker test
    out = subprocess.run(
        [compose, "-f", str(REPO / "compose.fleet.yaml"), "config"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    text = (REPO / "compose.fleet.yaml").read_text()
    for key in ("name:", "develop:", "gpus:"):  # v2-only keys that 1.29 rejects
        assert not re.search(rf"(?m)^\s*{key}", text), key
    resolved = yaml.safe_load(out.stdout)["services"]
    assert {"front", "render1", "render2", "render3", "turn"} <= set(resolved)
    hosts = {resolved[f"render{i}"]["environment"]["VVCAST_HOST"] for i in (1, 2, 3)}
    assert hosts == {"127.0.0.11", "127.0.0.12", "127.0.0.13"}
    front = resolved["front"]["environment"]
    assert {front[f"VVCAST_NODE{i}"] for i in (1, 2, 3)} == {f"{h}:8081" for h in hosts}
    assert front["VVCAST_NODE_CAPACITY"] == resolved["render1"]["environment"]["VVCAST_MAX_SESSIONS"]


def test_compose_fleet_validates_against_the_compose_spec() -> None:
    checker = Path(sys.executable).with_name("check-jsonschema")
    out = subprocess.run(
        [str(checker), "--builtin-schema", "vendor.compose-spec", str(REPO / "compose.fleet.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def _kustomize(overlay: str) -> list[dict]:
    out = subprocess.run(
        [_tool("kubectl"), "kustomize", str(K8S / "overlays" / overlay)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return [d for d in yaml.safe_load_all(out.stdout) if d]


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_k8s_overlay_builds_and_validates(overlay: str, tmp_path: Path) -> None:
    docs = _kustomize(overlay)
    built = tmp_path / f"{overlay}.yaml"
    built.write_text(yaml.safe_dump_all(docs))
    validate = Path(sys.executable).with_name("kubernetes-validate")
    out = subprocess.run(
        [str(validate), "--strict", "-k", K8S_VERSION, str(built)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "passed" in out.stdout and "fail" not in out.stdout.lower(), out.stdout

    kinds = {(d["kind"], d["metadata"]["name"]) for d in docs}
    for needed in [
        ("Deployment", "vvcast-render"),
        ("Service", "vvcast-render"),
        ("PodDisruptionBudget", "vvcast-render"),
        ("HorizontalPodAutoscaler", "vvcast-render"),
        ("Deployment", "vvcast-front"),
        ("Service", "vvcast-front"),
        ("DaemonSet", "vvcast-turn"),
    ]:
        assert needed in kinds, needed
    by = {(d["kind"], d["metadata"]["name"]): d for d in docs}
    render = by[("Deployment", "vvcast-render")]["spec"]["template"]["spec"]
    (vvcast,) = render["containers"]
    env = {e["name"]: e.get("value") for e in vvcast["env"]}
    assert env["VVCAST_MAX_SESSIONS"] == CAPACITY[overlay]
    assert vvcast["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert "kill -TERM 1" in " ".join(vvcast["lifecycle"]["preStop"]["exec"]["command"])
    assert render["terminationGracePeriodSeconds"] > float(env["VVCAST_DRAIN_S"])
    assert "VVCAST_TURN_SECRET" in env
    front = by[("Deployment", "vvcast-front")]["spec"]["template"]["spec"]["containers"][0]
    assert {e["name"]: e.get("value") for e in front["env"]}["VVCAST_NODE_CAPACITY"] == CAPACITY[overlay]
    hpa = by[("HorizontalPodAutoscaler", "vvcast-render")]["spec"]
    target = hpa["metrics"][0]["pods"]
    assert target["metric"]["name"] == "vvcast_sessions_open"
    # the target leaves free slots: 75 % of a pod's capacity
    value = target["target"]["averageValue"]
    value = float(value[:-1]) / 1000 if str(value).endswith("m") else float(value)
    assert value == 0.75 * float(CAPACITY[overlay])
    assert by[("DaemonSet", "vvcast-turn")]["spec"]["template"]["spec"]["hostNetwork"] is True
    headless = by[("Service", "vvcast-render")]["spec"]
    assert headless["clusterIP"] == "None" and headless["publishNotReadyAddresses"] is True
    if overlay == "nvidia-gpu":
        assert vvcast["resources"]["limits"]["nvidia.com/gpu"] == 1
