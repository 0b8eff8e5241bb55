# KEDA scales the workers on the master's queue depth: buckets of the active frame that are
# ready or waiting for their neighbours (`reyes_buckets{state=~"ready|waiting"}`), one worker
# per `threshold` of them, down to zero when none are left. Needs KEDA 2.x and a Prometheus
# that scrapes the master (base/master.yaml's pod annotations). Apply base/ first.
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: reyes-worker
  labels:
    app.kubernetes.io/name: reyes
    app.kubernetes.io/component: worker
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: reyes-worker
  minReplicaCount: 0
  maxReplicaCount: 32
  pollingInterval: 15
  # Between two frames of a job the queue is briefly empty while the next frame is cut: wait
  # this long at zero demand before removing the last worker.
  cooldownPeriod: 300
  advanced:
    horizontalPodAutoscalerConfig:
      behavior:
        scaleDown:
          stabilizationWindowSeconds: 120
          policies:
            - type: Percent
              value: 50
              periodSeconds: 60
  triggers:
    - type: prometheus
      metadata:
        serverAddress: http://prometheus-server.monitoring.svc:80
        query: sum(reyes_buckets{state=~"ready|waiting"}) or vector(0)
        # Buckets per worker: a worker of two threads keeps two, and eight queued keeps a
        # newcomer worthwhile at 256x256 buckets.
        threshold: "8"
        # Any queued bucket wakes the first worker.
        activationThreshold: "0"
