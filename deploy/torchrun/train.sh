#!/usr/bin/env bash
# Launch `d3flow train` on one or more nodes with torchrun (no Python in the worker: --no-python).
# Single node, 4 GPUs:     deploy/torchrun/train.sh
# Two nodes (run on each): NNODES=2 NODE_RANK=<0|1> MASTER_ADDR=<node0> deploy/torchrun/train.sh
# torchrun sets RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT (and, with its c10d rendezvous,
# TORCHELASTIC_USE_AGENT_STORE / TORCHELASTIC_RESTART_COUNT) -- d3flow reads exactly those.
set -euo pipefail
D3FLOW=${D3FLOW:-d3flow}
NPROC=${NPROC:-$(nvidia-smi -L 2>/dev/null | wc -l || echo 1)}
NNODES=${NNODES:-1}
NODE_RANK=${NODE_RANK:-0}
MASTER_ADDR=${MASTER_ADDR:-127.0.0.1}
MASTER_PORT=${MASTER_PORT:-29500}
OUT=${OUT:-runs/d3flow_full}
SHARDS=${SHARDS:-"--shard data/tartanair.h5:1 --shard data/pointodyssey.h5:1"}

# --max-restarts: on a failure torchrun restarts all workers; --resume auto picks up the newest checkpoint and the
# sampler position, so a restart with fewer/more nodes continues the same epoch order.
exec torchrun --no-python \
  --nnodes "${NNODES}" --node-rank "${NODE_RANK}" --nproc-per-node "${NPROC}" \
  --master-addr "${MASTER_ADDR}" --master-port "${MASTER_PORT}" --max-restarts 3 \
  "${D3FLOW}" train ${SHARDS} --output "${OUT}" --resume auto \
  --steps 300000 --lr 2.5e-4 --frames 6 --iters 15 --crop 512x384 \
  --checkpoint-every 1000 --metrics-port 9400 "$@"
