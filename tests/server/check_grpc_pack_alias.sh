#!/usr/bin/env bash
# cmake/D3flowGrpcPack.cmake against the situation of the GPU machine (session 13): protobuf::libprotobuf and
# protobuf::protoc already defined as ALIAS targets of the machine's own protobuf before the pack is read. The pack
# must point the real targets at its own files (set_target_properties on the ALIAS itself is a CMake error), so
# that one protobuf is linked and generated for. A fake pack (empty libraries, a protoc that prints its version)
# and a throw-away CMake project. Also the include order: a target linking a "torch" whose include directory holds
# another google/protobuf/message.h (PyTorch's wheel ships older protobuf headers) must see the pack's first; one
# object file is compiled to show it.
# Usage: check_grpc_pack_alias.sh SOURCE_DIR
set -euo pipefail
SRC=${1:?source dir}
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
P=$T/pack
mkdir -p $P/include/grpcpp $P/include/google/protobuf $P/bin $P/lib
touch $P/include/grpcpp/grpcpp.h $P/include/sqlite3.h
echo '#define D3FLOW_CHECK_PACK_PROTOBUF 1' > $P/include/google/protobuf/message.h
mkdir -p $T/torch/include/google/protobuf
echo '#error torch/include/google/protobuf/message.h was found before the pack' > $T/torch/include/google/protobuf/message.h
for l in libgrpc++.so libgrpc++_reflection.so libgrpc.so libgpr.so libprotobuf.so libsqlite3.so; do touch $P/lib/$l; done
printf '#!/bin/sh\necho "libprotoc 3.21.12"\n' > $P/bin/protoc
printf '#!/bin/sh\nexit 0\n' > $P/bin/grpc_cpp_plugin
chmod +x $P/bin/protoc $P/bin/grpc_cpp_plugin
mkdir -p $T/proj
cat > $T/proj/CMakeLists.txt <<CM
cmake_minimum_required(VERSION 3.18)
project(pack_alias_check C)
find_package(Threads REQUIRED)
add_library(system_libprotobuf SHARED IMPORTED)
set_target_properties(system_libprotobuf PROPERTIES IMPORTED_LOCATION /usr/lib/system/libprotobuf.so)
add_library(protobuf::libprotobuf ALIAS system_libprotobuf)
add_executable(system_protoc IMPORTED)
set_target_properties(system_protoc PROPERTIES IMPORTED_LOCATION /usr/bin/system-protoc)
add_executable(protobuf::protoc ALIAS system_protoc)
set(D3FLOW_GRPC_PACK "$P")
include("$SRC/cmake/D3flowGrpcPack.cmake")
add_library(fake_torch INTERFACE IMPORTED)
set_target_properties(fake_torch PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "$T/torch/include")
add_library(uses_protobuf OBJECT uses_protobuf.c)
target_link_libraries(uses_protobuf PRIVATE fake_torch protobuf::libprotobuf)
get_target_property(_lib system_libprotobuf IMPORTED_LOCATION)
get_target_property(_protoc system_protoc IMPORTED_LOCATION)
get_target_property(_links gRPC::grpc++ INTERFACE_LINK_LIBRARIES)
message(STATUS "CHECK libprotobuf=\${_lib} protoc=\${_protoc} grpc++_links=\${_links}")
CM
cat > $T/proj/uses_protobuf.c <<'C'
#include <google/protobuf/message.h>
#ifndef D3FLOW_CHECK_PACK_PROTOBUF
#error not the pack's message.h
#endif
int d3flow_check_uses_protobuf(void) { return D3FLOW_CHECK_PACK_PROTOBUF; }
C
out=$(cmake -S $T/proj -B $T/build 2>&1) || { echo "$out"; echo "FAIL: configure failed"; exit 1; }
line=$(echo "$out" | grep "CHECK ")
echo "$line"
[[ $line == *"libprotobuf=$P/lib/libprotobuf.so"* ]] || { echo "FAIL: libprotobuf not pointed at the pack"; exit 1; }
[[ $line == *"protoc=$P/bin/protoc"* ]] || { echo "FAIL: protoc not pointed at the pack"; exit 1; }
[[ $line == *"grpc++_links=gRPC::grpc;protobuf::libprotobuf"* ]] || { echo "FAIL: gRPC::grpc++ links"; exit 1; }
bout=$(cmake --build $T/build --target uses_protobuf 2>&1) || { echo "$bout"; echo "FAIL: the pack's protobuf headers are not first"; exit 1; }
echo "ok: the pack retargets ALIAS targets of an earlier protobuf, and its headers come before torch's"
