# Prometheus Operator: scrape /metrics of every d3flow-eval pod (CPU and GPU StatefulSets) every 15 s.
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: d3flow-eval
  labels: {app.kubernetes.io/name: d3flow-eval, release: prometheus}
spec:
  selector:
    matchExpressions:
      - {key: app.kubernetes.io/name, operator: In, values: [d3flow-eval, d3flow-eval-gpu]}
  endpoints:
    - port: metrics
      path: /metrics
      interval: 15s
