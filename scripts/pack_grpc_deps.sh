#!/usr/bin/env bash
# Packs what the server build needs from this Debian 12 machine -- gRPC 1.51 (libgrpc++-dev, libgrpc-dev,
# protobuf-compiler-grpc), protobuf 3.21.12 (libprotobuf-dev, protobuf-compiler), SQLite 3 (libsqlite3-dev: the job
# store) and their non-system shared libraries (abseil, re2, c-ares, upb, OpenSSL 3) -- into one prefix folder
# that cmake/D3flowGrpcPack.cmake reads (-DD3FLOW_GRPC_PACK=<dir>), and a .tar.xz of it to send to a machine
# without a package registry (the GPU machine). civetweb is not packed: the /metrics exposer is our own
# (common/metrics.cc).
#
#   <out>/include/   grpc, grpc++, grpcpp, absl, google/protobuf (headers + well-known .proto), sqlite3.h
#   <out>/lib/       the shared libraries under their sonames (stripped) + the unversioned dev links
#   <out>/libexec/   protoc 3.21.12 and grpc_cpp_plugin; <out>/bin/ wrappers that set LD_LIBRARY_PATH for them
#   <out>/MANIFEST.txt  packages and versions, every file, sizes
#
# protoc and libprotobuf come from the same Debian package version (3.21.12), so the generated code always matches
# the libprotobuf it links against; the target machine's own protobuf is not used by the build.
#
# "System" libraries, expected on any Linux with glibc >= 2.34 and libstdc++ >= GLIBCXX_3.4.29 (what the packed files need), not packed: libc, libm, libpthread, libdl, librt,
# libstdc++, libgcc_s, libz, ld-linux. Everything else the packed libraries need (ldd closure) is packed.
# Usage: scripts/pack_grpc_deps.sh [out-dir (default .deps/grpc)]     Env: PACK_OPENSSL=0 leaves libssl/libcrypto out
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-.deps/grpc}"
ARCH_LIB=/usr/lib/x86_64-linux-gnu
PKGS=(libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler libsqlite3-dev
      libgrpc++1.51 libgrpc29 libprotobuf32 libprotoc32 libabsl20220623 libre2-9 libc-ares2 libsqlite3-0 libssl3)
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" \
    || { echo "pack_grpc_deps: package $p is not installed (scripts/setup.sh --no-build installs it)" >&2; exit 1; }
done

rm -rf "$OUT"
mkdir -p "$OUT"/{include/google,lib,libexec,bin}

# ---- headers: only what a gRPC/protobuf client or server includes ----
cp -a /usr/include/grpc /usr/include/grpc++ /usr/include/grpcpp /usr/include/absl "$OUT/include/"
cp -a /usr/include/google/protobuf "$OUT/include/google/"
cp -a /usr/include/sqlite3.h /usr/include/sqlite3ext.h "$OUT/include/"
# abseil's sources that are not headers (tests, benchmarks) are not needed
find "$OUT/include/absl" -type f ! -name '*.h' ! -name '*.inc' -delete

# ---- libraries: the closure of what the linked libraries and the two tools need ----
SYSTEM_RE='^(libc|libm|libpthread|libdl|librt|libstdc\+\+|libgcc_s|libz|ld-linux-x86-64|linux-vdso)\.so'
[ "${PACK_OPENSSL:-1}" = "0" ] && SYSTEM_RE='^(libc|libm|libpthread|libdl|librt|libstdc\+\+|libgcc_s|libz|ld-linux-x86-64|linux-vdso|libssl|libcrypto)\.so'
ROOTS=("$ARCH_LIB/libgrpc++.so" "$ARCH_LIB/libgrpc++_reflection.so" "$ARCH_LIB/libgrpc.so" "$ARCH_LIB/libgpr.so"
       "$ARCH_LIB/libprotobuf.so" "$ARCH_LIB/libsqlite3.so" /usr/bin/protoc /usr/bin/grpc_cpp_plugin)
declare -A seen=()
for r in "${ROOTS[@]}"; do
  while read -r name _ path _; do
    [[ "$name" =~ $SYSTEM_RE ]] && continue
    [ -n "${path:-}" ] && [ -f "$path" ] || continue
    seen["$name"]="$path"
  done < <(ldd "$r" | grep '=>')
done
# the root libraries themselves (under their sonames)
for so in libgrpc++.so libgrpc++_reflection.so libgrpc.so libgpr.so libprotobuf.so libsqlite3.so; do
  real=$(readlink -f "$ARCH_LIB/$so")
  soname=$(objdump -p "$real" | awk '/SONAME/ {print $2}')
  seen["$soname"]="$real"
done
for soname in "${!seen[@]}"; do
  cp -L "${seen[$soname]}" "$OUT/lib/$soname"
  strip --strip-unneeded "$OUT/lib/$soname"
done
# unversioned dev links for the libraries we link directly (cmake/D3flowGrpcPack.cmake uses the sonames)
for so in libgrpc++ libgrpc++_reflection libgrpc libgpr libprotobuf libsqlite3; do
  soname=$(cd "$OUT/lib" && ls "$so".so.* | head -n1)
  ln -sf "$soname" "$OUT/lib/$so.so"
done

# ---- tools: protoc 3.21.12 and grpc_cpp_plugin, through wrappers that find the packed libraries ----
cp -L /usr/bin/protoc /usr/bin/grpc_cpp_plugin "$OUT/libexec/"
strip --strip-unneeded "$OUT/libexec/protoc" "$OUT/libexec/grpc_cpp_plugin"
for t in protoc grpc_cpp_plugin; do
  cat > "$OUT/bin/$t" <<EOF
#!/bin/sh
# $t from the d3flow gRPC pack (scripts/pack_grpc_deps.sh): the packed libraries first.
d=\$(cd "\$(dirname "\$0")/.." && pwd)
LD_LIBRARY_PATH="\$d/lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}" exec "\$d/libexec/$t" "\$@"
EOF
  chmod +x "$OUT/bin/$t"
done

# ---- manifest and archive ----
{
  echo "# d3flow gRPC pack, made by scripts/pack_grpc_deps.sh on $(. /etc/os-release && echo "$PRETTY_NAME") $(uname -m)"
  echo "# packages:"
  for p in "${PKGS[@]}"; do dpkg-query -W -f='#   ${Package} ${Version}\n' "$p"; done
  echo "# protoc: $("$OUT/bin/protoc" --version)"
  echo "# files (bytes path):"
  (cd "$OUT" && find . -type f -printf '%s %p\n' | sort -k2)
} > "$OUT/MANIFEST.txt"
"$OUT/bin/protoc" --version >/dev/null || { echo "pack_grpc_deps: the packed protoc does not run" >&2; exit 1; }

tar -C "$(dirname "$OUT")" -cJf "$OUT.tar.xz" "$(basename "$OUT")"
mib() { awk -v b="$1" 'BEGIN {printf "%.1f", b / 1048576}'; }
dir_bytes=$(du -sb "$OUT" | cut -f1)
tar_bytes=$(stat -c %s "$OUT.tar.xz")
echo "pack_grpc_deps: $OUT: $(mib "$dir_bytes") MiB ($(ls "$OUT/lib" | wc -l) libraries, $(find "$OUT/include" -type f | wc -l) headers);" \
     "$OUT.tar.xz: $(mib "$tar_bytes") MiB"
echo "pack_grpc_deps: send $OUT.tar.xz along (scripts/gpu_build.sh unpacks it into $OUT when that folder is missing)"
