# The front door: HAProxy (docker/haproxy/Dockerfile's image) with haproxy.cfg from the ConfigMap.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vvcast-front
  labels:
    app.kubernetes.io/name: vvcast-front
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: vvcast-front
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vvcast-front
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
      containers:
        - name: haproxy
          image: vvcast-haproxy:local
          imagePullPolicy: IfNotPresent
          args: ["-W", "-db", "-f", "/etc/haproxy/k8s/haproxy.cfg"]
          env:
            - name: VVCAST_NODE_CAPACITY  # = the render pods' VVCAST_MAX_SESSIONS (the overlays set both)
              value: "2"
            - name: VVCAST_RENDER_SERVICE
              value: vvcast-render.vvcast.svc.cluster.local
          ports:
            - {name: http, containerPort: 8080}
            - {name: stats, containerPort: 8404}
          readinessProbe:
            httpGet: {path: /lb-healthz, port: http}
            periodSeconds: 2
          livenessProbe:
            httpGet: {path: /lb-healthz, port: http}
            periodSeconds: 10
          lifecycle:
            preStop:  # soft stop: stop accepting, let open sessions run until the grace period ends
              exec:
                command: ["/bin/sh", "-c", "kill -USR1 1; sleep 25"]
          resources:
            requests: {cpu: 250m, memory: 128Mi}
            limits: {memory: 512Mi}
          volumeMounts:
            - {name: config, mountPath: /etc/haproxy/k8s}
      volumes:
        - name: config
          configMap:
            name: vvcast-front
---
apiVersion: v1
kind: Service
metadata:
  name: vvcast-front
spec:
  type: LoadBalancer  # the one address headsets use; terminate TLS on the cloud load balancer (WebXR needs https)
  selector:
    app.kubernetes.io/name: vvcast-front
  ports:
    - {name: http, port: 80, targetPort: http}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: vvcast-front
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: vvcast-front
