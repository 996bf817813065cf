# Alert rules for the d3flow evaluation service and training (metric names: docs/architecture.md §9, docs/service.md).
groups:
  - name: d3flow-eval
    rules:
      - alert: D3flowEvalDown
        expr: up{job=~"d3flow-eval.*"} == 0
        for: 2m
        labels: {severity: critical}
        annotations:
          summary: "d3flow evaluation service {{ $labels.instance }} is not scrapeable"
      - alert: D3flowEvalQueueFull
        expr: d3flow_eval_queue_depth >= 8
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "Job queue of {{ $labels.instance }} is full (Submit answers RESOURCE_EXHAUSTED)"
      - alert: D3flowEvalErrorRate
        expr: |
          sum by (instance) (rate(d3flow_eval_requests_total{code=~"INTERNAL|UNKNOWN"}[5m]))
            / clamp_min(sum by (instance) (rate(d3flow_eval_requests_total[5m])), 1e-9) > 0.05
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "More than 5% of EvaluationService calls fail with INTERNAL on {{ $labels.instance }}"
      - alert: D3flowEvalJobsFailing
        expr: increase(d3flow_eval_jobs{state="failed"}[30m]) > 3
        labels: {severity: warning}
        annotations:
          summary: "Several evaluation jobs failed in the last 30 minutes on {{ $labels.instance }}"
      - alert: D3flowEvalSlowJobs
        expr: |
          histogram_quantile(0.9, sum by (le) (rate(d3flow_eval_job_seconds_bucket[1h]))) > 1800
        for: 30m
        labels: {severity: info}
        annotations:
          summary: "90th percentile of job run time above 30 minutes"
      - alert: D3flowEvalUnauthenticatedBurst
        expr: sum by (instance) (rate(d3flow_eval_requests_total{code="UNAUTHENTICATED"}[5m])) > 1
        for: 5m
        labels: {severity: info}
        annotations:
          summary: "Many calls with a missing or wrong token on {{ $labels.instance }}"
      - alert: D3flowEvalStoreErrors
        expr: increase(d3flow_eval_store_errors_total[10m]) > 0
        labels: {severity: warning}
        annotations:
          summary: "Job store writes fail on {{ $labels.instance }} (disk full or read-only?): jobs are not durable"
  - name: d3flow-process
    rules:
      # Standard process_* gauges (common/process_metrics.h). Memory growth: RSS up by more than 50 % and more
      # than 256 MiB over its minimum of the last 6 hours, for 30 minutes (a leak, not a warm-up step).
      - alert: D3flowMemoryGrowth
        expr: |
          process_resident_memory_bytes{job=~"d3flow-.*"}
            > 1.5 * min_over_time(process_resident_memory_bytes{job=~"d3flow-.*"}[6h])
          and
          process_resident_memory_bytes{job=~"d3flow-.*"}
            - min_over_time(process_resident_memory_bytes{job=~"d3flow-.*"}[6h]) > 256 * 1024 * 1024
        for: 30m
        labels: {severity: warning}
        annotations:
          summary: "Resident memory of {{ $labels.instance }} ({{ $labels.job }}) keeps growing: {{ $value | humanize1024 }}B"
      - alert: D3flowFileDescriptorsNearLimit
        expr: process_open_fds{job=~"d3flow-.*"} / process_max_fds{job=~"d3flow-.*"} > 0.8
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "{{ $labels.instance }} uses more than 80% of its file descriptor limit"
      - alert: D3flowRestarting
        expr: changes(process_start_time_seconds{job=~"d3flow-.*"}[1h]) > 2
        labels: {severity: warning}
        annotations:
          summary: "{{ $labels.instance }} restarted more than twice in an hour (crash loop or OOM kills?)"
  - name: d3flow-train
    rules:
      - alert: D3flowTrainStalled
        expr: rate(d3flow_train_samples_total[10m]) == 0
        for: 15m
        labels: {severity: warning}
        annotations:
          summary: "Training on {{ $labels.instance }} made no progress for 15 minutes"
      - alert: D3flowTrainLossNaN
        expr: d3flow_train_loss != d3flow_train_loss
        for: 1m
        labels: {severity: critical}
        annotations:
          summary: "A training loss term is NaN on {{ $labels.instance }}"
      - alert: D3flowDataloaderBound
        expr: |
          rate(d3flow_dataloader_wait_seconds_sum[10m]) / clamp_min(rate(d3flow_train_step_seconds_sum[10m]), 1e-9) > 0.3
        for: 20m
        labels: {severity: info}
        annotations:
          summary: "Training waits on the data loader for more than 30% of step time"
