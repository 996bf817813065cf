# promtool test rules deploy/prometheus/alerts_test.yml (tests/server/check_deploy.sh): the memory-growth alert
# fires on a leak and stays quiet on a warm-up step; the restart alert fires on a crash loop.
rule_files:
  - alerts.yml
evaluation_interval: 1m
tests:
  # Leaking: RSS 200 MiB growing by 1 MiB a minute -> after 6 h: 560 MiB (> 1.5 x 200 MiB and > +256 MiB).
  - interval: 1m
    input_series:
      - series: 'process_resident_memory_bytes{job="d3flow-eval", instance="a:9464"}'
        values: '209715200+1048576x420'
    alert_rule_test:
      - eval_time: 1h
        alertname: D3flowMemoryGrowth
        exp_alerts: []
      - eval_time: 7h
        alertname: D3flowMemoryGrowth
        exp_alerts:
          - exp_labels: {severity: warning, job: d3flow-eval, instance: "a:9464"}
            exp_annotations:
              summary: "Resident memory of a:9464 (d3flow-eval) keeps growing: 620MiB"
  # Warm-up: 100 MiB, then one step to 180 MiB, flat: above 1.5 x but only +80 MiB -> no alert.
  - interval: 1m
    input_series:
      - series: 'process_resident_memory_bytes{job="d3flow-eval", instance="b:9464"}'
        values: '104857600x10 188743680x400'
    alert_rule_test:
      - eval_time: 5h
        alertname: D3flowMemoryGrowth
        exp_alerts: []
  # Crash loop: a new start time every 15 minutes.
  - interval: 15m
    input_series:
      - series: 'process_start_time_seconds{job="d3flow-eval", instance="c:9464"}'
        values: '1000 1900 2800 3700 4600'
    alert_rule_test:
      - eval_time: 1h
        alertname: D3flowRestarting
        exp_alerts:
          - exp_labels: {severity: warning, job: d3flow-eval, instance: "c:9464"}
            exp_annotations:
              summary: "c:9464 restarted more than twice in an hour (crash loop or OOM kills?)"
