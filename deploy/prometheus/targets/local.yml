# File-discovered d3flow servers (add one entry per `d3flow serve --metrics-port`).
- targets: ["127.0.0.1:9464"]
  labels: {component: evaluation-service}
