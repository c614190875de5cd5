#!/usr/bin/env bash
# Installs every Debian package the build and the tests need. Idempotent: runs apt-get only when
# something is missing. Must run as root (or with sudo available) on Debian 12.
set -euo pipefail

packages=(
  build-essential cmake pkg-config
  libeigen3-dev libcpp-httplib-dev nlohmann-json3-dev libsqlite3-dev sqlite3
  libcgal-dev libgmp-dev libmpfr-dev libboost-dev
  libgtest-dev libgmock-dev
  libpqxx-dev postgresql
  lammps  # the tests compare two-grain collisions with LAMMPS's gran/hertz/history
  curl ca-certificates
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages present"
  exit 0
fi

echo "setup: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
