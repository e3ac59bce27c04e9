# The render nodes. One pod = one `vvcast serve` with VVCAST_MAX_SESSIONS sessions (the overlays set it and the
# front door's matching maxconn). Readiness is capacity: /readyz answers 503 when the pod is full or draining,
# so Kubernetes (and the front door, which checks the same URL) send it no new session.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vvcast-render
  labels:
    app.kubernetes.io/name: vvcast-render
spec:
  replicas: 3  # the HPA (autoscaling.yaml) owns this once applied
  selector:
    matchLabels:
      app.kubernetes.io/name: vvcast-render
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1        # a new pod first, then one old pod drains: capacity never drops by more than one pod
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vvcast-render
    spec:
      # the drain (VVCAST_DRAIN_S) plus closing: the pod's sessions move to other pods before it is killed
      terminationGracePeriodSeconds: 45
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: vvcast
          image: vvcast:local  # push docker/Dockerfile's image to your registry: kustomize edit set image
          imagePullPolicy: IfNotPresent
          ports:
            - name: http
              containerPort: 8080
          env:
            - name: VVCAST_HOST
              value: 0.0.0.0
            - name: VVCAST_PORT
              value: "8080"
            - name: VVCAST_TLS
              value: "off"  # TLS ends at the front door's load balancer
            - name: VVCAST_MAX_SESSIONS
              value: "2"
            - name: VVCAST_DRAIN_S
              value: "20"
            - name: VVCAST_TOKEN
              valueFrom:
                secretKeyRef: {name: vvcast-secrets, key: token}
            - name: VVCAST_METRICS_TOKEN
              valueFrom:
                secretKeyRef: {name: vvcast-secrets, key: metrics-token}
            # media: pods are not reachable from outside, so every client's media goes through the relay
            # (turn.yaml), with time-limited credentials that any pod mints from the shared secret
            - name: VVCAST_TURN_URLS
              value: turn:turn.example.org:3478?transport=udp,turn:turn.example.org:3478?transport=tcp
            - name: VVCAST_TURN_SECRET
              valueFrom:
                secretKeyRef: {name: vvcast-secrets, key: turn-secret}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 2
            timeoutSeconds: 1
            failureThreshold: 1
            successThreshold: 1
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 2
            failureThreshold: 60  # asset load and renderer check: 2-20 s on a busy CPU node
          lifecycle:
            preStop:
              # start the drain at once (tini, PID 1, passes SIGTERM to the server: no new sessions, every
              # client told to move with close 1012) and hold the hook while the sessions move; the server
              # exits when they have gone or VVCAST_DRAIN_S has passed
              exec:
                command: ["/bin/sh", "-c", "kill -TERM 1; sleep 40"]
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          emptyDir: {}
---
# Headless: the front door finds every render pod through DNS (server-template), ready or not, and checks each
# pod's /readyz itself (twice a second), so a full pod keeps its sessions and gets no new ones.
apiVersion: v1
kind: Service
metadata:
  name: vvcast-render
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: vvcast-render
  ports:
    - {name: http, port: 8080, targetPort: http}
---
# Voluntary disruptions (node drains, upgrades) take one render pod at a time: its sessions move as it drains.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: vvcast-render
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: vvcast-render
