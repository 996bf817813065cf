# Grafana dashboard provisioning: loads deploy/grafana/dashboards/*.json (mount that folder at the path below).
apiVersion: 1
providers:
  - name: d3flow
    folder: d3flow
    type: file
    disableDeletion: false
    updateIntervalSeconds: 60
    options:
      path: /var/lib/grafana/dashboards/d3flow
