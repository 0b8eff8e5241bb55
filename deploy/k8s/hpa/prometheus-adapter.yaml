# Rules for prometheus-adapter (its Helm chart reads this ConfigMap as `rules.external`): the
# external metric `reyes_queued_buckets` is the master's ready plus waiting buckets.
apiVersion: v1
kind: ConfigMap
metadata:
  name: reyes-prometheus-adapter-rules
  labels:
    app.kubernetes.io/name: reyes
data:
  config.yaml: |
    externalRules:
      - seriesQuery: 'reyes_buckets{state!=""}'
        resources:
          overrides:
            namespace: {resource: "namespace"}
        name:
          as: reyes_queued_buckets
        metricsQuery: 'sum(reyes_buckets{state=~"ready|waiting"}) or vector(0)'
