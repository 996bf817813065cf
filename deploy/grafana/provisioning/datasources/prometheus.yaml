# Grafana datasource provisioning: the Prometheus that scrapes d3flow (uid referenced by the dashboards).
apiVersion: 1
datasources:
  - name: Prometheus
    uid: d3flow-prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
