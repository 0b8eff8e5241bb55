# The master: one replica (it holds the job database), its data on a persistent volume.
# The token comes from a Secret you create first:
#   kubectl create secret generic reyes-token --from-literal=token=$(openssl rand -hex 16)
# Port 50051 is gRPC (workers and clients); 9090 is HTTP: /metrics for Prometheus and the web
# page (jobs, workers, a live mosaic of the running frame).
apiVersion: v1
kind: Service
metadata:
  name: reyes-master
  labels:
    app.kubernetes.io/name: reyes
    app.kubernetes.io/component: master
spec:
  selector:
    app.kubernetes.io/name: reyes
    app.kubernetes.io/component: master
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: http
      port: 9090
      targetPort: http
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: reyes-master
  labels:
    app.kubernetes.io/name: reyes
    app.kubernetes.io/component: master
spec:
  serviceName: reyes-master
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: reyes
      app.kubernetes.io/component: master
  template:
    metadata:
      labels:
        app.kubernetes.io/name: reyes
        app.kubernetes.io/component: master
      annotations:
        # For a Prometheus that discovers pods by annotation.
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      # A master stopping gracefully closes worker streams first; its frames resume on restart.
      terminationGracePeriodSeconds: 30
      containers:
        - name: master
          image: reyes-farm:latest
          args: ["--log-format", "json", "master", "--listen", "0.0.0.0:50051", "--http-listen", "0.0.0.0:9090", "--data-dir", "/data", "--lease-timeout", "10"]
          env:
            - name: REYES_TOKEN
              valueFrom:
                secretKeyRef:
                  name: reyes-token
                  key: token
          ports:
            - name: grpc
              containerPort: 50051
            - name: http
              containerPort: 9090
          readinessProbe:
            # grpc.health.v1 is served without a token.
            grpc:
              port: 50051
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /metrics
              port: http
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: data
              mountPath: /data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
