# Kubeflow training-operator PyTorchJob: 1 master + N workers, each pod runs torchrun --no-python d3flow train.
# The operator sets MASTER_ADDR/MASTER_PORT/RANK(node)/WORLD_SIZE(nodes) per pod (elasticPolicy off), PET_* for
# torchrun; torchrun derives the per-process RANK/WORLD_SIZE/LOCAL_RANK that d3flow reads.
# Checkpoints go to a shared ReadWriteMany volume so a restarted job resumes (--resume auto).
apiVersion: kubeflow.org/v1
kind: PyTorchJob
metadata:
  name: d3flow-train
spec:
  runPolicy:
    backoffLimit: 3
    cleanPodPolicy: None
  pytorchReplicaSpecs:
    Master:
      replicas: 1
      restartPolicy: OnFailure
      template: &pod
        metadata:
          annotations:
            prometheus.io/scrape: "true"
            prometheus.io/port: "9400"
        spec:
          containers:
            - name: pytorch
              image: ghcr.io/d3flow/d3flow:latest
              command: ["/bin/sh", "-c"]
              args:
                - >-
                  torchrun --no-python --nnodes "${PET_NNODES}" --nproc-per-node 4
                  --node-rank "${RANK}" --master-addr "${MASTER_ADDR}" --master-port "${MASTER_PORT}"
                  d3flow train --shard /data/tartanair.h5 --shard /data/pointodyssey.h5
                  --output /ckpt/d3flow_full --resume auto --steps 300000 --lr 2.5e-4 --crop 512x384
                  --checkpoint-every 1000 --metrics-port 9400
              ports:
                - {name: metrics, containerPort: 9400}
              resources:
                limits: {nvidia.com/gpu: 4}
              volumeMounts:
                - {name: data, mountPath: /data, readOnly: true}
                - {name: ckpt, mountPath: /ckpt}
                - {name: dshm, mountPath: /dev/shm}
          terminationGracePeriodSeconds: 180  # SIGTERM -> checkpoint -> exit
          volumes:
            - name: data
              persistentVolumeClaim: {claimName: d3flow-shards}
            - name: ckpt
              persistentVolumeClaim: {claimName: d3flow-checkpoints}
            - name: dshm
              emptyDir: {medium: Memory}
    Worker:
      replicas: 1
      restartPolicy: OnFailure
      template: *pod
