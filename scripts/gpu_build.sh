#!/usr/bin/env bash
# Configure and build on the GPU machine (PyTorch's LibTorch + CUDA; no OpenCV, no gRPC, no Debian gtest).
# googletest and CLI11 sources travel in .deps/ (copied from this machine's Debian packages:
#   mkdir -p .deps/cli11/include && cp -r /usr/src/googletest .deps/ && cp -r /usr/include/CLI .deps/cli11/include/
#   && cp -r /usr/include/stb .deps/stb   -- stb_image(_write).h from libstb-dev: the JPEG codec of shard format v2).
# Usage: scripts/gpu_build.sh [build-dir]      then: cd build-gpu && ctest -L cuda
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${1:-build-gpu}"
TORCH_PREFIX=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$TORCH_PREFIX" \
  -DD3FLOW_WITH_OPENCV=OFF -DD3FLOW_WITH_GRPC=OFF -DCMAKE_CUDA_ARCHITECTURES=90 \
  -DD3FLOW_GTEST_SOURCE="$PWD/.deps/googletest" ${D3FLOW_CMAKE_ARGS:-}
cmake --build "$BUILD_DIR" -j "$(nproc)" ${D3FLOW_BUILD_ARGS:-}
