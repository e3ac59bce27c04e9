apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: vvcast-render
spec:
  minReplicas: 2
  maxReplicas: 16
  metrics:
    - type: Pods
      pods:
        metric:
          name: vvcast_sessions_open
        target:
          type: AverageValue
          averageValue: "6"  # of 8: scale out at 75 %
