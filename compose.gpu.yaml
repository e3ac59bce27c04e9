# NVIDIA GPU variant, on top of compose.yaml:
#   docker compose -f compose.yaml -f compose.gpu.yaml up
# Needs the NVIDIA driver and the NVIDIA Container Toolkit on the host. The server then renders with NVIDIA's
# EGL (libglvnd, vendor file 10_nvidia.json in the image) and encodes H.264 with NVENC, and says so at start-up
# and in /metrics (vvcast_hardware_info); without a usable GPU it falls back to Mesa and libx264 by itself.
services:
  vvcast:
    environment:
      NVIDIA_VISIBLE_DEVICES: ${NVIDIA_VISIBLE_DEVICES:-all}
      # graphics: libEGL_nvidia; video: libnvidia-encode (NVENC); compute: libcuda; utility: nvidia-smi
      NVIDIA_DRIVER_CAPABILITIES: all
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu, graphics, video, compute, utility]
