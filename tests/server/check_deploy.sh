#!/usr/bin/env bash
# Validates deploy/: promtool check config (which also checks the rule files it names) and check rules, Grafana
# dashboards and provisioning parse (JSON / YAML via python3 when available), k8s manifests parse as YAML.
# Usage: check_deploy.sh <repo root> <promtool>
set -euo pipefail
root="$1"; promtool="$2"
"$promtool" check config "$root/deploy/prometheus/prometheus.yml"
"$promtool" check rules "$root/deploy/prometheus/alerts.yml"
# Alert unit tests (memory growth, restarts): the rules fire on the series they are meant for.
"$promtool" test rules "$root/deploy/prometheus/alerts_test.yml"
for f in "$root"/deploy/grafana/dashboards/*.json; do
  python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); assert d["panels"], "no panels"; print(sys.argv[1], "ok:", len(d["panels"]), "panels")' "$f"
done
if python3 -c 'import yaml' 2>/dev/null; then
  for f in "$root"/deploy/k8s/*.yaml "$root"/deploy/grafana/provisioning/*/*.yaml; do
    python3 -c 'import yaml,sys; docs=[d for d in yaml.safe_load_all(open(sys.argv[1])) if d]; assert docs; print(sys.argv[1], "ok:", len(docs), "documents")' "$f"
  done
else
  echo "python3-yaml not installed: YAML syntax of k8s/grafana files not checked"
fi
