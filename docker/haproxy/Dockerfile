ARG BASE_IMAGE=debian:bookworm-slim
# vvcast front door: Debian's HAProxy with docker/haproxy/haproxy.cfg (docs/scale-out.md). Build from the
# repository root:
#   docker build -f docker/haproxy/Dockerfile -t vvcast-haproxy .     (or: docker compose -f compose.fleet.yaml build)
# Configuration comes from the environment (VVCAST_FLEET_BIND, VVCAST_NODE1..3, VVCAST_NODE_CAPACITY; the cfg's
# header lists them). SIGUSR1 stops it gracefully (no new connections, open sessions run on), SIGUSR2 reloads.
FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
 && apt-get install -y --no-install-recommends haproxy \
 && rm -rf /var/lib/apt/lists/*
COPY docker/haproxy/haproxy.cfg /etc/haproxy/haproxy.cfg
COPY docker/haproxy/errors/ /etc/haproxy/errors/
RUN haproxy -c -f /etc/haproxy/haproxy.cfg
USER haproxy
EXPOSE 8080
ENTRYPOINT ["haproxy", "-W", "-db", "-f", "/etc/haproxy/haproxy.cfg"]
