#!/usr/bin/env bash
# Slurm: several nodes, one torchrun agent per node (srun), torchrun's c10d rendezvous on the first node.
#   sbatch --nodes 2 deploy/slurm/train.sbatch
# Preemption: Slurm sends SIGTERM (--signal) before the kill; d3flow checkpoints on SIGTERM and --requeue
# restarts the job, which resumes with --resume auto.
#SBATCH --job-name=d3flow-train
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=32
#SBATCH --time=72:00:00
#SBATCH --signal=TERM@120
#SBATCH --requeue
#SBATCH --output=logs/%x-%j.out
set -euo pipefail
D3FLOW=${D3FLOW:-d3flow}
OUT=${OUT:-runs/d3flow_full}
GPUS_PER_NODE=${SLURM_GPUS_PER_NODE:-4}
HEAD=$(scontrol show hostnames "${SLURM_JOB_NODELIST}" | head -n1)
PORT=${MASTER_PORT:-29500}

srun --kill-on-bad-exit=1 torchrun --no-python \
  --nnodes "${SLURM_NNODES}" --nproc-per-node "${GPUS_PER_NODE}" \
  --rdzv-backend c10d --rdzv-endpoint "${HEAD}:${PORT}" --rdzv-id "${SLURM_JOB_ID}" --max-restarts 3 \
  "${D3FLOW}" train --shard data/tartanair.h5 --shard data/pointodyssey.h5 --output "${OUT}" --resume auto \
  --steps 300000 --lr 2.5e-4 --crop 512x384 --checkpoint-every 1000 --metrics-port 9400
