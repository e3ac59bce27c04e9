# NVIDIA GPU render nodes: NVIDIA EGL and NVENC (docs/docker.md), one GPU per pod, 8 sessions per pod (planned:
# bounded by the encoder, see docs/scale-out.md; measure with benchmarks/gpu_check.py and set it here). Needs
# the NVIDIA device plugin (resource nvidia.com/gpu) and the NVIDIA container runtime on the GPU nodes.
#   kubectl apply -k docker/k8s/overlays/nvidia-gpu
bases:
  - ../../base
patchesStrategicMerge:
  - render.yaml
  - front.yaml
  - autoscaling.yaml
