ARG BASE_IMAGE=debian:bookworm-slim
# vvcast render server. Build from the repository root:
#   docker build -f docker/Dockerfile -t vvcast .        (or: docker compose build)
# BASE_IMAGE stays a build argument so that CI can build without a registry (../shared/recipes/README.md).
# Same Debian base in every stage, so the venv made in `python` runs unchanged in the final stage.

# ---------------------------------------------------------------- web client's npm packages
FROM ${BASE_IMAGE} AS web
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
 && apt-get install -y --no-install-recommends nodejs npm ca-certificates \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src/client_web
COPY client_web/package.json client_web/package-lock.json ./
RUN npm ci --omit=dev --no-audit --no-fund --ignore-scripts \
 && rm -rf /root/.npm

# ---------------------------------------------------------------- Python venv with the project
FROM ${BASE_IMAGE} AS python
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
 && rm -rf /var/lib/apt/lists/*
RUN python3 -m venv /opt/venv && /opt/venv/bin/pip install -q --upgrade pip
# The project keeps the repository's layout at /app (server/, headset/, predictor/, assets/, client_web/), installed
# editable, so that every path the code finds relative to its own files is the same as in a checkout.
WORKDIR /app
# Dependencies first (their layer survives edits to the code), then the project itself.
COPY pyproject.toml README.md constraints.txt ./
RUN python3 -c "import tomllib; d = tomllib.load(open('pyproject.toml', 'rb'));\
 print('\n'.join(d['project']['dependencies']))" > /tmp/requirements.txt \
 && /opt/venv/bin/pip install -q -r /tmp/requirements.txt -c constraints.txt
COPY predictor ./predictor
COPY server ./server
COPY headset ./headset
COPY assets ./assets
RUN /opt/venv/bin/pip install -q --no-deps -e . && rm -rf build

# ---------------------------------------------------------------- runtime
FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
# python3 for the venv; Mesa EGL + OSMesa (CPU rendering) behind libglvnd (libegl1, libgl1, libopengl0), which
# also dispatches to NVIDIA's EGL when the NVIDIA container runtime mounts it; the X client libraries that
# pyglet loads when pyrender's package is imported, even headless (without libxrender1 its import fails with
# "'NoneType' object has no attribute 'XRenderFindVisualFormat'"); openssl for the self-signed certificate;
# tini reaps and forwards signals.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      python3 ca-certificates openssl tini \
      libegl1 libegl-mesa0 libgl1 libopengl0 libgles2 libgl1-mesa-dri libosmesa6 libglvnd0 \
      libx11-6 libxext6 libxrender1 libxft2 libxinerama1 libxrandr2 libxss1 libxxf86vm1 libfontconfig1 \
 && rm -rf /var/lib/apt/lists/*
# NVIDIA EGL through libglvnd: the vendor file names libEGL_nvidia.so.0, which the NVIDIA container runtime
# mounts from the host driver (NVIDIA_DRIVER_CAPABILITIES graphics). Without it glvnd skips this vendor and
# uses Mesa (50_mesa.json), so the same image runs on CPU and GPU hosts.
# What the NVIDIA runtime mounts, and no more (not `all`: no display, ngx or 32-bit compat libraries):
# graphics = libEGL_nvidia and the GL core (rendering); video = libnvidia-encode (NVENC); compute = libcuda, which
# FFmpeg's h264_nvenc loads first to give the encoder its CUDA context; utility = nvidia-smi and NVML (the GPU's
# name in /healthz and start-up log, diagnosis).
COPY docker/10_nvidia.json /usr/share/glvnd/egl_vendor.d/10_nvidia.json
ENV NVIDIA_VISIBLE_DEVICES=all NVIDIA_DRIVER_CAPABILITIES=graphics,video,compute,utility

COPY --from=python /opt/venv /opt/venv
COPY --from=python /app /app
COPY client_web /app/client_web
COPY --from=web /src/client_web/node_modules /app/client_web/node_modules
COPY docker/entrypoint.sh /usr/local/bin/vvcast-entrypoint
COPY docker/healthcheck.py /usr/local/lib/vvcast-healthcheck.py
COPY benchmarks/gpu_check.py /app/benchmarks/gpu_check.py
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1

# The demo asset, built by the project's own generator into the image (the volume at /data is for your own
# assets and recorded traces), and its mesh levels of detail beside it (docs/rendering.md).
RUN vvcast assets build && python -m server.render.mesh_levels_pool

# /data: the volume (token, TLS, assets, traces; also $HOME, for Mesa's shader cache). /turn-secret: the TURN
# secret's own volume, shared with the turn service and holding nothing else. compose.yaml runs the container
# with a read-only root file system and a tmpfs at /tmp.
RUN groupadd --system --gid 10001 vvcast \
 && useradd --system --uid 10001 --gid vvcast --home-dir /data --shell /usr/sbin/nologin vvcast \
 && mkdir -p /data/assets /data/traces /data/tls /turn-secret \
 && chown -R vvcast:vvcast /data /turn-secret && chmod 0700 /turn-secret
VOLUME /data /turn-secret
WORKDIR /data
USER vvcast

# Configuration: every `vvcast serve` option is also an environment variable VVCAST_<OPTION> (docs/server.md);
# these are the image's defaults. TLS and the token are set up by the entrypoint (docs/docker.md).
ENV VVCAST_HOST=0.0.0.0 VVCAST_PORT=8443 VVCAST_TLS=auto
EXPOSE 8443
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python3", "/usr/local/lib/vvcast-healthcheck.py"]
ENTRYPOINT ["/usr/bin/tini", "--", "/usr/local/bin/vvcast-entrypoint"]
CMD []
