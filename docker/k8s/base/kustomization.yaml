# vvcast on Kubernetes (docs/scale-out.md): render nodes behind an HAProxy front door, coturn on the host
# network, sessions-per-pod autoscaling. Not applied as is: use an overlay (overlays/cpu, overlays/nvidia-gpu).
# Written for kustomize v2.0 (Debian's kubectl 1.20) to v5: `bases` and `patchesStrategicMerge` in the overlays.
# Before applying, create the secret (never in git):
#   kubectl -n vvcast create secret generic vvcast-secrets --from-literal=token=$(openssl rand -hex 24) \
#     --from-literal=metrics-token=$(openssl rand -hex 24) --from-literal=turn-secret=$(openssl rand -hex 32)
namespace: vvcast
commonLabels:
  app.kubernetes.io/part-of: vvcast
resources:
  - namespace.yaml
  - render.yaml
  - front.yaml
  - turn.yaml
  - autoscaling.yaml
configMapGenerator:
  - name: vvcast-front
    files:
      - haproxy.cfg
      - fleet-full.http  # a copy of docker/haproxy/errors/fleet-full.http (kustomize reads only files below it)
