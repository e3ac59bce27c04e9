# NVIDIA GPU variant, on top of compose.yaml:
#   docker compose -f compose.yaml -f compose.gpu.yaml up
# Needs the NVIDIA driver and the NVIDIA Container Toolkit on the host. The server then renders with NVIDIA's
# EGL (libglvnd, vendor file 10_nvidia.json in the image) and encodes H.264 with NVENC, and says so at start-up
# and in /metrics (vvcast_hardware_info); without a usable GPU it falls back to Mesa and libx264 by itself.
# The hardening of compose.yaml (no capabilities, no-new-privileges, read-only root, limits) stays: the NVIDIA
# runtime mounts the driver's libraries and device nodes itself and needs no capability in the container.
services:
  vvcast:
    environment:
      NVIDIA_VISIBLE_DEVICES: ${NVIDIA_VISIBLE_DEVICES:-all}
      # Only the driver parts that rendering and encoding use (not `all`: no display, ngx or 32-bit libraries):
      #   graphics  libEGL_nvidia and the GL core: rendering on the GPU
      #   video     libnvidia-encode: NVENC
      #   compute   libcuda: FFmpeg's h264_nvenc loads it first and encodes in a CUDA context (without it NVENC
      #             fails with "Cannot load libcuda.so.1" and the server falls back to libx264)
      #   utility   nvidia-smi and NVML: the GPU's name in the start-up log and /healthz, diagnosis
      NVIDIA_DRIVER_CAPABILITIES: graphics,video,compute,utility
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu, graphics, video, compute, utility]
