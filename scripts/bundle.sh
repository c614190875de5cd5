#!/usr/bin/env bash
# Copies the built taplab and every shared library it loads into OUT_DIR:
#   OUT_DIR/bin/taplab
#   OUT_DIR/lib/<each library, under the name the loader asks for>
# Run the result with LD_LIBRARY_PATH=OUT_DIR/lib (the Docker image sets it; docs/DEPLOY.md).
# docker/Dockerfile runs this in its build stage and copies OUT_DIR, and nothing else, into the
# runtime stage; a lab can also copy OUT_DIR to compute hosts that have no build of their own.
#
# usage: bash scripts/bundle.sh OUT_DIR [BINARY]     (BINARY: build/taplab by default)
#
# OUT_DIR must be new or empty: the script never deletes anything.
#
# Left out: the dynamic loader and glibc's own libraries (libc, libm, libpthread, libdl, librt,
# libresolv, libutil, libanl, libnsl, libmvec, libBrokenLocale). The binary names the loader
# (/lib64/ld-linux-x86-64.so.2) by absolute path, and a libc.so.6 only works with the loader of the
# same glibc build: a bundled libc beside the host's loader can fail at start. glibc also loads
# its NSS and iconv modules from the system's own directories, and those have to match it too.
# Every Debian 12 system, the debian:12 image included, has glibc 2.36, so the bundle uses the
# system's copy. Everything else is bundled, libstdc++ and libgcc_s too: the base image has them
# as well, but bundling them means the bundle carries the GCC runtime it was linked with (a few
# MB) and does not depend on the base image having it.
set -euo pipefail

usage() {
  echo "usage: bash scripts/bundle.sh OUT_DIR [BINARY]   (BINARY defaults to build/taplab)" >&2
  exit 2
}
if [ $# -lt 1 ] || [ $# -gt 2 ]; then usage; fi

root="$(cd "$(dirname "$0")/.." && pwd)"
out="$1"
binary="${2:-$root/build/taplab}"

if [ ! -f "$binary" ] || [ ! -x "$binary" ]; then
  echo "bundle: $binary is not an executable file (build it first: bash scripts/build.sh)" >&2
  exit 1
fi
if [ -e "$out" ] && [ ! -d "$out" ]; then
  echo "bundle: $out exists and is not a directory" >&2
  exit 1
fi
if [ -d "$out" ] && [ -n "$(ls -A "$out")" ]; then
  echo "bundle: $out is not empty; give a new or empty directory (nothing is deleted)" >&2
  exit 1
fi

# glibc's libraries, by soname, and the loader: what the base system must provide.
is_system_lib() {
  case "$1" in
    ld-linux*.so.* | ld64.so.* | linux-vdso.so.* | linux-gate.so.*) return 0 ;;
    libc.so.6 | libm.so.6 | libmvec.so.1 | libpthread.so.0 | libdl.so.2 | librt.so.1) return 0 ;;
    libresolv.so.2 | libutil.so.1 | libanl.so.1 | libnsl.so.1 | libBrokenLocale.so.1) return 0 ;;
    libthread_db.so.1 | libmemusage.so | libpcprofile.so | libc_malloc_debug.so.0) return 0 ;;
  esac
  return 1
}

# ldd lists every library the loader resolves, the indirect ones too, one per line:
#   libsqlite3.so.0 => /lib/x86_64-linux-gnu/libsqlite3.so.0 (0x...)
#   /lib64/ld-linux-x86-64.so.2 (0x...)
#   linux-vdso.so.1 (0x...)
if ! listing="$(ldd "$binary" 2>&1)"; then
  echo "bundle: ldd $binary failed:" >&2
  echo "$listing" >&2
  exit 1
fi
if grep -q "not found" <<<"$listing"; then
  echo "bundle: the loader cannot find some of $binary's libraries:" >&2
  grep "not found" <<<"$listing" >&2
  exit 1
fi

mkdir -p "$out/bin" "$out/lib"
cp -L "$binary" "$out/bin/taplab"
chmod 0755 "$out/bin/taplab"

copied=0
skipped=()
while read -r name arrow path _; do
  [ -n "${name:-}" ] || continue
  if [ "${arrow:-}" != "=>" ]; then
    # The loader (an absolute path) or the vDSO (no file): never bundled.
    skipped+=("$(basename "$name")")
    continue
  fi
  if is_system_lib "$name"; then
    skipped+=("$name")
    continue
  fi
  if [ ! -f "$path" ]; then
    echo "bundle: ldd resolved $name to $path, which is not a file" >&2
    exit 1
  fi
  # -L: the file itself under the soname the loader looks for (libsqlite3.so.0, not the
  # libsqlite3.so.0.8.6 it links to).
  cp -L "$path" "$out/lib/$name"
  chmod 0644 "$out/lib/$name"
  copied=$((copied + 1))
done <<<"$listing"

echo "bundle: $out/bin/taplab and $copied libraries in $out/lib"
echo "bundle: left to the system (glibc and its loader): ${skipped[*]}"
