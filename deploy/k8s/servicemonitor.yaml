# Prometheus Operator: scrape /metrics of every d3flow-eval pod every 15 s.
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: d3flow-eval
  labels: {app.kubernetes.io/name: d3flow-eval, release: prometheus}
spec:
  selector:
    matchLabels: {app.kubernetes.io/name: d3flow-eval}
  endpoints:
    - port: metrics
      path: /metrics
      interval: 15s
