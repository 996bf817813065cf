# d3flow evaluation service, CPU image (deploy/container/Dockerfile); gRPC on 50051, Prometheus /metrics on 9464.
# The GPU variant (CUDA image, nvidia.com/gpu, --device=cuda) is deployment-gpu.yaml.
# A StatefulSet: each replica owns its durable job store (--state-dir on its own PersistentVolumeClaim), so a pod
# that is killed or rescheduled comes back with its queued, running and finished jobs (docs/service.md); two
# replicas must never share one state dir (the second would refuse to start on the store's lock).
# Probes use Kubernetes' native gRPC probe (>= 1.24) against grpc.health.v1.Health: liveness asks the server ("")
# which stays SERVING while the process is healthy; readiness asks d3flow.v1.EvaluationService, which goes
# NOT_SERVING when the runner has no model or the server drains (SIGTERM), so the Service stops routing to it.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: d3flow-eval
  labels: {app.kubernetes.io/name: d3flow-eval, app.kubernetes.io/component: evaluation-service}
spec:
  replicas: 2
  serviceName: d3flow-eval
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: d3flow-eval}
  updateStrategy:
    type: RollingUpdate
  template:
    metadata:
      labels: {app.kubernetes.io/name: d3flow-eval, app.kubernetes.io/component: evaluation-service}
    spec:
      # SIGTERM -> drain: running jobs get --drain-grace (600 s) to finish; keep the pod that long plus slack.
      terminationGracePeriodSeconds: 660
      securityContext: {runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: d3flow
          image: registry.example.com/d3flow/d3flow:0.1.0
          args:
            - serve
            - --address=0.0.0.0:50051
            - --metrics-host=0.0.0.0
            - --metrics-port=9464
            - --workers=1
            - --queue=8
            - --drain-grace=600
            - --token-file=/etc/d3flow/token/token
            - --tls-cert=/etc/d3flow/tls/tls.crt
            - --tls-key=/etc/d3flow/tls/tls.key
            - --weights=/opt/d3flow/models/d3flow.pt
            - --state-dir=/var/lib/d3flow/state
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
            - {name: metrics, containerPort: 9464, protocol: TCP}
          livenessProbe:
            grpc: {port: 50051}
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 3
          readinessProbe:
            grpc: {port: 50051, service: d3flow.v1.EvaluationService}
            periodSeconds: 5
            failureThreshold: 1
          resources:
            requests: {cpu: "4", memory: 8Gi}
            limits: {memory: 16Gi}
          volumeMounts:
            - {name: token, mountPath: /etc/d3flow/token, readOnly: true}
            - {name: tls, mountPath: /etc/d3flow/tls, readOnly: true}
            - {name: state, mountPath: /var/lib/d3flow/state}
      volumes:
        - name: token
          secret: {secretName: d3flow-eval-token}
        - name: tls
          secret: {secretName: d3flow-eval-tls}
  volumeClaimTemplates:
    - metadata:
        name: state
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 20Gi}
