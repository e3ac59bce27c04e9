# coturn (docker/turn/'s image) on the host network of the nodes labelled vvcast.io/turn=true, one per node:
# one static public address per relay (turn.example.org in render.yaml), relay ports 49160-49200/udp open in
# the firewall. Time-limited credentials (TURN REST, use-auth-secret) from the same shared secret the render
# pods mint them with, so any pod's session can use any relay.
apiVersion: apps/v1
kind: DaemonSet
metadata:
  name: vvcast-turn
  labels:
    app.kubernetes.io/name: vvcast-turn
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: vvcast-turn
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vvcast-turn
    spec:
      hostNetwork: true
      dnsPolicy: ClusterFirstWithHostNet
      nodeSelector:
        vvcast.io/turn: "true"
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: coturn
          image: vvcast-turn:local
          imagePullPolicy: IfNotPresent
          env:
            - name: VVCAST_TURN_PORT
              value: "3478"
            - name: VVCAST_TURN_MIN_PORT
              value: "49160"
            - name: VVCAST_TURN_MAX_PORT
              value: "49200"
            - name: VVCAST_TURN_SECRET
              valueFrom:
                secretKeyRef: {name: vvcast-secrets, key: turn-secret}
          resources:
            requests: {cpu: 500m, memory: 128Mi}
            limits: {memory: 512Mi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          emptyDir: {}
