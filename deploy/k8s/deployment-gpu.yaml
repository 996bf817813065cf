# d3flow evaluation service on GPUs: the CUDA image (deploy/container/Dockerfile.cuda), one GPU per pod
# (nvidia.com/gpu from the NVIDIA device plugin), `d3flow serve --device=cuda`; gRPC on 50051, /metrics on 9464.
# Same StatefulSet design as deployment.yaml (one PersistentVolumeClaim per replica for --state-dir; two replicas
# never share a store). Probes: Kubernetes' native gRPC probe (>= 1.24) on grpc.health.v1.Health -- startup and
# liveness ask the server (""), SERVING while the process is healthy; readiness asks d3flow.v1.EvaluationService,
# NOT_SERVING while the runner has no model / no GPU or the server drains (SIGTERM), so the Service stops routing
# to it. The startup probe allows CUDA initialisation and the model load before liveness starts counting.
# Jobs on one GPU: --workers sets how many run at once (each holds its own activations; measure the GPU memory per
# job with d3flow_gpu_memory_allocated_bytes before raising it); --queue bounds the waiting ones (RESOURCE_EXHAUSTED
# beyond, so clients back off).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: d3flow-eval-gpu
  labels: {app.kubernetes.io/name: d3flow-eval-gpu, app.kubernetes.io/component: evaluation-service}
spec:
  replicas: 1
  serviceName: d3flow-eval-gpu
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: d3flow-eval-gpu}
  updateStrategy:
    type: RollingUpdate
  template:
    metadata:
      labels: {app.kubernetes.io/name: d3flow-eval-gpu, app.kubernetes.io/component: evaluation-service}
    spec:
      # SIGTERM -> drain: running jobs get --drain-grace (600 s) to finish; keep the pod that long plus slack.
      terminationGracePeriodSeconds: 660
      securityContext: {runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001}
      # GPU nodes are usually tainted; the device plugin advertises nvidia.com/gpu on them.
      tolerations:
        - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
      containers:
        - name: d3flow
          image: registry.example.com/d3flow/d3flow:0.1.0-cuda
          args:
            - serve
            - --address=0.0.0.0:50051
            - --metrics-host=0.0.0.0
            - --metrics-port=9464
            - --device=cuda
            - --workers=1
            - --queue=8
            - --drain-grace=600
            - --token-file=/etc/d3flow/token/token
            - --tls-cert=/etc/d3flow/tls/tls.crt
            - --tls-key=/etc/d3flow/tls/tls.key
            - --weights=/opt/d3flow/models/d3flow_h200_run16a.pt
            - --state-dir=/var/lib/d3flow/state
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
            - {name: metrics, containerPort: 9464, protocol: TCP}
          startupProbe:
            grpc: {port: 50051}
            periodSeconds: 5
            failureThreshold: 36
          livenessProbe:
            grpc: {port: 50051}
            periodSeconds: 10
            failureThreshold: 3
          readinessProbe:
            grpc: {port: 50051, service: d3flow.v1.EvaluationService}
            periodSeconds: 5
            failureThreshold: 1
          resources:
            requests: {cpu: "4", memory: 16Gi, nvidia.com/gpu: 1}
            limits: {memory: 32Gi, nvidia.com/gpu: 1}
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
---
apiVersion: v1
kind: Service
metadata:
  name: d3flow-eval-gpu
  labels: {app.kubernetes.io/name: d3flow-eval-gpu}
spec:
  selector: {app.kubernetes.io/name: d3flow-eval-gpu}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, protocol: TCP, appProtocol: grpc}
    - {name: metrics, port: 9464, targetPort: metrics, protocol: TCP}
