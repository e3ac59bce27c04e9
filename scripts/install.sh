#!/usr/bin/env bash
# Installs everything vvcast and its tests need on a fresh Debian 12 machine (run as root for the apt step):
# Mesa EGL/OSMesa (and the X client libraries that pyrender's pyglet import loads even headless), Debian's
# Chromium, iproute2 (network namespaces), openssl (the Docker entrypoint's certificate), coturn (the TURN relay
# that tests/turn run on loopback with the TURN image's configuration; its system service is left off), haproxy and
# kubectl (the fleet tests), a Python venv with the project, the web client's npm packages (pinned in
# client_web/package-lock.json), and the demo assets.
set -euo pipefail
cd "$(dirname "$0")/.."

# haproxy: the fleet test's front door (tests/fleet); kubectl (Debian's kubernetes-client, unless a kubectl is
# already installed) for `kubectl kustomize` of docker/k8s
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 libx11-6 libxext6 libxrender1 chromium iproute2 openssl haproxy
  coturn                                          # tests/turn: a real TURN relay
  iptables libnetfilter-queue-dev build-essential)  # benchmarks.network (loss, blackout, delay)
command -v kubectl >/dev/null 2>&1 || APT_PACKAGES+=(kubernetes-client)
missing=()
for p in "${APT_PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    if [[ " ${missing[*]} " == *" coturn "* ]] && command -v systemctl >/dev/null && [ -d /run/systemd/system ]; then
      systemctl disable --now coturn >/dev/null 2>&1 || true  # the tests start their own; no relay on 3478 here
    fi
  else
    echo "install.sh: missing Debian packages: ${missing[*]} (run as root, or apt-get install them)" >&2
    exit 1
  fi
fi

PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test,netbench]' -c constraints.txt

if [ -f client_web/package-lock.json ]; then
  (cd client_web && npm ci --no-audit --no-fund --silent)
fi

if .venv/bin/vvcast assets --help >/dev/null 2>&1; then
  .venv/bin/vvcast assets build
  # the demo's mesh levels of detail, beside it: no server then builds them in the background (docs/rendering.md)
  .venv/bin/python -m server.render.mesh_levels_pool
fi
