# Prometheus scrape config for d3flow: the evaluation service (d3flow serve) and training jobs (d3flow train
# exposes the same /metrics exposer). Kubernetes pods are discovered by label; static targets for a local run.
global:
  scrape_interval: 15s
  evaluation_interval: 15s

rule_files:
  - alerts.yml

scrape_configs:
  - job_name: d3flow-eval
    metrics_path: /metrics
    static_configs:
      - targets: ["127.0.0.1:9464"]
        labels: {component: evaluation-service}

  - job_name: d3flow-train
    metrics_path: /metrics
    static_configs:
      - targets: ["127.0.0.1:9465"]
        labels: {component: trainer}

  # More servers without a code change: drop JSON/YAML target lists into targets/ (file-based discovery).
  # In Kubernetes the Prometheus Operator scrapes through deploy/k8s/servicemonitor.yaml instead (Debian's
  # Prometheus build has no kubernetes_sd_configs).
  - job_name: d3flow-eval-files
    metrics_path: /metrics
    file_sd_configs:
      - files: ["targets/*.yml"]
        refresh_interval: 1m
