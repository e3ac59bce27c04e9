apiVersion: apps/v1
kind: Deployment
metadata:
  name: vvcast-front
spec:
  template:
    spec:
      containers:
        - name: haproxy
          env:
            - name: VVCAST_NODE_CAPACITY  # = VVCAST_MAX_SESSIONS in render.yaml
              value: "2"
