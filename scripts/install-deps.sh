#!/usr/bin/env bash
# Installs, from Debian 12's own packages, whatever the build needs and is missing.
# Run as root (or with sudo). Safe to run again: installed packages are skipped.
set -euo pipefail
packages=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libfmt-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libopencv-dev
)
# `--bench` adds what the side-by-side comparisons need (MRPT is a bench-only dependency).
if [ "${1:-}" = "--bench" ]; then packages+=(libmrpt-dev); fi
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "installing: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
