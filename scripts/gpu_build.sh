#!/usr/bin/env bash
# Configure and build on the GPU machine (PyTorch's LibTorch + CUDA; no OpenCV, no gRPC, no Debian gtest).
# googletest and CLI11 sources travel in .deps/ (copied from this machine's Debian packages:
#   mkdir -p .deps/cli11/include && cp -r /usr/src/googletest .deps/ && cp -r /usr/include/CLI .deps/cli11/include/
#   && cp -r /usr/include/stb .deps/stb   -- stb_image(_write).h from libstb-dev: the PNG/JPEG codec without OpenCV).
# The server (d3flow serve / submit) is built when the gRPC pack is there: .deps/grpc/ or .deps/grpc.tar.xz, made on
# a Debian 12 machine by scripts/pack_grpc_deps.sh (gRPC 1.51, protobuf 3.21.12 with its protoc, SQLite, abseil,
# re2, c-ares, OpenSSL); the archive is unpacked into .deps/grpc here. Without it: the earlier build (no server).
# Usage: scripts/gpu_build.sh [build-dir]      then: cd build-gpu && ctest -L cuda
# Env: D3FLOW_GRPC_PACK (default .deps/grpc), D3FLOW_CMAKE_ARGS, D3FLOW_BUILD_ARGS (e.g. "--target d3flow").
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${1:-build-gpu}"
PACK="${D3FLOW_GRPC_PACK:-.deps/grpc}"
TORCH_PREFIX=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
if [ ! -d "$PACK" ] && [ -f "$PACK.tar.xz" ]; then
  echo "gpu_build: unpacking $PACK.tar.xz"
  mkdir -p "$(dirname "$PACK")" && tar -C "$(dirname "$PACK")" -xJf "$PACK.tar.xz"
fi
grpc_args=(-DD3FLOW_WITH_GRPC=OFF)
if [ -d "$PACK" ]; then
  grpc_args=(-DD3FLOW_WITH_GRPC=ON -DD3FLOW_GRPC_PACK="$PWD/$PACK")
  echo "gpu_build: gRPC from $PACK ($(grep -m1 'protoc:' "$PACK/MANIFEST.txt" 2>/dev/null || echo 'no manifest'))"
else
  echo "gpu_build: no $PACK(.tar.xz): building without the server (scripts/pack_grpc_deps.sh makes the pack)"
fi
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$TORCH_PREFIX" \
  -DD3FLOW_WITH_OPENCV=OFF "${grpc_args[@]}" -DCMAKE_CUDA_ARCHITECTURES=90 \
  -DD3FLOW_GTEST_SOURCE="$PWD/.deps/googletest" ${D3FLOW_CMAKE_ARGS:-}
cmake --build "$BUILD_DIR" -j "$(nproc)" ${D3FLOW_BUILD_ARGS:-}
if [ -x "$BUILD_DIR/bin/d3flow" ] && [ -d "$PACK" ]; then
  # The binaries carry the pack's lib/ as DT_RPATH; say so if anything is still unresolved.
  if ldd "$BUILD_DIR/bin/d3flow" | grep -q "not found"; then
    echo "gpu_build: unresolved libraries (run with LD_LIBRARY_PATH=$PWD/$PACK/lib):" >&2
    ldd "$BUILD_DIR/bin/d3flow" | grep "not found" >&2
  fi
fi
