#!/usr/bin/env bash
# Shows that scripts/bundle.sh's bundle of a built taplab is complete: the binary runs with only
# the bundled libraries and glibc, which is all that docker/Dockerfile's runtime stage gives it.
#
# usage: bash tests/docker/check_bundle.sh BUILD_DIR|BINARY
#   (CTest passes $<TARGET_FILE:taplab>; a build directory means BUILD_DIR/taplab)
#
# 1. bundles the binary into a temporary directory with scripts/bundle.sh;
# 2. runs `bin/taplab --help` and `bin/taplab validate` on the scene {} in an empty environment
#    with LD_LIBRARY_PATH=OUT/lib;
# 3. asks the loader where each library resolves under that LD_LIBRARY_PATH (ldd): every one must
#    be a file of the bundle, or a file of Debian's libc6 package (glibc and its loader, which
#    the bundle leaves to the base image on purpose). Step 2 alone would not notice a missing
#    library, because the loader falls back to this machine's /lib;
# 4. as root: the same two commands in a chroot that holds only the bundle and the glibc files of
#    step 3, so nothing of this machine's /lib or /usr can stand in for a missing library.
set -euo pipefail

fail() {
  echo "check_bundle: FAIL: $*" >&2
  exit 1
}

[ $# -eq 1 ] || { echo "usage: bash tests/docker/check_bundle.sh BUILD_DIR|BINARY" >&2; exit 2; }
root="$(cd "$(dirname "$0")/../.." && pwd)"
binary="$1"
[ -d "$binary" ] && binary="$binary/taplab"
[ -x "$binary" ] || fail "$binary is not an executable (build taplab first)"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
out="$tmp/bundle"

echo "check_bundle: bash scripts/bundle.sh $out $binary"
bash "$root/scripts/bundle.sh" "$out" "$binary" || fail "scripts/bundle.sh failed"
[ -x "$out/bin/taplab" ] || fail "the bundle has no executable bin/taplab"
[ -d "$out/lib" ] || fail "the bundle has no lib/"
extra="$(cd "$out" && find . -mindepth 1 -maxdepth 1 ! -name bin ! -name lib)"
[ -z "$extra" ] || fail "the bundle holds more than bin/ and lib/: $extra"

echo '{}' >"$tmp/scene.json"

# Runs the two commands with the environment given ("$@" is the way to start the binary).
run_commands() {
  local what="$1" scene="$2"
  shift 2
  local help
  help="$("$@" --help 2>&1)" || fail "$what: taplab --help exited non-zero: $help"
  grep -q "taplab serve" <<<"$help" || fail "$what: taplab --help printed no usage: $help"
  local valid
  valid="$("$@" validate "$scene" 2>&1)" || fail "$what: taplab validate {} failed: $valid"
  echo "check_bundle: $what: --help and validate {} ran"
}

# 2. An empty environment, only the bundle's libraries on the path.
run_commands "env -i LD_LIBRARY_PATH=bundle/lib" "$tmp/scene.json" \
  env -i LD_LIBRARY_PATH="$out/lib" "$out/bin/taplab"

# 3. Where the loader finds each library under that path.
listing="$(env -i LD_LIBRARY_PATH="$out/lib" ldd "$out/bin/taplab")" || fail "ldd failed: $listing"
! grep -q "not found" <<<"$listing" || fail "libraries not found with the bundle: $(grep 'not found' <<<"$listing")"

owned_by_libc6() {
  local p="$1" candidate
  for candidate in "$p" "$(readlink -f "$p")" "${p#/usr}" "/usr${p}"; do
    if owner="$(dpkg -S "$candidate" 2>/dev/null)"; then
      [[ "$owner" == libc6:* || "$owner" == "libc6, "* ]] && return 0
      return 1
    fi
  done
  return 1
}

system_files=()
bundled=0
while read -r name arrow path _; do
  [ -n "${name:-}" ] || continue
  if [ "${arrow:-}" = "=>" ]; then
    file="$path"
  elif [[ "$name" == /* ]]; then
    file="$name"  # the loader, named by absolute path
  else
    continue      # the vDSO: in the kernel, no file
  fi
  case "$file" in
    "$out/lib/"*) bundled=$((bundled + 1)) ;;
    *)
      owned_by_libc6 "$file" ||
        fail "$name resolves to $file, outside the bundle, and is not glibc's (libc6): scripts/bundle.sh must copy it"
      system_files+=("$file")
      ;;
  esac
done <<<"$listing"
echo "check_bundle: $bundled libraries from the bundle; from glibc only: ${system_files[*]}"

# 4. A root with nothing but the bundle and glibc.
chroot_bin="$(command -v chroot || true)"
if grep -q 'libasan\|libtsan' <<<"$listing"; then
  # A sanitized build (scripts/sanitize.sh): its runtime needs /proc, which the chroot has not.
  echo "check_bundle: a sanitized build: the chroot run is skipped (steps 2 and 3 passed)"
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || [ -z "$chroot_bin" ]; then
  echo "check_bundle: not root: the chroot run is skipped (steps 2 and 3 passed)"
  exit 0
fi
jail="$tmp/root"
mkdir -p "$jail/opt"
cp -a "$out" "$jail/opt/taplab"
cp "$tmp/scene.json" "$jail/scene.json"
for f in "${system_files[@]}"; do
  mkdir -p "$jail$(dirname "$f")"
  cp -L "$f" "$jail$f"
done
interp="$(readelf -l "$out/bin/taplab" 2>/dev/null | sed -n 's/.*Requesting program interpreter: \(.*\)]/\1/p')"
if [ -n "$interp" ] && [ ! -e "$jail$interp" ]; then
  mkdir -p "$jail$(dirname "$interp")"
  cp -L "$interp" "$jail$interp"
fi
echo "check_bundle: the chroot holds $(cd "$jail" && find . -type f | wc -l) files"
run_commands "chroot with only the bundle and glibc" /scene.json \
  env -i LD_LIBRARY_PATH=/opt/taplab/lib "$chroot_bin" "$jail" /opt/taplab/bin/taplab
echo "check_bundle: PASS"
