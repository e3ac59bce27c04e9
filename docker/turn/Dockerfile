ARG BASE_IMAGE=debian:bookworm-slim
# TURN relay (coturn from Debian) for clients behind NAT. Build from the repository root:
#   docker build -f docker/turn/Dockerfile -t vvcast-turn .        (or: docker compose build)
FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
 && apt-get install -y --no-install-recommends coturn python3 \
 && rm -rf /var/lib/apt/lists/*
# Same uid as the vvcast image: both share the TURN secret's volume (/turn-secret, nothing else in it), whichever
# mounts it first. The entrypoint writes coturn's configuration (with the secret, mode 0600) to /tmp, a tmpfs in
# compose.yaml; the rest of the file system can be read-only.
RUN groupadd --system --gid 10001 vvcast \
 && useradd --system --uid 10001 --gid vvcast --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin vvcast \
 && mkdir -p /turn-secret && chown vvcast:vvcast /turn-secret && chmod 0700 /turn-secret
COPY docker/turn/entrypoint.sh docker/turn/turnserver_conf.py /usr/local/lib/vvcast-turn/
VOLUME /turn-secret
USER vvcast
ENV VVCAST_TURN_SECRET_FILE=/turn-secret/secret VVCAST_TURN_CONFIG_FILE=/tmp/turnserver.conf
EXPOSE 3478/udp 3478/tcp
ENTRYPOINT ["/bin/sh", "/usr/local/lib/vvcast-turn/entrypoint.sh"]
