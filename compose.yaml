# vvcast: `docker compose up` (or Debian's `docker-compose up`) runs the render server with the demo content
# and a TURN relay on this machine, with no configuration. On an NVIDIA machine add the GPU file:
#   docker compose -f compose.yaml -f compose.gpu.yaml up
# Then open https://localhost:8443/?token=TOKEN, where TOKEN is in the data volume (generated on first start;
# the log says where, never the token itself): `docker compose exec vvcast cat /data/token`.
# docs/docker.md has every variable, docs/security.md what is protected how (the TURN relay: "The TURN relay").
#
# Both services use the host's network: WebRTC media goes over UDP ports that aiortc picks at run time, which
# a port mapping cannot publish, and coturn relays on a port range. So there is no `ports:` here: the server
# listens on VVCAST_PORT (8443) and coturn on VVCAST_TURN_PORT (3478) of the host itself.
#
# Both run as uid 10001 with no capabilities at all (ports above 1024, nothing privileged), no way to gain
# privileges (no-new-privileges: setuid binaries do not elevate), a read-only root file system with a small
# tmpfs at /tmp, and memory and process limits. The turn service sees only the TURN secret's volume, never the
# token, the TLS key or anything else of vvcast-data.

services:
  vvcast:
    build:
      context: .
      dockerfile: docker/Dockerfile
    image: vvcast:local
    pull_policy: build  # a local image: never look for it in a registry
    network_mode: host
    restart: unless-stopped
    depends_on:
      - turn
    volumes:
      - vvcast-data:/data  # token, TLS certificate and key, your assets and traces ($HOME: Mesa's shader cache)
      - vvcast-turn-secret:/turn-secret  # the TURN secret only, shared with turn
    read_only: true
    tmpfs:
      - /tmp:size=64m  # the health check's URL file; nothing else writes outside the volumes
    cap_drop:
      - ALL  # nothing is added back: port 8443, a non-root user, no raw sockets
    security_opt:
      - no-new-privileges:true
    # Limits against a runaway, not a sizing: each session is a render thread with its GL context (llvmpipe
    # starts a thread per core) and an encoder (libx264 too); raise both for many sessions or large frames.
    mem_limit: ${VVCAST_MEM_LIMIT:-4g}
    pids_limit: 4096  # a literal: docker-compose 1.29 passes an interpolated one on as a string, which fails
    environment:
      VVCAST_HOST: ${VVCAST_HOST:-0.0.0.0}
      VVCAST_PORT: ${VVCAST_PORT:-8443}
      VVCAST_TLS: ${VVCAST_TLS:-auto}
      # extra names (DNS or IP, comma separated) for the self-signed certificate: your host's public name
      VVCAST_TLS_NAMES: ${VVCAST_PUBLIC_HOST:-}
      # TURN for clients behind NAT: the URL clients are given must reach this host from outside. Each session
      # gets its own credential for it, valid VVCAST_TURN_TTL_S (default 3600 s), minted from the shared secret.
      VVCAST_TURN_URLS: turn:${VVCAST_PUBLIC_HOST:-localhost}:${VVCAST_TURN_PORT:-3478}?transport=udp,turn:${VVCAST_PUBLIC_HOST:-localhost}:${VVCAST_TURN_PORT:-3478}?transport=tcp
      VVCAST_TURN_SECRET_FILE: /turn-secret/secret
      # Set in your shell (or an .env file) to override; unset, they keep their defaults (docs/server.md).
      VVCAST_TOKEN:
      VVCAST_TURN_TTL_S:
      VVCAST_ICE_SERVER:
      VVCAST_ICE_SERVERS:  # the old name of VVCAST_ICE_SERVER, still read (with a warning)
      VVCAST_CERT:
      VVCAST_KEY:
      VVCAST_ASSET:
      VVCAST_PREDICTOR:
      VVCAST_FPS:
      VVCAST_CODEC:
      VVCAST_WIDTH:
      VVCAST_HEIGHT:
      VVCAST_LAT_MS:
      VVCAST_BITRATE_KBPS:
      VVCAST_BACKEND:
      VVCAST_MAX_SESSIONS:
      # render processes behind the one port (docs/server.md, "Several processes"): auto is one per two cores, as
      # many as mem_limit holds; 1 for a single process
      VVCAST_PROCESSES: ${VVCAST_PROCESSES:-auto}
      VVCAST_LOG_LEVEL:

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
    read_only: true
    tmpfs:
      - /tmp:size=16m  # turnserver.conf (mode 0600, holds the secret) and the pid file
    cap_drop:
      - ALL  # nothing is added back: ports 3478 and 49160-49200, a non-root user
    security_opt:
      - no-new-privileges:true
    mem_limit: ${VVCAST_TURN_MEM_LIMIT:-512m}
    pids_limit: 256  # coturn runs a relay thread per CPU core
    environment:
      VVCAST_TURN_SECRET_FILE: /turn-secret/secret
      VVCAST_TURN_PORT: ${VVCAST_TURN_PORT:-3478}
      VVCAST_TURN_MIN_PORT: ${VVCAST_TURN_MIN_PORT:-49160}
      VVCAST_TURN_MAX_PORT: ${VVCAST_TURN_MAX_PORT:-49200}
      # unset, these keep turnserver_conf.py's defaults (docs/docker.md)
      VVCAST_TURN_EXTERNAL_IP:
      VVCAST_TURN_PEERS:
      VVCAST_TURN_ALLOWED_PEER_IPS:
      VVCAST_TURN_USER_QUOTA:
      VVCAST_TURN_TOTAL_QUOTA:
      VVCAST_TURN_MAX_BPS:

volumes:
  vvcast-data:
  vvcast-turn-secret:
