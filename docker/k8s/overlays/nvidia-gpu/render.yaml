apiVersion: apps/v1
kind: Deployment
metadata:
  name: vvcast-render
spec:
  template:
    spec:
      nodeSelector:
        nvidia.com/gpu.present: "true"
      tolerations:
        - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
      containers:
        - name: vvcast
          env:
            - name: VVCAST_MAX_SESSIONS
              value: "8"
            - name: VVCAST_CODEC
              value: h264  # NVENC
            - name: NVIDIA_DRIVER_CAPABILITIES
              value: all  # graphics (EGL), video (NVENC), compute, utility
          resources:
            requests: {cpu: "4", memory: 8Gi}
            limits: {memory: 12Gi, nvidia.com/gpu: 1}
