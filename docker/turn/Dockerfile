ARG BASE_IMAGE=debian:bookworm-slim
# TURN relay (coturn from Debian) for clients behind NAT. Build from the repository root:
#   docker build -f docker/turn/Dockerfile -t vvcast-turn .        (or: docker compose build)
FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
 && apt-get install -y --no-install-recommends coturn python3 \
 && rm -rf /var/lib/apt/lists/*
# Same uid as the vvcast image: both share the data volume (turn/credentials), whichever mounts it first.
RUN groupadd --system --gid 10001 vvcast \
 && useradd --system --uid 10001 --gid vvcast --home-dir /data --shell /usr/sbin/nologin vvcast \
 && mkdir -p /data/turn && chown -R vvcast:vvcast /data
COPY docker/turn/entrypoint.sh /usr/local/bin/turn-entrypoint
VOLUME /data
USER vvcast
ENV VVCAST_TURN_PORT=3478 VVCAST_TURN_MIN_PORT=49160 VVCAST_TURN_MAX_PORT=49200 VVCAST_TURN_REALM=vvcast
EXPOSE 3478/udp 3478/tcp
ENTRYPOINT ["/usr/local/bin/turn-entrypoint"]
