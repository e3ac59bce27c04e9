# CPU render nodes: Mesa (llvmpipe) rendering and libx264/VP8 on the CPU. One pod per 2 cores holds 2 sessions
# at 640x480 @ 30 fps (docs/scale-out.md has the measurements); the front door's maxconn and the HPA's target
# follow from VVCAST_MAX_SESSIONS.
#   kubectl apply -k docker/k8s/overlays/cpu
bases:
  - ../../base
patchesStrategicMerge:
  - render.yaml
  - front.yaml
