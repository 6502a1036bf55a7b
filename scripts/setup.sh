#!/usr/bin/env bash
# Installs every build, test and plotting dependency of ofsfuse from Debian packages.
# Idempotent: does nothing (and prints nothing) when all packages are already installed.
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config git ccache
  libceres-dev libeigen3-dev libsuitesparse-dev libgoogle-glog-dev libgflags-dev
  libopencv-dev libopencv-contrib-dev
  libapriltag-dev
  libyaml-cpp-dev libcli11-dev libfmt-dev libasio-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang-14 libclang-rt-14-dev
  python3 python3-numpy python3-matplotlib python3-yaml
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "setup: done" >&2
