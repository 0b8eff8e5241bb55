# Workers: stateless; the replica count is left to an autoscaler (keda/ or hpa/), which
# starts at zero. On scale-down Kubernetes sends SIGTERM and runs preStop: a worker drains
# (takes no new buckets, finishes or hands back the ones it holds, then leaves), so no
# rendered work is thrown away. terminationGracePeriodSeconds bounds a bucket's render time;
# a worker still rendering when it ends is killed and the master re-issues its buckets.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: reyes-worker
  labels:
    app.kubernetes.io/name: reyes
    app.kubernetes.io/component: worker
spec:
  replicas: 0
  selector:
    matchLabels:
      app.kubernetes.io/name: reyes
      app.kubernetes.io/component: worker
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 25%
  template:
    metadata:
      labels:
        app.kubernetes.io/name: reyes
        app.kubernetes.io/component: worker
    spec:
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
      terminationGracePeriodSeconds: 900
      containers:
        - name: worker
          image: reyes-farm:latest
          # One thread per requested core: the master gives each thread slot a bucket.
          args: ["--log-format", "json", "worker", "--master", "http://reyes-master:50051", "--threads", "2"]
          env:
            - name: REYES_TOKEN
              valueFrom:
                secretKeyRef:
                  name: reyes-token
                  key: token
          lifecycle:
            preStop:
              exec:
                # tini (PID 1) forwards SIGTERM to `reyes worker`, which drains; wait here until
                # it has left, so the pod is not torn down mid-bucket.
                command: ["/bin/sh", "-c", "kill -TERM 1; while kill -0 1 2>/dev/null; do sleep 1; done"]
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 4Gi
