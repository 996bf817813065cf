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

# Every dashboard query is valid PromQL: each expr (Grafana's $variables replaced) becomes a recording rule that
# promtool parses.
tmp_rules=$(mktemp --suffix=.yml)
trap 'rm -f "$tmp_rules"' EXIT
python3 - "$tmp_rules" "$root"/deploy/grafana/dashboards/*.json <<'PY'
import json, re, sys
out, files = sys.argv[1], sys.argv[2:]
rules = []
for f in files:
    for p in json.load(open(f))["panels"]:
        for t in p.get("targets", []):
            e = re.sub(r"\$__(rate_)?interval", "5m", t["expr"])
            e = re.sub(r"\$\{?\w+\}?", ".*", e)
            stem = f.rsplit("/", 1)[-1].rsplit(".", 1)[0]
            rules.append((f"dashboard:{stem}:{p['id']}:{t['refId']}", e))
with open(out, "w") as o:
    o.write("groups:\n  - name: dashboard-queries\n    rules:\n")
    for name, e in rules:
        o.write(f"      - record: {json.dumps(name.replace('-', '_').replace('.', '_'))}\n        expr: {json.dumps(e)}\n")
print(f"dashboard queries: {len(rules)} exprs from {len(files)} dashboards")
PY
"$promtool" check rules --lint-fatal "$tmp_rules"

# The GPU deployment (issue 17): the GPU panel shows the series the service exports, the GPU StatefulSet requests
# a GPU and probes gRPC health, the CUDA Dockerfile has its stages, documented ARGs and entry point.
python3 - "$root" <<'PY'
import json, re, sys
root = sys.argv[1]
d = json.load(open(f"{root}/deploy/grafana/dashboards/service.json"))
exprs = " ".join(t["expr"] for p in d["panels"] for t in p.get("targets", []))
for m in ("d3flow_gpu_memory_allocated_bytes", "d3flow_gpu_memory_reserved_bytes", "d3flow_gpu_info"):
    assert m in exprs, f"deploy/grafana/dashboards/service.json: no panel queries {m}"
try:
    import yaml
except ImportError:
    yaml = None
if yaml:
    docs = [x for x in yaml.safe_load_all(open(f"{root}/deploy/k8s/deployment-gpu.yaml")) if x]
    sts = [x for x in docs if x["kind"] == "StatefulSet"]
    assert len(sts) == 1, "deployment-gpu.yaml: expected one StatefulSet"
    c = sts[0]["spec"]["template"]["spec"]["containers"][0]
    where = "deploy/k8s/deployment-gpu.yaml: containers[0]"
    for k in ("requests", "limits"):
        assert str(c["resources"][k].get("nvidia.com/gpu")) == "1", f"{where}.resources.{k}: nvidia.com/gpu must be 1"
    assert "--device=cuda" in c["args"], f"{where}.args: --device=cuda missing"
    grpc_port = next(p["containerPort"] for p in c["ports"] if p["name"] == "grpc")
    for probe in ("livenessProbe", "readinessProbe", "startupProbe"):
        assert c[probe]["grpc"]["port"] == grpc_port, f"{where}.{probe}: must be a gRPC health probe on {grpc_port}"
    assert c["readinessProbe"]["grpc"].get("service") == "d3flow.v1.EvaluationService", \
        f"{where}.readinessProbe.grpc.service must be d3flow.v1.EvaluationService"
    cpu = [x for x in yaml.safe_load_all(open(f"{root}/deploy/k8s/deployment.yaml")) if x][0]
    cc = cpu["spec"]["template"]["spec"]["containers"][0]
    assert "nvidia.com/gpu" not in str(cc["resources"]), "deploy/k8s/deployment.yaml (CPU image) must not request a GPU"
    print("deployment-gpu.yaml ok: nvidia.com/gpu 1, --device=cuda, gRPC startup/liveness/readiness probes")
# Dockerfile.cuda: no packaged Dockerfile linter on Debian 12 (hadolint is not packaged), so a structural check.
df = open(f"{root}/deploy/container/Dockerfile.cuda").read()
where = "deploy/container/Dockerfile.cuda"
froms = re.findall(r"^FROM\s+(\S+)(?:\s+AS\s+(\S+))?", df, re.M)
stages = {name for _, name in froms}
assert {"grpc", "build", "runtime"} <= stages, f"{where}: stages grpc, build, runtime expected, got {sorted(stages)}"
assert froms[-1][0].startswith("nvidia/cuda:") and "runtime" in froms[-1][0], f"{where}: last stage must be a CUDA runtime image"
args = set(re.findall(r"^ARG\s+(\w+)", df, re.M))
for a in ("CUDA_VERSION", "UBUNTU", "TORCH_VERSION", "TORCH_CUDA", "LIBTORCH_URL", "DEBIAN_RELEASE", "CUDA_ARCHS"):
    assert a in args, f"{where}: ARG {a} missing"
    assert re.search(rf"^#\s+{a}\s", df, re.M), f"{where}: ARG {a} is not documented in the header"
for needle in ("pack_grpc_deps.sh", "-DD3FLOW_WITH_OPENCV=OFF", "-DD3FLOW_GRPC_PACK=", 'ENTRYPOINT ["d3flow"]', "--device=cuda"):
    assert needle in df, f"{where}: '{needle}' missing"
for i, line in enumerate(df.splitlines(), 1):
    assert not re.match(r"^(RUN|COPY|ADD|ENV|FROM|CMD|ENTRYPOINT)\s*$", line), f"{where}:{i}: empty instruction"
    assert "apt-get install" not in line or "--no-install-recommends" in line, f"{where}:{i}: apt-get install without --no-install-recommends"
print(f"{where} ok: stages {sorted(stages)}, {len(args)} ARGs documented")
PY
