apiVersion: apps/v1
kind: Deployment
metadata:
  name: vvcast-render
spec:
  template:
    spec:
      containers:
        - name: vvcast
          env:
            - name: VVCAST_MAX_SESSIONS
              value: "2"
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 4Gi}
