# vvcast fleet on one machine: three render nodes behind an HAProxy front door, and the TURN relay
# (docs/scale-out.md). What Kubernetes runs across many machines (docker/k8s/), shown on one:
#   docker compose -f compose.fleet.yaml up        (or Debian's docker-compose 1.29)
# Then open http://HOST:8080/?token=TOKEN (`docker compose -f compose.fleet.yaml exec render1 cat /data/token`).
#
# Every service uses the host's network (docs/docker.md says why: WebRTC's UDP ports are picked at run time).
# Each render node binds its own loopback address (127.0.0.11-13, port VVCAST_NODE_PORT, 8081: the front door has
# 8080 on every address), so only the front door reaches
# their HTTP side; their media goes out over the host's own addresses or through the TURN relay. The nodes share
# the data volume, hence one token, and the TURN secret's volume, from which each node mints its sessions'
# time-limited TURN credentials (the turn service sees only that volume).
#
# Capacity: VVCAST_MAX_SESSIONS per node (default 2 here: 640x480 on a 2-core box holds 2-3), which is also each
# node's maxconn in the front door. `docker compose -f compose.fleet.yaml stop render2` drains that node: its
# clients are told to move (close 1012) and reconnect through the front door to the others.
# This file stands alone (it does not extend compose.yaml) so that either can change without breaking the other.

x-render: &render
  build:
    context: .
    dockerfile: docker/Dockerfile
  image: vvcast:local
  pull_policy: build  # a local image: never look for it in a registry
  network_mode: host
  restart: unless-stopped
  depends_on:
    - turn
  stop_signal: SIGTERM
  stop_grace_period: 30s  # longer than VVCAST_DRAIN_S: the node drains before Docker kills it
  healthcheck:  # the image's check asks 127.0.0.1; a node here listens on its own 127.0.0.x
    test: ["CMD", "python3", "-c", "import os, urllib.request as u; u.urlopen('http://%s:%s/healthz' % (os.environ['VVCAST_HOST'], os.environ['VVCAST_PORT']), timeout=4)"]
    interval: 10s
    timeout: 5s
    start_period: 30s
    retries: 3
  volumes:
    - vvcast-data:/data
    - vvcast-turn-secret:/turn-secret  # the TURN secret only, shared with turn: every node mints from it

x-render-env: &render-env
  VVCAST_PORT: ${VVCAST_NODE_PORT:-8081}
  VVCAST_TLS: "off"  # plain http behind the front door (terminate TLS there or in front of it)
  VVCAST_MAX_SESSIONS: ${VVCAST_MAX_SESSIONS:-2}
  VVCAST_DRAIN_S: ${VVCAST_DRAIN_S:-10}
  VVCAST_TURN_URLS: turn:${VVCAST_PUBLIC_HOST:-localhost}:${VVCAST_TURN_PORT:-3478}?transport=udp,turn:${VVCAST_PUBLIC_HOST:-localhost}:${VVCAST_TURN_PORT:-3478}?transport=tcp
  VVCAST_TURN_SECRET_FILE: /turn-secret/secret  # per-session TURN REST credentials from one shared secret
  # unset, these keep their defaults (docs/server.md, docs/docker.md)
  VVCAST_TOKEN:
  VVCAST_TURN_TTL_S:
  VVCAST_ICE_SERVER:
  VVCAST_ICE_SERVERS:  # the old name of VVCAST_ICE_SERVER, still read (with a warning)
  VVCAST_ASSET:
  VVCAST_PREDICTOR:
  VVCAST_FPS:
  VVCAST_CODEC:
  VVCAST_WIDTH:
  VVCAST_HEIGHT:
  VVCAST_BITRATE_KBPS:
  VVCAST_LOG_LEVEL:

services:
  front:
    build:
      context: .
      dockerfile: docker/haproxy/Dockerfile
    image: vvcast-haproxy:local
    pull_policy: build
    network_mode: host
    restart: unless-stopped
    stop_signal: SIGUSR1  # HAProxy's soft stop: no new connections, open sessions go on
    depends_on:
      - render1
      - render2
      - render3
    environment:
      VVCAST_FLEET_BIND: ${VVCAST_FLEET_BIND:-0.0.0.0:8080}
      VVCAST_FLEET_STATS_BIND: ${VVCAST_FLEET_STATS_BIND:-127.0.0.1:8404}
      VVCAST_NODE1: 127.0.0.11:${VVCAST_NODE_PORT:-8081}
      VVCAST_NODE2: 127.0.0.12:${VVCAST_NODE_PORT:-8081}
      VVCAST_NODE3: 127.0.0.13:${VVCAST_NODE_PORT:-8081}
      VVCAST_NODE_CAPACITY: ${VVCAST_MAX_SESSIONS:-2}

  render1:
    <<: *render
    environment:
      <<: *render-env
      VVCAST_HOST: 127.0.0.11

  render2:
    <<: *render
    environment:
      <<: *render-env
      VVCAST_HOST: 127.0.0.12

  render3:
    <<: *render
    environment:
      <<: *render-env
      VVCAST_HOST: 127.0.0.13

  turn:
    build:
      context: .
      dockerfile: docker/turn/Dockerfile
    image: vvcast-turn:local
    pull_policy: build
    network_mode: host
    restart: unless-stopped
    volumes:
      - vvcast-turn-secret:/turn-secret  # its only volume: no token, no TLS key
    environment:
      VVCAST_TURN_SECRET_FILE: /turn-secret/secret
      VVCAST_TURN_PORT: ${VVCAST_TURN_PORT:-3478}
      VVCAST_TURN_MIN_PORT: ${VVCAST_TURN_MIN_PORT:-49160}
      VVCAST_TURN_MAX_PORT: ${VVCAST_TURN_MAX_PORT:-49200}
      VVCAST_TURN_EXTERNAL_IP:
      VVCAST_TURN_PEERS:
      VVCAST_TURN_ALLOWED_PEER_IPS:

volumes:
  vvcast-data:
  vvcast-turn-secret:
