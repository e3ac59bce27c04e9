# Autoscaling on sessions per pod: Prometheus scrapes each render pod's /metrics (vvcast_sessions_open, with
# the metrics token), prometheus-adapter (its Helm chart, with the rule below) serves it as the pods metric
# vvcast_sessions_open, and the HPA keeps the average at a target below capacity, so that a buffer of free slots
# is always there for headsets that arrive before new pods are ready (a pod takes 10-30 s to become ready).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: vvcast-render
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: vvcast-render
  minReplicas: 3
  maxReplicas: 60
  metrics:
    - type: Pods
      pods:
        metric:
          name: vvcast_sessions_open
        target:
          type: AverageValue
          averageValue: 1500m  # CPU pods hold 2: scale out at 75 % (the GPU overlay: 6 of 8)
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - {type: Pods, value: 4, periodSeconds: 30}
        - {type: Percent, value: 50, periodSeconds: 30}
      selectPolicy: Max
    scaleDown:
      # removing a pod moves its sessions (drain, about a second of video lost each): slowly, one at a time
      stabilizationWindowSeconds: 600
      policies:
        - {type: Pods, value: 1, periodSeconds: 120}
---
# prometheus-adapter's rule for the metric above (pass this file's `config.yaml` to the adapter, e.g. the Helm
# chart's rules.custom).
apiVersion: v1
kind: ConfigMap
metadata:
  name: vvcast-prometheus-adapter-rules
data:
  config.yaml: |
    rules:
      - seriesQuery: 'vvcast_sessions_open{namespace!="",pod!=""}'
        resources:
          overrides:
            namespace: {resource: namespace}
            pod: {resource: pod}
        name:
          as: vvcast_sessions_open
        metricsQuery: 'max(<<.Series>>{<<.LabelMatchers>>}) by (<<.GroupBy>>)'
  scrape-job.yaml: |
    # Prometheus scrape job for the render pods (kubernetes_sd, the metrics token as a bearer token)
    - job_name: vvcast-render
      kubernetes_sd_configs:
        - role: pod
          namespaces: {names: [vvcast]}
      relabel_configs:
        - source_labels: [__meta_kubernetes_pod_label_app_kubernetes_io_name]
          regex: vvcast-render
          action: keep
        - source_labels: [__meta_kubernetes_namespace]
          target_label: namespace
        - source_labels: [__meta_kubernetes_pod_name]
          target_label: pod
      authorization:
        credentials_file: /etc/prometheus/secrets/vvcast-secrets/metrics-token
